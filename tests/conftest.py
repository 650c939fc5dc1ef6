"""Shared fixtures: the MPI launcher that matches this interpreter's mpi4py.

The tests are grouped: unit/ (the laws and small pieces against independent references: force
laws, drag, numbers, mixing and u_mf estimators, mapping, neighbour search, the scene, the import
graph, lint), verification/ (the engine and the gas against theory and published results), mpi/
(K ranks against one, the launcher), sweep/ (studies, Dask, SLURM, tables, the report) and
end_to_end/ (the command, the run directory, a whole bench).

The MPI tests never skip: with the `[test]` extra installed the mpich wheel's mpiexec sits beside
`sys.executable`, and a machine without a matching launcher fails them with a message that says
what to install (fluidsweep/parallel/launcher.py).
"""

import importlib
import subprocess
import sys

import pytest

from fluidsweep.engine import Simulation
from fluidsweep.parallel.launcher import LauncherError, find_mpiexec, mpiexec_command


class MPIRun:
    """Run `python -m fluidsweep.cli ARGS` (or a script) on k ranks, oversubscribed.

    A wrong exit status or a run past the timeout fails the test with the ranks' stderr.
    """

    def __call__(self, k: int, *args, timeout: float = 300, expect: int = 0) -> subprocess.CompletedProcess:
        return self.python(k, "-m", "fluidsweep.cli", *args, timeout=timeout, expect=expect)

    def python(self, k: int, *args, timeout: float = 300, expect: int | None = 0):
        """`python ARGS` on k ranks; expect=None accepts any exit status."""
        cmd = [*mpiexec_command(k, oversubscribe=True), sys.executable, *map(str, args)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            pytest.fail(f"{' '.join(cmd)} ran past {timeout} s; stderr:\n{(exc.stderr or b'')[-4000:]}")
        if expect is not None and proc.returncode != expect:
            pytest.fail(f"{' '.join(cmd)} exited {proc.returncode}, not {expect}; "
                        f"stderr:\n{proc.stderr[-6000:]}")
        return proc


@pytest.fixture(scope="session")
def mpirun() -> MPIRun:
    try:
        find_mpiexec()
    except LauncherError as exc:
        pytest.fail(f"the MPI tests need a launcher: {exc}", pytrace=False)
    return MPIRun()


@pytest.fixture
def interrupt_after():
    """interrupt_after(monkeypatch, step, chunk=300, before=None): make Simulation.advance raise
    KeyboardInterrupt (as Ctrl-C would) once the state has passed `step`, calling before(sim) first;
    chunks of `chunk` steps (engine.run.MAX_CHUNK) make it land between two outputs."""

    def patch(monkeypatch, step, chunk=300, before=None):
        real = Simulation.advance

        def advance(self, nsteps):
            real(self, nsteps)
            if self.state.step > step:
                if before is not None:
                    before(self)
                raise KeyboardInterrupt

        monkeypatch.setattr(importlib.import_module("fluidsweep.engine.run"), "MAX_CHUNK", chunk)
        monkeypatch.setattr(Simulation, "advance", advance)

    return patch
