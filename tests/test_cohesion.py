"""Cohesion against the granular Bond number (issue 3; thesis 4.1, Fig. 4.1): a planar column of
1 mm glass spheres released under gravity collapses like the dry one at Bo_g < 1 and stands at
Bo_g >> 1. Runs `fluidsweep bench cohesion --quick`: a 6 x 12 column, dry, Bo_g = 0.1 and 10, two
seeds of the initial perturbation."""

import argparse
import math

import pandas as pd
import pytest

from fluidsweep.bench import cohesion

COLUMNS, ROWS = 6, 12
# H/H0 of one lattice row: the row pitch sqrt(3) R over the column's height 2R + (rows - 1) sqrt(3) R
ROW = 0.5 * math.sqrt(3.0) / (1.0 + (ROWS - 1) * 0.5 * math.sqrt(3.0))


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("cohesion")
    parser = argparse.ArgumentParser()
    cohesion.add_arguments(parser)
    assert cohesion.main(parser.parse_args(["--quick", "--out", str(out)])) == 0
    cases = pd.read_csv(out / "cases.csv")
    return out, {(c.bond, c.seed): c for c in cases.itertuples()}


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
    for seed in (0, 1):
        dry, wet = cases[0.0, seed], cases[0.1, seed]
        assert abs(cases[0.0, 0].height_ratio - dry.height_ratio) < 0.5 * ROW
        assert abs(wet.height_ratio - dry.height_ratio) < 0.5 * ROW
        assert dry.height_ratio < 0.5  # and the dry column did collapse
        # the centre of mass, a continuous measure: dry seeds range over 1.8 % of it (three seeds,
        # full study); Bo_g = 1 raises it by 20 % and water's viscosity at Bo_g = 0.1 by 19 %
        assert wet.cm_ratio == pytest.approx(dry.cm_ratio, rel=0.05)


def test_stands_above_bond_one(quick):
    # Bo_g = 10: the column keeps more than 90 % of its height (losing one row of twelve would
    # leave 0.92) and not a bridge breaks
    _, cases = quick
    for seed in (0, 1):
        c = cases[10.0, seed]
        assert c.height_ratio > 0.9
        assert c.bridges_final == c.bridges_initial
        assert c.at_rest


def test_tables_and_plot(quick):
    out, _ = quick
    summary = pd.read_csv(out / "cohesion.csv")
    assert sorted(summary["bond"]) == [0.0, 0.1, 10.0]
    assert (summary["seeds"] == 2).all()
    for name in ("cohesion.png", "cohesion.svg", "cohesion.md"):
        assert (out / name).stat().st_size > 0
    assert "| rows | box (d) | mu_l (Pa s) | gamma (N/m) | Bo_g |" in (out / "cohesion.md").read_text()
