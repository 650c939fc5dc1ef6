"""`bench.scaling.project`, the 64/512-rank projection, on a made-up set of 1-rank measurements:
one row per p' solver, the banded solve repeated whole on every rank, the split multigrid's work
divided over the gas slabs while its messages and per-row sums grow (`multigrid_solve`)."""

import math

import pytest

from fluidsweep.bench import scaling

MODEL = {"n": 20000, "ranks_measured": 8, "particle_s": 2e-3, "gas_slab_s": 2e-4, "solve_s": 4e-4,
         "solve_mg_s": 4e-4, "nx": 33, "ny": 200, "substeps": 25, "iterations": 2.0,
         "ghost refresh": 1e4, "ghost lists": 1e3, "migration": 1e2, "reductions": 1e2,
         "gas particles": 1e3, "gas solve": 3e4, "gas fields": 1e3}


def test_projection_reports_both_solvers():
    rows = scaling.project(MODEL, 64, 10000, 100, 100)
    assert [(r["mode"], r["p' solver"]) for r in rows] == [
        ("strong", "banded"), ("strong", "multigrid"), ("weak", "banded"), ("weak", "multigrid")]
    strong_b, strong_m, weak_b, weak_m = rows
    assert strong_b["p' solve ms"] == pytest.approx(0.4)  # every rank solves the whole system
    assert weak_b["p' solve ms"] == pytest.approx(0.4 * 32)  # the grid 32 times taller
    # 200 rows on 64 ranks: one level split (3 rows each), the 100 rows below it repeated on every
    # rank; 6400 rows (weak): six levels split, 100 rows gathered
    assert strong_m["p' solve ms"] == pytest.approx(0.4 * (1 / 64 + 100 / 200))
    assert weak_m["p' solve ms"] == pytest.approx(0.4 * 32 * (1 / 64 + 100 / 6400))
    for b, m in ((strong_b, strong_m), (weak_b, weak_m)):
        assert m["particle ms"] == b["particle ms"] and m["gas slab ms"] == b["gas slab ms"]


def test_multigrid_cost_terms():
    """On one rank: the serial work (and its 2-row bottom again), nothing sent; on K ranks the bytes
    hold 4 ny partial sums per CG iteration (the row-ordered sums of the serial solve) and the work
    a gathered bottom of fewer than 2 K rows."""
    assert scaling.multigrid_solve(MODEL, 1, 1.0) == pytest.approx((4e-4 * (1 + 2 / 200), 0.0, 0.0), rel=0.01)
    solves = MODEL["iterations"] / MODEL["substeps"]
    for ranks, grid in ((64, 1.0), (512, 8.0)):
        work, messages, received = scaling.multigrid_solve(MODEL, ranks, grid)
        ny = 200 * grid
        k = min(ranks, ny / 2)
        assert work < 4e-4 * grid * (1 / k + 2 * k / ny) + 1e-15
        per_iteration = received / (solves * scaling.MG_ITERATIONS)
        assert per_iteration > 8 * 4 * ny
        assert messages / (solves * scaling.MG_ITERATIONS) >= 5 * math.log2(ranks)
