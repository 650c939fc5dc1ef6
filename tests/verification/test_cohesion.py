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
"""

import argparse
import math

import pandas as pd
import pytest

from fluidsweep.verify import cohesion

COLUMNS, ROWS, TALL = 6, 12, 24
BONDS = (0.1, 1.0, 2.0, 5.0, 7.0)
SERIES = dict(cohesion.QUICK, bond=BONDS)
SEEDS = (0, 1)


def row_step(rows: int) -> float:
    """H/H0 of one lattice row: the row pitch sqrt(3) R over the column's height 2R + (rows - 1) sqrt(3) R."""
    return 0.5 * math.sqrt(3.0) / (1.0 + (rows - 1) * 0.5 * math.sqrt(3.0))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("cohesion")
    parser = argparse.ArgumentParser()
    cohesion.add_arguments(parser)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(cohesion, "QUICK", SERIES)
        assert cohesion.main(parser.parse_args(["--quick", "--out", str(out)])) == 0
    cases = pd.read_csv(out / "cases.csv")
    return out, {(c.bond, c.seed): c for c in cases.itertuples()}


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
    assert "| rows | box (d) | mu_l (Pa s) | gamma (N/m) | Bo_g |" in (out / "cohesion.md").read_text()
