"""Shared fixtures: the MPI launcher that matches this interpreter's mpi4py.

The tests are grouped: unit/ (the laws and small pieces against independent references: force
laws, drag, numbers, mixing and u_mf estimators, mapping, neighbour search, the scene, the import
graph, lint), verification/ (the engine and the gas against theory and published results), mpi/
(K ranks against one, the launcher), sweep/ (studies, Dask, SLURM, tables, the report) and
end_to_end/ (the command, the run directory, a whole bench). The pinched sphere (`pinched`) is the
conserved liquid's overdrawn case in unit/, verification/ and mpi/.

The MPI tests never skip: with the `[test]` extra installed the mpich wheel's mpiexec sits beside
`sys.executable`, and a machine without a matching launcher fails them with a message that says
what to install (fluidsweep/parallel/launcher.py).
"""

import importlib
import math
import subprocess
import sys

import numpy as np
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


class Pinched:
    """A sphere of radius r pinched between two of radius 20 r on the line along `axis` through it
    and ringed by six of its own size in the plane across that line: each touches it, the ring's
    neighbours touch, nothing overlaps (a ring sphere is 0.095 r from the big ones). The cap cones
    of its bridges overlap: the film-cap shares (1 - cos phi) / 2, sin phi = R_other / (r + R_other),
    of the two big ones claim 2 (1 - sqrt(41) / 21) / 2 = 0.695 of its liquid, the ring's
    6 (1 - sqrt(3) / 2) / 2 = 0.402: `claim` = 1.097 in all (issue 17)."""

    claim = 4.0 - math.sqrt(41.0) / 21.0 - 1.5 * math.sqrt(3.0)
    big = 20.0

    def __call__(self, r, axis=2):
        """(offsets (9, 3) from the pinched sphere's centre, radii (9,)): it, the two big, the ring."""
        angle = np.arange(6) * math.pi / 3
        off = np.zeros((9, 3))
        a, b, c = axis, (axis + 1) % 3, (axis + 2) % 3
        off[1, a], off[2, a] = -(1 + self.big) * r, (1 + self.big) * r
        off[3:, b], off[3:, c] = 2 * r * np.cos(angle), 2 * r * np.sin(angle)
        return off, np.array([r, self.big * r, self.big * r] + [r] * 6)

    def scene_data(self, r=5e-5, content=0.005) -> dict:
        """A run of the pinched sphere (r = 0.05 mm, the big ones 1 mm) pressed into contact by
        5e-10 of each distance (the scene takes overlaps below 1e-9), at rest without gravity, its
        pinch along x 0.03 mm left of the box's middle (the face of two even slabs along x): its
        conserved liquid of `content` (bridge_volume 0.1: no bridge is capped) all drawn in the
        first step, then some 200 steps of the capillary pull."""
        off, radii = self(r, axis=0)
        centre = np.array([0.01 - 3e-5, 0.005, 1.1e-3])
        return {
            "domain": {"width": 0.02, "height": 0.01, "thickness": 2.2e-3, "gravity": 0.0},
            "particles": {"positions": (centre + off * (1 - 5e-10)).tolist(), "radius": 5e-4,
                          "radius_distribution": {"kind": "explicit", "radii": radii.tolist()}},
            "numerics": {"stiffness_scale": 1e-3},
            "liquid": {"surface_tension": 0.05, "conserve": True, "content": content, "bridge_volume": 0.1},
            "parallel": {"slab_axis": "x", "balance": "even"},
            "run": {"duration": 4e-5, "output_interval": 2e-5},
        }


@pytest.fixture(scope="session")
def pinched() -> Pinched:
    return Pinched()
