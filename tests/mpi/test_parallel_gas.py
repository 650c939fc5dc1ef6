"""The gas's SIMPLE and PISO steps on slabs of cell rows (fluidsweep/parallel/gas_slabs.py, issue 5)
against the serial `solver.step`, on 1 rank in this process (`SerialComm`, the path `mpiexec -n 1`
takes too) and on K = 2..4 ranks under mpiexec (oversubscribed on two cores) through
tests/mpi/mpi_gas_case.py.

Bound asserted (the module docstring's contract): p, u_x, u_y, the SIMPLE iteration counts and the
residual histories (mass, u_x, u_y) are bit-identical to the serial step's on any K, because every
global sum is taken in row order on both sides; for SIMPLE and for PISO with 2 and 3 correctors,
with the banded p' solve of the gathered system and (SIMPLE, PISO 3) the split multigrid one
(mpi_gas_case.CONTROLS). Every halo entry equals the owner's value.

The coupled gas phase (`gas_phase.SlabGasPhase`, mpi_gas_case.coupled: particles on height slabs
that do not match the gas rows) against the serial `GasPhase`: every particle's drag state after
each gas step and the whole state gathered on rank 0 are bit-identical, and each rank receives
exactly the field rows its own particles sample and it does not hold (float rows, nothing besides),
so the bytes follow a rank's particles, not the grid. With [parallel] gas = "replicated"
(`gas_phase.ReplicatedGasPhase`) the same bits, and no field rows travel at all. The deposition
is also tested in the coupled runs of tests/mpi/test_parallel.py.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import mpi_gas_case as cases  # noqa: E402

from fluidsweep.gas.grid import GasState, Grid  # noqa: E402
from fluidsweep.parallel.comm import SerialComm  # noqa: E402
from fluidsweep.parallel.gas_slabs import GasSlab, SlabLayout  # noqa: E402

SCRIPT = Path(__file__).parent / "mpi_gas_case.py"


@pytest.fixture(scope="module")
def coupled_serial():
    return cases.run_coupled_serial(cases.coupled())


def assert_coupled_as_serial(res: dict, ref: dict, label: str):
    for name in ("drag", "p", "ux", "uy", "eps", "eps_old"):
        np.testing.assert_array_equal(res[name], ref[name], err_msg=f"{label}: {name}")


def expected_field_bytes(k: int) -> np.ndarray:
    """(k, steps) bytes of field values each rank needs from others after each gas step: a particle in
    cell row j samples the cell rows j - 1 .. j + 1 (p, u_x, eps: 3 nx + 1 values a row) and the y
    faces j, j + 1 (u_y: nx values), less the rows of the rank's own slab with its halos."""
    from fluidsweep.parallel.gas_phase import row_bounds

    case = cases.coupled()
    nx, ny = case["scene"]["gas"]["cells"]
    dy = case["scene"]["domain"]["height"] / ny
    positions = cases.coupled_positions(case)
    y0 = positions[0][0][:, 1]
    owner = np.searchsorted(np.quantile(y0, np.linspace(0, 1, k + 1)[1:-1]), y0, side="right")
    bounds = row_bounds(ny, k)
    out = np.zeros((k, len(positions)))
    for r in range(k):
        held = set(range(max(bounds[r] - 1, 0), min(bounds[r + 1] + 1, ny)))
        held_faces = set(range(max(bounds[r] - 1, 0), min(bounds[r + 1] + 2, ny + 1)))
        for n, (x, _) in enumerate(positions[1:], start=1):
            rows = {int(min(max(y // dy, 0), ny - 1)) for y in x[owner == r, 1]}
            cells = {j + d for j in rows for d in (-1, 0, 1) if 0 <= j + d < ny} - held
            faces = {j + d for j in rows for d in (0, 1)} - held_faces
            out[r, n] = 8 * (len(cells) * (3 * nx + 1) + len(faces) * nx)
    return out


def assert_coupled_bytes(res: dict, k: int):
    np.testing.assert_array_equal(res["received"], expected_field_bytes(k))  # float rows, no headers
    # the root's fields: at every step until the first sync, then only at a sync
    fresh = np.zeros((k, cases.COUPLED_STEPS + 1), bool)
    fresh[0, :cases.SYNC_AFTER + 1] = True
    np.testing.assert_array_equal(res["fresh"], fresh)


@pytest.mark.parametrize("mode", ["slabs", "replicated"])
def test_one_rank_gas_phase_is_the_serial_one(coupled_serial, mode):
    res = cases.run_coupled_slabs(cases.coupled(), SerialComm(), mode)
    assert_coupled_as_serial(res, coupled_serial, f"1 rank, gas {mode}")


@pytest.fixture(scope="module")
def serial():
    return {(label, name): cases.run_serial(make(), controls)
            for label, controls in cases.CONTROLS.items() for name, make in cases.CASES.items()}


def assert_same_as_serial(res: dict, ref: dict, label: str):
    for name in ("p", "ux", "uy", "iterations"):
        np.testing.assert_array_equal(res[name], ref[name], err_msg=f"{label}: {name}")
    np.testing.assert_array_equal(res["history"], ref["history"], err_msg=f"{label}: residuals")


@pytest.mark.parametrize("label", list(cases.CONTROLS))
def test_one_slab_is_the_serial_step(serial, label):
    for name, make in cases.CASES.items():
        case = make()
        res = cases.run_slabs(case, SerialComm(), [0, case["grid"].ny], cases.CONTROLS[label])
        assert_same_as_serial(res, serial[label, name], f"{label} {name}")
        assert res["halo_mismatches"] == 0


@pytest.mark.parametrize("k", [2, 3, 4])
def test_k_ranks_give_the_serial_step(serial, coupled_serial, tmp_path, k, mpirun):
    out = tmp_path / f"gas{k}"
    # 4 ranks oversubscribed on two cores skip the split multigrid (its ~400 messages a solve);
    # its row-order sums over an interior rank are checked on 3 already.
    labels = [label for label in cases.CONTROLS if k < 4 or not label.endswith("-mg")]
    mpirun.python(k, SCRIPT, out, ",".join(labels), timeout=600)
    data = np.load(out.with_suffix(".npz"))
    assert int(data["ranks"]) == k
    for label, name in serial:
        if label not in labels:
            continue
        prefix = f"{label}/{name}/"
        res = {key.removeprefix(prefix): data[key] for key in data.files if key.startswith(prefix)}
        assert len(res["bounds"]) == k + 1
        assert_same_as_serial(res, serial[label, name], f"{label} {name} on {k} ranks")
        assert int(res["halo_mismatches"]) == 0
    for mode in ("slabs", "replicated"):
        res = {key.removeprefix(f"coupled-{mode}/"): data[key] for key in data.files
               if key.startswith(f"coupled-{mode}/")}
        assert_coupled_as_serial(res, coupled_serial, f"coupled, gas {mode}, on {k} ranks")
        if mode == "slabs":
            assert_coupled_bytes(res, k)
        else:  # every rank holds the whole gas: no field rows travel, and the root's state is fresh
            assert not res["received"].any() and res["fresh"].all()


def test_layout_of_the_slabs():
    grid = Grid(4, 10, 0.01, 0.02, 0.001)
    layout = SlabLayout.of(grid, [0, 3, 7, 10], 1, 3)
    assert (layout.off, layout.m, layout.rows, layout.faces) == (2, 6, slice(1, 5), slice(1, 5))
    top = SlabLayout.of(grid, [0, 3, 7, 10], 2, 3)
    assert (top.off, top.m, top.faces) == (6, 4, slice(1, 5))  # faces 7..10, the outlet included
    for bounds in ([0, 1, 10], [0, 5, 9], [0, 10]):
        with pytest.raises(ValueError):
            SlabLayout.of(grid, bounds, 0, 2)
    with pytest.raises(ValueError, match="void fractions"):
        GasSlab.from_state(grid, GasState.new(grid), SerialComm(), [0, 10]).step(
            1e-3, cases.channel()["props"], np.full((10, 4), 1.5))
