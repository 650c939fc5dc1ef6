"""Time of one p' solve, banded (the gathered system, `linear.pressure_solve`) against the split
multigrid (`gas.mg_slabs`, compiled with its messages), as the slab gas step does them:
`python p_solve_timing.py` on one rank, `mpiexec -n K python p_solve_timing.py` on K. Both to
|r| <= 1e-10 |b'| on the bed-like system of tests/verification/test_multigrid.py (a bubbling bed's
face coefficients, 100x contrast).

Per grid: banded "first" (gather c_x, c_y, b', factorise, solve: a PISO step's first solve, a
SIMPLE step's first iteration), banded "later" (gather, CG with the factor of a matrix 1 % away: the
later SIMPLE iterations), multigrid (set-up and solve; PISO sets up once a step). Minimum over
repeats, rank 0's clock between barriers, milliseconds.
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests" / "verification"))
from test_multigrid import bed_system, zero_mean_rhs  # noqa: E402

from fluidsweep.gas.grid import Grid  # noqa: E402
from fluidsweep.gas.linear import pressure_solve  # noqa: E402
from fluidsweep.gas.mg_slabs import slab_setup, slab_solve  # noqa: E402
from fluidsweep.parallel.comm import world  # noqa: E402
from fluidsweep.parallel.gas_phase import row_bounds  # noqa: E402
from fluidsweep.parallel.gas_slabs import SlabLayout  # noqa: E402

GRIDS = [(170, 10), (200, 33), (400, 66)]  # (ny, nx)
REPEATS = 7


def timed(comm, f):
    best = np.inf
    for _ in range(REPEATS):
        comm.max_(np.zeros(1))
        t = time.perf_counter()
        out = f()
        comm.max_(np.zeros(1))
        best = min(best, time.perf_counter() - t)
    return 1e3 * best, out


def gathered(comm, bounds, *own):
    """The whole arrays from every rank's owned rows (c_x, c_y with the top face on the top rank, b')."""
    out = []
    for i, a in enumerate(own):
        counts = [(bounds[k + 1] - bounds[k] + (i == 1 and k == comm.size - 1)) * a.shape[1]
                  for k in range(comm.size)]
        out.append(comm.allgatherv(a.ravel(), counts).reshape(-1, a.shape[1]))
    return out


def measure(comm, ny: int, nx: int) -> tuple:
    c_x, c_y = bed_system(ny, nx)
    b = zero_mean_rhs(ny, nx, 1)
    rng = np.random.default_rng(3)
    near = (c_x * (1 + 0.01 * rng.normal(size=c_x.shape)), c_y * (1 + 0.01 * rng.normal(size=c_y.shape)))
    bounds = row_bounds(ny, comm.size)
    a, e = bounds[comm.rank], bounds[comm.rank + 1]
    top = comm.rank == comm.size - 1

    def banded_first():
        system = gathered(comm, bounds, c_x[a:e], c_y[a:e + top], b[a:e])
        return pressure_solve(*system, np.zeros((0, nx + 1)))

    t_first, (_, factor, _, _) = timed(comm, banded_first)

    def banded_later():
        cx, cy, rhs = gathered(comm, bounds, near[0][a:e], near[1][a:e + top], b[a:e])
        return pressure_solve(cx, cy, rhs, factor)

    t_later, (_, _, cg_its, _) = timed(comm, banded_later)
    layout = SlabLayout.of(Grid(nx, ny, 1.0, 1.0, 1.0), bounds, comm.rank, comm.size)
    slab, o, m = layout.slab(comm), layout.off, layout.m

    def multigrid():  # the gas step's call (gas.solver.multigrid_correction) on the local frame
        stats = np.zeros(3, dtype=np.int64)
        h, _ = slab_setup(slab, c_x[o:o + m], c_y[o:o + m + 1], stats)
        return slab_solve(h, b[o:o + m], 1e-10, 100, 1, 1, 0.0, stats), len(h[1])

    t_mg, ((_, _, its, _, _), split) = timed(comm, multigrid)
    return f"{nx}x{ny}", comm.size, t_first, t_later, cg_its, t_mg, its, split


def main():
    comm = world()
    rows = [measure(comm, ny, nx) for ny, nx in GRIDS]
    if comm.root:
        print("| grid | ranks | banded first ms | banded later ms (CG its) | multigrid ms (CG its) | "
              "split levels |")
        print("|---|---|---|---|---|---|")
        for g, k, f, lt, ci, m, i, s in rows:
            print(f"| {g} | {k} | {f:.3f} | {lt:.3f} ({ci}) | {m:.3f} ({i}) | {s} |")


if __name__ == "__main__":
    main()
