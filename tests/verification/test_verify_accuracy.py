"""`fluidsweep verify accuracy --quick`: the tables it writes, and the physics they must show."""

import math

import pandas as pd
import pytest

from fluidsweep.cli import main

BED_COLUMNS = {
    "stiffness_scale",
    "dt_safety",
    "dt_s",
    "steps_per_contact",
    "e_err_mean_pct",
    "e_err_worst_pct",
    "packing_fraction",
    "phi_diff",
    "overlap_rest",
    "overlap_expected",
    "overlap_run_max",
    "ke_end",
    "wall_per_sim_s",
    "cost_vs_ref",
    "status",
}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("accuracy")
    assert main(["verify", "accuracy", "--quick", "--out", str(out)]) == 0
    return out


def test_tables_and_finite_errors(results):
    beds = pd.read_csv(results / "accuracy.csv")
    assert BED_COLUMNS <= set(beds.columns)
    assert (beds["status"] == "ok").all()
    # the quick grid: dt_safety 0.2, 0.5 at stiffness 1e-3 and stiffness 1e-2, 1e-3 at 0.2
    cases = set(zip(beds["stiffness_scale"], beds["dt_safety"], strict=True))
    assert cases == {(1e-2, 0.2), (1e-3, 0.2), (1e-3, 0.5)}
    for col in ("e_err_mean_pct", "e_err_worst_pct", "phi_diff", "overlap_rest", "wall_per_sim_s"):
        assert beds[col].map(math.isfinite).all(), col
    assert (beds["overlap_rest"] > 0).all()
    text = (results / "accuracy.md").read_text()
    assert "| stiffness_scale | dt_safety |" in text


def test_restitution(results):
    b = pd.read_csv(results / "restitution.csv").set_index(["stiffness_scale", "dt_safety"])
    # issue 2: the measured e equals the scene's within 1 % (here at 1 m/s, >= 11 steps per contact)
    grid = b[b.index.get_level_values("dt_safety") <= 0.5]
    assert (grid["e_err_worst_pct"].abs() < 1.0).all()
    # Tsuji damping: e depends only on the steps per contact. Where the Hertz bound sets dt (both
    # stiffnesses here) the discrete bounce is the same problem rescaled, equal up to round-off.
    for dts in (0.2, 0.5, 1.0):
        soft, stiff = b.loc[(1e-3, dts)], b.loc[(1e-2, dts)]
        assert stiff["steps_per_contact"] == pytest.approx(soft["steps_per_contact"], rel=1e-12)
        assert stiff["e_measured"] == pytest.approx(soft["e_measured"], rel=1e-9)
