"""The p' solve by multigrid-preconditioned CG (gas.multigrid, issue 12 item 2) against the direct
banded Cholesky solve of gas.linear, its iteration counts from 10 x 64 to 66 x 400 cells, the
zero-mean handling of the singular all-Neumann system, the symmetry of the V-cycle and the row
structure that a slab run relies on (row-ordered sums, per-row operations).

Measured iteration counts to |r| <= 1e-10 |b| (V(1,1), harmonic coarse c_y, constant prolongation)
on 10 x 64, 10 x 170, 33 x 200, 66 x 400: random face coefficients U(0.1, 1): 12, 12, 12, 12;
uniform: 8, 8, 9, 10; the bed-like system (void fraction 0.4 bed with a bubble, 3 % noise in the
bed, dilute freeboard, face coefficients spanning 100x): 13, 12, 17, 19 (V(2,2): 10, 9, 12, 12; to
1e-6: 10, 8, 11, 12). Independent of the column height at fixed nx (13, 13, 15 on 10 x 64, 256,
1024); they grow slowly with nx on the bed (24 on 200 x 400).
"""

import numpy as np
import pytest

from fluidsweep.gas import multigrid as mg
from fluidsweep.gas.linear import pressure_solve, row_order_sum

GRIDS = [(64, 10), (170, 10), (200, 33), (400, 66)]  # (ny, nx)


def random_system(ny, nx, seed):
    rng = np.random.default_rng(seed)
    c_x = rng.uniform(0.1, 1.0, (ny, nx + 1))
    c_y = rng.uniform(0.1, 1.0, (ny + 1, nx))
    c_x[:, 0] = c_x[:, -1] = 0.0
    c_y[0] = c_y[-1] = 0.0
    return c_x, c_y


def bed_system(ny, nx, seed=0, contrast=100.0):
    """Face coefficients like a bubbling bed's: eps = 0.4 (3 % noise) in the lower 60 %, a bubble of
    eps 0.95 in it, eps = 1 above; c = eps_f^2 / a_P with an Ergun-like drag in a_P, scaled so that
    the dense faces carry 1/contrast of the dilute ones (square cells)."""
    rng = np.random.default_rng(seed)
    Y, X = np.meshgrid((np.arange(ny) + 0.5) / ny, (np.arange(nx) + 0.5) / nx, indexing="ij")
    eps = np.where(Y < 0.6, 0.4, 1.0)
    eps = np.where((X - 0.4) ** 2 + ((Y - 0.35) * ny / nx) ** 2 < 0.04, 0.95, eps)
    eps = np.clip(eps + 0.03 * rng.normal(size=eps.shape) * (eps < 0.9), 0.36, 1.0)
    k0 = (contrast * 0.16 - 1.0) / 5.625

    def c(e):
        return e**2 / (1.0 + k0 * (1 - e) ** 2 / e**3)

    ex = np.concatenate([eps[:, :1], 0.5 * (eps[:, 1:] + eps[:, :-1]), eps[:, -1:]], axis=1)
    ey = np.concatenate([eps[:1], 0.5 * (eps[1:] + eps[:-1]), eps[-1:]], axis=0)
    c_x, c_y = c(ex), c(ey)
    c_x[:, 0] = c_x[:, -1] = 0.0
    c_y[0] = c_y[-1] = 0.0
    return c_x, c_y


def zero_mean_rhs(ny, nx, seed):
    rhs = np.random.default_rng(seed).normal(size=(ny, nx))
    return rhs - rhs.mean()


def direct(c_x, c_y, rhs):
    return pressure_solve(c_x, c_y, rhs, np.zeros((0, c_y.shape[1] + 1)))[0]


def full_residual(c_x, c_y, p, b):
    """|A p - b| / |b| over all cells (the last one, which the direct solve drops, included), A p
    written out in numpy as the net outward correction flux of each cell."""
    fx = c_x[:, 1:-1] * (p[:, :-1] - p[:, 1:])  # interior x faces, west to east
    fy = c_y[1:-1] * (p[:-1] - p[1:])  # interior y faces, south to north
    ap = np.zeros_like(p)
    ap[:, :-1] += fx
    ap[:, 1:] -= fx
    ap[:-1] += fy
    ap[1:] -= fy
    return np.linalg.norm(ap - b) / np.linalg.norm(b)


@pytest.mark.parametrize("ny, nx", GRIDS)
@pytest.mark.parametrize("kind", ["random", "bed"])
def test_agrees_with_the_direct_solve_to_its_tolerance(kind, ny, nx):
    """To rtol 1e-10 the answer is the banded Cholesky one to 1e-8 of max |p'| (the error is bounded
    by cond(A) rtol; measured 6e-13 to 6e-11), the residual of every equation, the last one included,
    is below 1e-10 |b|, p' = 0 in the last cell, and CG converged in a bounded number of
    iterations (module docstring)."""
    c_x, c_y = random_system(ny, nx, 1) if kind == "random" else bed_system(ny, nx)
    rhs = zero_mean_rhs(ny, nx, 2)
    p, its, converged, rel = mg.mg_pressure_solve(c_x, c_y, rhs, 1e-10, 100)
    ref = direct(c_x, c_y, rhs)
    assert converged and rel <= 1e-10
    assert p[-1, -1] == 0.0
    assert np.abs(p - ref).max() <= 1e-8 * np.abs(ref).max()
    assert full_residual(c_x, c_y, p, rhs) <= 1.5e-10
    assert its <= (13 if kind == "random" else 20), its


def test_iteration_count_independent_of_the_grid():
    """Grid independence (the point of multigrid): random coefficients take 11-12 iterations to 1e-10
    on every grid from 10 x 64 to 66 x 400 and uniform ones 8-10; the column height alone (10 x 64 to
    10 x 1024) changes nothing on the bed."""
    for ny, nx in GRIDS:
        rhs = zero_mean_rhs(ny, nx, 3)
        its = mg.mg_pressure_solve(*random_system(ny, nx, 4), rhs, 1e-10, 100)[1]
        assert 8 <= its <= 13, (ny, nx, its)
        c_x = np.ones((ny, nx + 1))
        c_y = np.ones((ny + 1, nx))
        c_x[:, 0] = c_x[:, -1] = 0.0
        c_y[0] = c_y[-1] = 0.0
        its = mg.mg_pressure_solve(c_x, c_y, rhs, 1e-10, 100)[1]
        assert 6 <= its <= 11, (ny, nx, its)
    counts = [mg.mg_pressure_solve(*bed_system(ny, 10), zero_mean_rhs(ny, 10, 5), 1e-10, 100)[1]
              for ny in (64, 256, 1024)]
    assert max(counts) - min(counts) <= 2, counts


def test_v22_takes_fewer_iterations_and_the_options_all_converge():
    """V(2,2) takes 9-12 iterations on the bed (V(1,1) 12-18); the HALF coarse c_y and the LINEAR
    prolongation converge to the same answer (the defaults are the fastest measured on the bed)."""
    for ny, nx in GRIDS:
        c_x, c_y = bed_system(ny, nx)
        rhs = zero_mean_rhs(ny, nx, 6)
        h = mg.mg_setup(c_x, c_y, 2, mg.HARMONIC, mg.CONSTANT)
        p, its, ok, _ = mg.mg_solve(h, rhs, 1e-10, 100, 2, 2, 0.0)
        assert ok and its <= 13, (ny, nx, its)
        for coarse_cy in (mg.HARMONIC, mg.HALF):
            for prolong in (mg.CONSTANT, mg.LINEAR):
                h = mg.mg_setup(c_x, c_y, 2, coarse_cy, prolong)
                q, its, ok, _ = mg.mg_solve(h, rhs, 1e-10, 100, 1, 1, 0.0)
                assert ok and its <= 26, (ny, nx, coarse_cy, prolong, its)
                assert np.abs(q - p).max() <= 1e-8 * np.abs(p).max()


def test_a_rhs_with_nonzero_mean_is_projected():
    """The all-Neumann system has a solution only for a zero-sum rhs: a rhs with mean m is solved as
    rhs - m (to the tolerance of the solve; the direct solve instead puts the whole inconsistency in
    the dropped last cell). A zero rhs gives p' = 0 in no iterations."""
    ny, nx = 170, 10
    c_x, c_y = bed_system(ny, nx)
    rhs = zero_mean_rhs(ny, nx, 7)
    shifted = rhs + 0.37
    p, its, ok, _ = mg.mg_pressure_solve(c_x, c_y, shifted, 1e-10, 100)
    ref = mg.mg_pressure_solve(c_x, c_y, rhs, 1e-10, 100)[0]
    assert ok and p[-1, -1] == 0.0
    assert np.abs(p - ref).max() <= 1e-8 * np.abs(ref).max()
    assert np.abs(p - direct(c_x, c_y, rhs)).max() <= 1e-8 * np.abs(ref).max()
    assert full_residual(c_x, c_y, p, rhs) <= 1.5e-10
    p, its, ok, rel = mg.mg_pressure_solve(c_x, c_y, np.full((ny, nx), 2.5), 1e-10, 100)
    assert ok and its == 0 and not p.any()


def test_v_cycle_is_a_symmetric_positive_preconditioner():
    """(u, M v) = (M u, v) and (u, M u) > 0 for zero-mean u, v: the post-smoother runs the colours in
    the opposite order (odd, even) to the pre-smoother, so CG's theory holds. Also with LINEAR."""
    ny, nx = 57, 7  # odd ny: the single-row coarse cells too
    c_x, c_y = bed_system(ny, nx)
    rng = np.random.default_rng(8)
    for prolong in (mg.CONSTANT, mg.LINEAR):
        h = mg.mg_setup(c_x, c_y, 2, mg.HARMONIC, prolong)
        rows = h[1][-1]
        work = [np.empty((rows, nx)) for _ in range(3)]
        part = np.empty(ny)
        u, v = (x - x.mean() for x in rng.normal(size=(2, ny, nx)))
        mu, mv = np.empty((ny, nx)), np.empty((ny, nx))
        for nu in (1, 2):
            mg.v_cycle(h, u, mu, *work, part, nu, nu)
            mg.v_cycle(h, v, mv, *work, part, nu, nu)
            mu -= mu.mean()
            mv -= mv.mean()
            a, b = np.sum(u * mv), np.sum(mu * v)
            assert abs(a - b) <= 1e-12 * np.sqrt(np.sum(u * mu) * np.sum(v * mv))
            assert np.sum(u * mu) > 0 and np.sum(v * mv) > 0


def test_odd_and_small_grids():
    """Odd row counts (a single-row coarse cell at the top of each level), a single row, two rows:
    all solve to the tolerance."""
    for ny, nx in [(1, 5), (2, 3), (3, 4), (63, 10), (101, 9)]:
        c_x, c_y = random_system(ny, nx, ny)
        rhs = zero_mean_rhs(ny, nx, nx)
        p, its, ok, _ = mg.mg_pressure_solve(c_x, c_y, rhs, 1e-10, 100)
        ref = direct(c_x, c_y, rhs)
        assert ok and np.abs(p - ref).max() <= 1e-8 * np.abs(ref).max(), (ny, nx)


def test_global_sums_are_row_ordered_and_row_operations_split_into_slabs():
    """What a slab run relies on: row_dot is linear.row_order_sum of the product bit for bit, and a
    sum of per-row partials computed on slabs then gathered is the same bits; smoothing, residual,
    restriction and prolongation on rows [0, k) and [k, n) separately (with the halo rows of the
    whole) give the bits of the whole-range call."""
    ny, nx = 66, 11
    rng = np.random.default_rng(9)
    a, b = rng.normal(size=(2, ny, nx))
    part = np.empty(ny)
    assert mg.row_dot(a, b, part) == row_order_sum(a * b)
    slabs = np.empty(ny)
    for j0, j1 in ((0, 17), (17, 40), (40, ny)):
        mg.row_partials(a, b, slabs, j0, j1)
    assert mg.sum_rows(slabs) == row_order_sum(a * b)

    h = mg.mg_setup(*bed_system(ny, nx), 2, mg.HARMONIC, mg.LINEAR)
    nyl, roff, cx, cy, cp, inv, pj, pk, pw, _ = h
    f, c = slice(0, ny), slice(roff[1], roff[2])
    fy = slice(0, ny + 1)
    x0 = rng.normal(size=(ny, nx))
    whole, split = x0.copy(), x0.copy()
    for colour in (0, 1):
        mg.smooth_colour(cx[f], cy[fy], cp[f], inv[f], whole, b, colour, 0, ny)
        for j0, j1 in ((0, 23), (23, ny)):  # the halo (row 22 or 23) is the whole array's
            mg.smooth_colour(cx[f], cy[fy], cp[f], inv[f], split, b, colour, j0, j1)
        assert np.array_equal(whole, split)
    res_w, res_s = np.empty((ny, nx)), np.empty((ny, nx))
    mg.residual_rows(cx[f], cy[fy], whole, b, res_w, 0, ny)
    mg.residual_rows(cx[f], cy[fy], whole, b, res_s, 0, 30)
    mg.residual_rows(cx[f], cy[fy], whole, b, res_s, 30, ny)
    assert np.array_equal(res_w, res_s)
    nc = nyl[1]
    bc_w, bc_s = np.empty((nc, nx)), np.empty((nc, nx))
    mg.restrict_rows(res_w, pj[f], pk[f], pw[f], bc_w, 0, nc)
    mg.restrict_rows(res_w, pj[f], pk[f], pw[f], bc_s, 0, 12)
    mg.restrict_rows(res_w, pj[f], pk[f], pw[f], bc_s, 12, nc)
    assert np.array_equal(bc_w, bc_s)
    assert np.sum(bc_w) == pytest.approx(np.sum(res_w), abs=1e-12 * np.abs(res_w).sum())
    xc = rng.normal(size=(nc, nx))
    pw_w, pw_s = x0.copy(), x0.copy()
    mg.prolong_rows(xc, pj[f], pk[f], pw[f], pw_w, 0, ny)
    mg.prolong_rows(xc, pj[f], pk[f], pw[f], pw_s, 0, 31)
    mg.prolong_rows(xc, pj[f], pk[f], pw[f], pw_s, 31, ny)
    assert np.array_equal(pw_w, pw_s)
    assert c.stop - c.start == nc


def test_same_bits_twice_and_setup_reused():
    """Deterministic (same system, same bits), and a hierarchy set up once serves several right-hand
    sides (PISO's correctors) with the answers of fresh setups."""
    ny, nx = 200, 33
    c_x, c_y = bed_system(ny, nx)
    h = mg.mg_setup(c_x, c_y, 2, mg.HARMONIC, mg.CONSTANT)
    for seed in (10, 11):
        rhs = zero_mean_rhs(ny, nx, seed)
        once = mg.mg_solve(h, rhs, 1e-10, 100, 1, 1, 0.0)[0]
        assert np.array_equal(once, mg.mg_pressure_solve(c_x, c_y, rhs, 1e-10, 100)[0])
        assert np.array_equal(once, mg.mg_solve(h, rhs, 1e-10, 100, 1, 1, 0.0)[0])


def test_atol_stops_at_an_absolute_residual():
    """With atol above rtol |b| the solve stops as soon as |r| <= atol (PISO's per-cell mass balance
    criterion expressed as a 2-norm)."""
    ny, nx = 170, 10
    c_x, c_y = bed_system(ny, nx)
    rhs = zero_mean_rhs(ny, nx, 12)
    h = mg.mg_setup(c_x, c_y, 2, mg.HARMONIC, mg.CONSTANT)
    bnorm = np.linalg.norm(rhs)
    p, its, ok, rel = mg.mg_solve(h, rhs, 1e-14, 100, 1, 1, 1e-6 * bnorm)
    tight = mg.mg_solve(h, rhs, 1e-10, 100, 1, 1, 0.0)[1]
    assert ok and rel <= 1e-6 and its < tight


@pytest.mark.parametrize("ny, nx", [(170, 10), (75, 7)])
def test_the_slab_solve_on_one_rank_is_the_serial_solve(ny, nx):
    """gas.mg_slabs on one slab covering the grid (gas.halo.whole: every level its own, the coarsest
    gathered, no MPI call) gives mg_solve's bits and iteration count; the K-rank runs are in
    tests/mpi/test_parallel_gas.py."""
    from fluidsweep.gas.halo import MESSAGES, whole
    from fluidsweep.gas.mg_slabs import slab_setup, slab_solve

    c_x, c_y = bed_system(ny, nx)
    rhs = 3.0 * zero_mean_rhs(ny, nx, 5)
    h = mg.mg_setup(c_x, c_y, 2, mg.HARMONIC, mg.CONSTANT)
    ref, its, _, _ = mg.mg_solve(h, rhs, 1e-10, 100, 1, 1, 0.0)
    stats = np.zeros(3, dtype=np.int64)
    slabs, err = slab_setup(whole(ny), c_x, c_y, stats)
    p, top, it, ok, err2 = slab_solve(slabs, rhs, 1e-10, 100, 1, 1, 0.0, stats)
    assert ok and it == its and err == err2 == 0 and stats[MESSAGES] == 0
    assert np.array_equal(p, ref) and np.array_equal(top, ref[-1])


def test_the_gas_step_with_multigrid_agrees_with_the_banded_one():
    """The gas step with pressure_solver = "multigrid" against the banded solve, on the cases of
    tests/mpi/mpi_gas_case.py: SIMPLE takes the same iterations and ends on p within 1e-12 of its
    range (its outer iterations absorb the p' solves' 1e-10 differences); PISO's p and u agree to
    1e-10 of their ranges (one p' solve per correction, each to |r| <= 1e-10 |b'|; measured 6e-12
    and 3e-11)."""
    import sys
    from dataclasses import replace
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parents[1] / "mpi"))
    import mpi_gas_case as cases

    for label in ("simple", "piso3"):
        controls = cases.CONTROLS[label]
        for name, make in cases.CASES.items():
            banded = cases.run_serial(make(), controls)
            multi = cases.run_serial(make(), replace(controls, pressure_solver="multigrid"))
            assert multi["iterations"] == banded["iterations"]
            tol = 1e-12 if label == "simple" else 1e-10
            for key in ("p", "ux", "uy"):
                span = np.ptp(banded[key])
                assert np.abs(multi[key] - banded[key]).max() <= tol * span, (label, name, key)


def test_the_scene_knob_picks_the_p_solver():
    """numerics.gas_pressure_solver reaches the gas steps of a run: a small bed stepped 6 gas steps
    with "multigrid" ends on a gas pressure within 1e-8 of its range of the banded run's, yet not the
    same bits (each p' solve stops at |r| <= 1e-10 |b'|, the banded one is exact to rounding); a bad
    value is refused with the choices named."""
    from fluidsweep.engine import Simulation
    from fluidsweep.scene import Scene, SceneError

    def bed(solver):
        return Scene.from_dict({
            "name": "mg-knob", "domain": {"width": 0.012, "height": 0.06, "thickness": 0.001},
            "particles": {"count": 40}, "gas": {"cells": [4, 20], "inlet_velocity": 0.8},
            "numerics": {"stiffness_scale": 1e-3, "gas_substeps": 20, "gas_pressure_solver": solver},
            "run": {"duration": 0.01}})

    p = {}
    for solver in ("banded", "multigrid"):
        sim = Simulation(bed(solver))
        assert sim.gas.controls.pressure_solver == solver
        sim.advance(100)
        assert sim.gas.state.steps == 6  # one at the gas start, then one every 20 DEM steps
        p[solver] = sim.gas.state.p
    span = np.ptp(p["banded"])
    assert not np.array_equal(p["multigrid"], p["banded"])
    assert np.abs(p["multigrid"] - p["banded"]).max() <= 1e-8 * span
    with pytest.raises(SceneError, match="'banded', 'multigrid'"):
        bed("jacobi")
