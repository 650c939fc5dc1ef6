"""Run outputs: atomic files, HDF5 snapshots with an XDMF sidecar, checkpoints."""
