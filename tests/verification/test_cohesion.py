"""Cohesion against the granular Bond number (issue 3; thesis 4.1, Fig. 4.1), sampled through the
transition: a planar column of 1 mm glass spheres released under gravity collapses like the dry one
at Bo_g < 1 and stands once the bridges can carry it. `fluidsweep verify cohesion --quick` with the
series set to dry and Bo_g = 0.1, 1, 2, 5, 7 (a 6 x 12 column, two seeds of the initial
perturbation), and a 6 x 24 column at Bo_g = 5 and 7 (seed 0): about 20 s.

What the physics says, and each test's reference: Bo_g = F_c,max / (m g) compares one bridge's
pull with one sphere's weight, so at Bo_g = 1 cohesion just starts to act (a higher heap than dry,
still a collapse); a column that stands keeps every bridge and loses height only by the overlaps
of its contacts (geometry); the base of a column carries the weight of all the rows above it, so
a taller column needs a larger Bo_g to stand (studies/cohesion: 12 rows stand from 2, 24 from 7).

With rolling resistance (`--rolling-friction`, mu_r = 0.1, issue 17) `--quick` in the wide box,
dry and at Bo_g = 1 and 2, two seeds, and the dry column without rolling friction in the same box:
about 12 s more (CPU time; 16 s before it, 28 s with it). The dry column then forms a heap clear
of the walls, as high as a triangular heap at the angle of repose that
tests/verification/test_rolling.py measures for a pour, and the wet transition stays where it was.
"""

import argparse
import math
import shutil

import numpy as np
import pandas as pd
import pytest
from test_rolling import HEAP_ANGLE, HEAP_SCATTER

from fluidsweep.verify import cohesion

COLUMNS, ROWS, TALL = 6, 12, 24
BONDS = (0.1, 1.0, 2.0, 5.0, 7.0)
SERIES = dict(cohesion.QUICK, bond=BONDS)
SEEDS = (0, 1)
MU_R = cohesion.ROLLING_FRICTION
ROLLING_BONDS = (1.0, 2.0)


def row_step(rows: int) -> float:
    """H/H0 of one lattice row: the row pitch sqrt(3) R over the column's height 2R + (rows - 1) sqrt(3) R."""
    return 0.5 * math.sqrt(3.0) / (1.0 + (rows - 1) * 0.5 * math.sqrt(3.0))


def run_quick(series: dict, *options: str) -> None:
    """`fluidsweep verify cohesion --quick OPTIONS` with the quick series `series`."""
    parser = argparse.ArgumentParser()
    cohesion.add_arguments(parser)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cohesion, "QUICK", series)
        assert cohesion.main(parser.parse_args(["--quick", *options])) == 0


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("cohesion")
    run_quick(SERIES, "--out", str(out))
    cases = pd.read_csv(out / "cases.csv")
    return out, {(c.bond, c.seed): c for c in cases.itertuples()}


@pytest.fixture(scope="module")
def rolling(quick, tmp_path_factory):
    """The rolling series in a folder that holds the quick study's cohesion.csv (its beside table)."""
    out = tmp_path_factory.mktemp("rolling")
    shutil.copy(quick[0] / "cohesion.csv", out)
    run_quick(dict(cohesion.QUICK, bond=ROLLING_BONDS), "--rolling-friction", "--out", str(out))
    cases = pd.read_csv(out / "rolling_cases.csv")
    return out, {(c.rolling_friction, c.bond, c.seed): c for c in cases.itertuples()}


@pytest.fixture(scope="module")
def tall():
    return {bond: cohesion.collapse(COLUMNS, TALL, bond, seed=0) for bond in (5.0, 7.0)}


def test_bond_number_of_the_surface_tension():
    # Bo_g = 2 pi R gamma / (m g), m = 4/3 pi R^3 rho: Bo_g = 1 at gamma = 2/3 R^2 rho g
    m = cohesion.thesis_material()
    expected = 2.0 / 3.0 * m["radius"] ** 2 * m["density"] * 9.81
    assert cohesion.gamma_for_bond(1.0, m) == pytest.approx(expected, rel=1e-12)


def test_every_lattice_contact_bridged_at_the_start(quick):
    # hexagonal column: (columns - 1) contacts in each row, 2 columns - 1 between adjacent rows
    contacts = ROWS * (COLUMNS - 1) + (ROWS - 1) * (2 * COLUMNS - 1)
    _, cases = quick
    for (bond, _), c in cases.items():
        assert c.bridges_initial == (contacts if bond > 0 else 0)


def test_like_dry_below_bond_one(quick):
    # The final height is the top of the highest sphere, so it comes in whole lattice rows: the dry
    # column ends at the same height for every seed (sd 5e-6 over the full study's three), and a
    # liquid that acts differently shows as a whole row (water's viscosity at Bo_g = 0.1 leaves one
    # more row than dry). Half a row is therefore the tolerance of "the same heap".
    _, cases = quick
    for seed in SEEDS:
        dry, wet = cases[0.0, seed], cases[0.1, seed]
        assert abs(cases[0.0, 0].height_ratio - dry.height_ratio) < 0.5 * row_step(ROWS)
        assert abs(wet.height_ratio - dry.height_ratio) < 0.5 * row_step(ROWS)
        assert dry.height_ratio < 0.5  # and the dry column did collapse
        # the centre of mass, a continuous measure: dry seeds range over 1.8 % of it (three seeds,
        # full study); Bo_g = 1 raises it by 20 % and water's viscosity at Bo_g = 0.1 by 19 %
        assert wet.cm_ratio == pytest.approx(dry.cm_ratio, rel=0.05)


def test_cohesion_starts_at_bond_one(quick):
    # Bo_g = 1: a bridge pulls as hard as a sphere weighs. Not enough to hold the column (it
    # collapses, breaking bridges), but the heap is measurably cohesive: its centre of mass ends
    # more than 10 % above the dry one (20 % in the full study; dry seeds spread by 1.8 %) and its
    # top at least half a row higher
    _, cases = quick
    for seed in SEEDS:
        dry, wet = cases[0.0, seed], cases[1.0, seed]
        assert wet.height_ratio < 0.5 and wet.bridges_final < wet.bridges_initial
        assert wet.cm_ratio > 1.1 * dry.cm_ratio
        assert wet.height_ratio > dry.height_ratio + 0.5 * row_step(ROWS)


def standing(c, rows: int) -> None:
    """A column that stands: at rest, every bridge kept, and the height lost no more than the
    contacts' overlaps can take: at most one largest overlap per row, (1 - H/H0) H0 <= rows
    max_overlap d, with H0 / d = 1 + (rows - 1) sqrt(3) / 2."""
    assert c.at_rest
    assert c.bridges_final == c.bridges_initial
    h0 = 1.0 + (rows - 1) * 0.5 * math.sqrt(3.0)
    assert 0.0 < (1.0 - c.height_ratio) * h0 <= rows * c.max_overlap


@pytest.mark.parametrize("bond", [2.0, 5.0, 7.0])
def test_stands_from_bond_two(quick, bond):
    _, cases = quick
    for seed in SEEDS:
        standing(cases[bond, seed], ROWS)


def test_a_taller_column_needs_more_cohesion(quick, tall):
    # the 24-row column's base carries twice the weight: at Bo_g = 5, where the 12-row column
    # stands, it collapses (to 0.20 H_0 in the full study); at 7 it stands
    _, cases = quick
    assert cases[5.0, 0].height_ratio > 0.9
    assert tall[5.0]["height_ratio"] < 0.5 and tall[5.0]["bridges_final"] < tall[5.0]["bridges_initial"]
    standing(pd.Series(tall[7.0]), TALL)


def test_tables_and_plot(quick):
    out, _ = quick
    summary = pd.read_csv(out / "cohesion.csv")
    assert sorted(summary["bond"]) == [0.0, *BONDS]
    assert (summary["seeds"] == len(SEEDS)).all()
    # the transition read off the table: like dry up to 0.1, standing from 2
    assert cohesion.transition(summary.to_dict("records"), ROWS) == (0.1, 2.0)
    for name in ("cohesion.png", "cohesion.svg", "cohesion.md"):
        assert (out / name).stat().st_size > 0
    assert "| rows | box (d) | mu_r | mu_l (Pa s) | gamma (N/m) | Bo_g |" in (out / "cohesion.md").read_text()
    # without rolling friction the dry deposit spreads to the walls of its box N / 1.2 d wide
    # (overlapping them by 3e-4 d in the full study); the standing column is far from them
    assert (summary["rolling_friction"] == 0.0).all()
    assert summary.loc[summary["bond"] == 0.0, "wall_gap"].item() < 0.01
    assert summary.loc[summary["bond"] == 7.0, "wall_gap"].item() > 0.25 * cohesion.box_width(COLUMNS, ROWS)


# With rolling resistance ---------------------------------------------------------------------------


def repose_height(n: int, angle: float) -> float:
    """Height, in diameters, of a triangular heap of n spheres in a hexagonal monolayer (sqrt(3) / 2
    d^2 per sphere) whose flanks slope at `angle` degrees: its area h^2 / tan(angle)."""
    return math.sqrt(n * 0.5 * math.sqrt(3.0) * math.tan(math.radians(angle)))


@pytest.mark.parametrize("layers", [12, 24])
def test_heap_angle_of_a_pyramid(layers):
    # a hexagonal pyramid of touching spheres has 60 deg flanks; the measure (a triangle of the same
    # height and section above the first layer) sees the spheres' caps, which depart from the flank
    # by at most R over its length h: within atan(R / h)
    r = 0.5
    rows = np.repeat(np.arange(layers), np.arange(layers, 0, -1))  # layer j holds layers - j spheres
    i = np.arange(rows.size) - np.searchsorted(rows, rows)  # place in the layer
    x = np.column_stack([r + 2 * r * i + r * rows, r + math.sqrt(3.0) * r * rows, np.full(rows.size, r)])
    h = (layers - 1) * math.sqrt(3.0) * r
    assert cohesion.heap_angle(x, r) == pytest.approx(60.0, abs=math.degrees(math.atan(r / h)))
    # a single layer has no heap. Two layers are a flat deposit: h = sqrt(3) R, and each of the
    # layers - 1 spheres of the second has more than half its disc above the first (its centre is
    # above y = 2R), A > (layers - 1) pi R^2 / 2: tan theta = h^2 / A < 6 / (pi (layers - 1))
    assert cohesion.heap_angle(x[rows == 0], r) == 0.0
    flat = math.degrees(math.atan(6.0 / (math.pi * (layers - 1))))
    assert 0.0 < cohesion.heap_angle(x[rows <= 1], r) < flat


def test_rolling_dry_heap_stands_free(rolling):
    # With mu_r = 0.1 the dry column comes to rest as a heap clear of the walls of a box 40 d per row
    # wide (in the full study no sphere comes nearer than 149 d to a wall at any Bo_g; 160 d dry). A
    # pour with mu_r = 0.1 comes to rest at 14.0 deg, seed standard deviation 2.9 (test_rolling.py);
    # a triangular heap of the column's 72 spheres at that angle is 3.94 d = 0.375 H0 high (the full
    # study's dry heaps: 0.336 to 0.408 H0, mean 0.361).
    # The column's collapse is not a pour (it throws spheres out to a skirt and strays), so the
    # bound is the heap at the pour's angle less 3 standard deviations, 5.3 deg: 0.229 H0. Without
    # rolling friction the column spreads to a single layer in the same box (0.095 to 0.100 H0 at
    # 1.5 s, still spreading), and between walls 60 d apart to two rows (0.177 to 0.18 H0): both
    # below the bound.
    out, cases = rolling
    h0 = 1.0 + (ROWS - 1) * 0.5 * math.sqrt(3.0)
    bound = repose_height(COLUMNS * ROWS, HEAP_ANGLE - 3.0 * HEAP_SCATTER) / h0
    for seed in SEEDS:
        dry, flat = cases[MU_R, 0.0, seed], cases[0.0, 0.0, seed]
        assert dry.at_rest and dry.wall_gap > 0.0
        assert dry.height_ratio > bound
        assert dry.heap_angle > 0.0
        # without rolling friction: still spreading at t_max, a single layer, no heap
        assert not flat.at_rest
        assert flat.height_ratio < bound and flat.heap_angle == 0.0
        assert flat.box == dry.box == cohesion.WIDE_BOX * ROWS


def test_rolling_keeps_the_transition(rolling):
    # Rolling friction resists the rolling of bridged spheres over each other, but the column
    # stands or falls on its bridges: as without rolling friction, in the full study the 12-row
    # column collapses up to Bo_g = 1.5 (0.39 H0, bridges broken, every seed) and stands from 2.
    # The quick case checks 1 (0.395 +/- 0.02 H0 in the full study) and 2.
    out, cases = rolling
    for seed in SEEDS:
        wet = cases[MU_R, 1.0, seed]
        assert wet.at_rest and wet.wall_gap > 0.0
        assert wet.height_ratio < 0.5 and wet.bridges_final < wet.bridges_initial
        standing(cases[MU_R, 2.0, seed], ROWS)
    summary = pd.read_csv(out / "rolling.csv").to_dict("records")
    assert cohesion.transition(summary, ROWS, rolling_friction=MU_R)[1] == 2.0
    text = (out / "rolling.md").read_text()
    assert "## Beside the study without rolling friction" in text
    assert "| rows | Bo_g | H/H0, no rolling | H/H0, rolling |" in text
    for name in ("rolling.png", "rolling.svg"):
        assert (out / name).stat().st_size > 0


def test_rolling_friction_option():
    # no value: the pour's mu_r; none given: today's study; a negative mu_r is refused by name
    parser = argparse.ArgumentParser()
    cohesion.add_arguments(parser)
    assert parser.parse_args([]).rolling_friction == 0.0
    assert parser.parse_args(["--rolling-friction"]).rolling_friction == MU_R == 0.1
    assert parser.parse_args(["--rolling-friction", "0.2"]).rolling_friction == 0.2
    with pytest.raises(SystemExit):
        parser.parse_args(["--rolling-friction", "-0.1"])
