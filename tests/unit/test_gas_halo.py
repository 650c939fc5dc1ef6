"""The gas step takes its decomposition as an argument (fluidsweep/gas/halo.py, issue 12 item 6):
`solver.run_kernel` with an explicit `halo.Slab` of one slab covering the grid (no halo rows, no
MPI handles) gives `solver.step`'s numbers bit for bit (p, u_x, u_y, iterations, residual
histories) on the bed case of tests/mpi/mpi_gas_case.py, for SIMPLE and for PISO with 3 correctors
(two neighbour parts), and makes no MPI call (no message, no byte received). The same kernels on
K ranks are tests/mpi/test_parallel_gas.py.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "mpi"))
import mpi_gas_case as cases  # noqa: E402

from fluidsweep.gas.grid import GasState  # noqa: E402
from fluidsweep.gas.halo import Slab  # noqa: E402
from fluidsweep.gas.solver import advance, check_time_step, run_kernel  # noqa: E402


@pytest.mark.parametrize("label", ["simple", "piso3"])
def test_explicit_one_slab_is_the_plain_step(label):
    case, controls = cases.bed(), cases.CONTROLS[label]
    ref = cases.run_serial(case, controls)
    grid, ny, nx = case["grid"], case["grid"].ny, case["grid"].nx
    slab = Slab(off=0, lo=0, n=ny, bottom=True, top=True, left=-1, right=-1,
                bounds=np.array([0, ny], dtype=np.int64), mpi=None)
    state = GasState(**{k: getattr(case["state"], k).copy() for k in ("p", "ux", "uy", "eps", "eps_old")})
    iterations, history = [], []
    for inputs in case["steps"]:
        ux, uy, p = state.ux.copy(), state.uy.copy(), state.p.copy()
        eps = inputs["eps"].copy()
        eps_old = (state.eps if inputs["eps_old"] is None else inputs["eps_old"]).copy()
        fields = (ux, uy, p, p[-1].copy(), state.ux, state.uy, eps, eps_old, inputs["K_x"], inputs["K_y"],
                  inputs["Kvs_x"], inputs["Kvs_y"])
        report, messages, received = run_kernel(grid, case["props"], controls,
                                                check_time_step(case["dt"], controls), fields, slab,
                                                state.steps + 1)
        assert (messages, received) == (0, 0)
        advance(state, case["dt"], report, controls, p=p, ux=ux, uy=uy, eps=eps, eps_old=eps_old)
        iterations.append(report.iterations)
        history += report.history
    assert state.p.shape == (ny, nx)
    for name in ("p", "ux", "uy"):
        np.testing.assert_array_equal(getattr(state, name), ref[name], err_msg=name)
    assert iterations == ref["iterations"]
    np.testing.assert_array_equal(np.array(history), ref["history"])
