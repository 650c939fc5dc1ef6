"""Run outputs: atomic files, HDF5 snapshots with an XDMF sidecar, checkpoints, the readers of a run's
and a study's files, and the markdown and CSV tables of the benchmarks and studies."""
