"""`fluidsweep verify gas --quick`: the table it writes, checked against its own raw Delta P series and
the bed's weight computed by hand, and its batch-means errors on known series."""

import argparse
import math

import numpy as np
import pandas as pd
import pytest

from fluidsweep.analysis.batches import batch_errors
from fluidsweep.verify import gas

COLUMNS = {
    "knob", "value", "reference", "cells", "cells_across", "gas_substeps", "gas_tolerance", "gas_algorithm",
    "gas_piso_correctors", "t_first_s", "sample_interval_s", "samples", "mean_pa",
    "se_mean_pa", "std_pa", "se_std_pa", "d_mean_pa", "d_mean_err_pa", "d_std_pa", "d_std_err_pa",
    "mean_over_weight", "iterations_per_step", "cpu_per_sim_s", "wall_per_sim_s", "cpu_vs_ref", "status",
}


ALGORITHM_ROWS = ["simple 1e-8", "simple (base)", "piso 2", "piso 3", "piso 2, substeps 20",
                  "piso 2, substeps 50"]


def _run(out, *options) -> pd.DataFrame:
    parser = argparse.ArgumentParser()
    gas.add_arguments(parser)
    assert gas.main(parser.parse_args(["--quick", "--out", str(out), *options])) == 0
    assert "| knob | value | ref |" in (out / "gas.md").read_text()
    table = pd.read_csv(out / "gas.csv")
    table.attrs["out"] = out
    return table


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("gas"))


SETTING = ["cells_across", "gas_substeps", "gas_tolerance", "gas_algorithm", "gas_piso_correctors"]


@pytest.fixture(scope="module")
def series(table):
    """Every run's Delta P samples from gas_series.csv, by (setting, perturbed)."""
    long = pd.read_csv(table.attrs["out"] / "gas_series.csv")
    return {key: rows.sort_values("t_gas_s") for key, rows in long.groupby([*SETTING, "perturbed"])}


def _raw(series, row) -> pd.DataFrame:
    return series[(*(row[k] for k in SETTING), row["knob"] == "repeat" and not row["reference"])]


def _batch(x: np.ndarray, batches: int) -> tuple[np.ndarray, np.ndarray]:
    """Batch means, and each batch's first-order share of the std: B consecutive batches of
    m = n // B samples, the oldest n - m B left out; v_b = mean over batch b of (x - mean x)^2,
    share v_b / (2 sqrt(mean v_b)) (var = mean v_b, so d std = d var / (2 std))."""
    m = x.size // batches
    y = x[x.size - m * batches:].reshape(batches, m)
    v = np.array([np.mean((b - y.mean()) ** 2) for b in y])
    return np.array([b.mean() for b in y]), v / (2 * math.sqrt(v.mean()))


def _se(values) -> float:
    """Standard error of the mean of the batch values: sd (ddof 1) / sqrt(B)."""
    return math.sqrt(sum((v - np.mean(values)) ** 2 for v in values) / (len(values) - 1) / len(values))


def test_table_numbers_are_its_series(table, series):
    """Every number of a row, recomputed by hand from the raw samples that gas_series.csv holds: the
    mean and std of Delta P, their batch-means errors, the differences from the group's reference row
    and their paired errors (the batch statistics of the two series sample by sample, B = 4 in
    --quick), and mean/weight from the bed's weight per area by Archimedes plus the gas head."""
    assert COLUMNS <= set(table.columns)
    assert (table["status"] == "ok").all()
    groups = {k: list(g["value"].astype(str)) for k, g in table.groupby("knob", sort=False)}
    assert groups == {
        "cells_across": ["5", "10"],
        "gas_substeps": ["10", "20"],
        "gas_tolerance": ["1e-06", "0.0001"],
        "gas_algorithm": ALGORITHM_ROWS,
        "repeat": ["base", "base, v + 1e-06 m/s noise"],
    }
    batches = gas.QUICK["batches"]
    scene = gas.bed_scene(gas.QUICK, gas.QUICK_BASE)
    p, g, d = scene["particles"], scene["gas"], scene["domain"]
    solid = p["count"] * 4 / 3 * math.pi * p["radius"] ** 3
    weight = ((p["density"] - g["density"]) * solid * d["gravity"] / (d["width"] * d["thickness"])
              + g["density"] * d["gravity"] * d["height"])
    for _, group in table.groupby("knob", sort=False):
        ref = group[group["reference"]].iloc[0]
        x_ref = _raw(series, ref)["pressure_drop_pa"].to_numpy()
        for _, row in group.iterrows():
            raw = _raw(series, row)
            x = raw["pressure_drop_pa"].to_numpy()
            assert row["samples"] == x.size
            assert raw["t_gas_s"].iloc[0] == pytest.approx(row["t_first_s"], rel=1e-12)
            assert np.diff(raw["t_gas_s"]) == pytest.approx(row["sample_interval_s"], rel=1e-9)
            mean, share = _batch(x, batches)
            mean_ref, share_ref = _batch(x_ref, batches)
            expected = {
                "mean_pa": sum(x) / x.size,
                "std_pa": math.sqrt(sum((x - sum(x) / x.size) ** 2) / (x.size - 1)),
                "se_mean_pa": _se(mean),
                "se_std_pa": _se(share),
                "d_mean_pa": sum(x) / x.size - sum(x_ref) / x_ref.size,
                "d_mean_err_pa": _se(mean - mean_ref),
                "d_std_err_pa": _se(share - share_ref),
                "weight_pa": weight,
                "mean_over_weight": sum(x) / x.size / weight,
            }
            for key, value in expected.items():
                assert row[key] == pytest.approx(value, rel=1e-9, abs=1e-10), (row["knob"], row["value"], key)
            assert row["d_std_pa"] == pytest.approx(row["std_pa"] - ref["std_pa"], abs=1e-10)


def test_knobs_act_as_set(table):
    """The grid and substep knobs do what their values say, by the scene's geometry: square cells of
    W / n across (ny = round(H n / W)) and cell/d = W / (n d); the gas step is substeps DEM steps
    (one DEM dt for every row: the variants start from one settled bed)."""
    scene = gas.bed_scene(gas.QUICK, None)
    w, h, diameter = scene["domain"]["width"], scene["domain"]["height"], 2 * scene["particles"]["radius"]
    for _, row in table.iterrows():
        n = row["cells_across"]
        assert row["cells"] == f"{n} x {round(h * n / w)}"
        assert row["cell_diameters"] == pytest.approx(w / n / diameter, rel=1e-12)
    assert (table["substeps_used"] == table["gas_substeps"]).all()  # no "auto" in the quick table
    dem_dt = table["gas_dt_s"] / table["substeps_used"]
    assert dem_dt.to_numpy() == pytest.approx(dem_dt.iloc[0], rel=1e-12)
    for col in ("mean_pa", "std_pa", "se_mean_pa", "se_std_pa", "cpu_per_sim_s", "iterations_per_step"):
        assert (table[col] > 0).all(), col


def test_reference_rows(table):
    """One reference per knob, its most accurate value (finest grid, fewest substeps, tightest
    tolerance), whose differences are exactly zero; every other row has a positive finite error."""
    refs = table[table["reference"]]
    assert list(refs["knob"]) == ["cells_across", "gas_substeps", "gas_tolerance", "gas_algorithm", "repeat"]
    assert list(refs["value"].astype(str)) == ["10", "10", "1e-06", "simple 1e-8", "base"]
    for col in ("d_mean_pa", "d_std_pa", "d_mean_err_pa", "d_std_err_pa"):
        assert (refs[col] == 0.0).all(), col
    assert (refs["cpu_vs_ref"] == 1.0).all()
    others = table[~table["reference"]]
    for col in ("d_mean_err_pa", "d_std_err_pa"):
        assert others[col].map(lambda v: math.isfinite(v) and v > 0).all(), col


def test_algorithm_rows(table):
    """The gas_algorithm group runs what its values say: SIMPLE to 1e-8 and to the base tolerance, PISO
    with as many pressure corrections per gas step as it was given (its iteration column reads exactly
    the corrector count), at the base substeps and at 20 and 50."""
    rows = table[table["knob"] == "gas_algorithm"].set_index("value")
    assert list(rows["gas_algorithm"]) == ["simple", "simple", "piso", "piso", "piso", "piso"]
    assert list(rows["gas_substeps"]) == [10, 10, 10, 10, 20, 50]
    assert list(rows["gas_tolerance"]) == [1e-8, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6]
    piso = rows[rows["gas_algorithm"] == "piso"]
    assert list(piso["iterations_per_step"]) == [2.0, 3.0, 2.0, 2.0]
    assert list(piso["iterations_per_step"]) == list(piso["gas_piso_correctors"].astype(float))
    simple = rows.loc[["simple 1e-8", "simple (base)"], "iterations_per_step"]
    assert simple.iloc[0] > simple.iloc[1] > 3  # SIMPLE iterates, and further to the tighter tolerance
    # the base run is shared with the other groups: one run, the same numbers
    base = table[(table["knob"] == "repeat") & table["reference"]].iloc[0]
    assert rows.loc["simple (base)", "mean_pa"] == base["mean_pa"]
    # PISO is a different algorithm: its pressure drop is not SIMPLE's to the last bit
    assert (piso["d_mean_pa"] != 0).all()


def test_same_sample_times(table):
    """Paired errors need the same sample times: every run, at 10, 20 or 50 substeps, samples at the
    same times (a multiple of every group's substeps), so any row pairs with any reference."""
    for col in ("t_first_s", "sample_interval_s", "samples"):
        assert table[col].nunique() == 1, col
    step = gas.QUICK["sample_interval"]
    assert 0.5 * step < table["sample_interval_s"].iloc[0] < 1.5 * step


def test_knobs_subset(table, tmp_path):
    """--knobs repeat runs the base and the repeat only, and samples them at the full table's times,
    so its rows are the full table's to the bit."""
    part = _run(tmp_path, "--knobs", "repeat")
    assert list(part["knob"]) == ["repeat", "repeat"]
    full = table[table["knob"] == "repeat"].reset_index(drop=True)
    for col in ("t_first_s", "mean_pa", "std_pa", "d_mean_pa", "d_std_pa", "d_mean_err_pa", "d_std_err_pa"):
        assert list(part[col]) == list(full[col]), col


def test_compare_refuses_unpaired():
    """A row whose samples fall at other times than its reference's cannot be paired with it."""
    x = np.arange(8.0)
    row = {"status": "ok", "knob": "k", "value": 1, "mean_pa": 1.0, "std_pa": 1.0, "cpu_per_sim_s": 1.0,
           "t_first_s": 0.1, "sample_interval_s": 0.01, "samples": 8}
    gas.compare([row, row], [x, x], 0, 4)
    with pytest.raises(ValueError, match="other times"):
        gas.compare([row, dict(row, t_first_s=0.2)], [x, x], 0, 4)


def _ar1(rng, phi: float, n: int, reps: int) -> np.ndarray:
    """reps stationary AR(1) series x_k = phi x_(k-1) + sqrt(1 - phi^2) e_k of unit variance."""
    e = rng.standard_normal((reps, n))
    x = np.empty((reps, n))
    x[:, 0] = e[:, 0]
    for k in range(1, n):
        x[:, k] = phi * x[:, k - 1] + math.sqrt(1 - phi * phi) * e[:, k]
    return x


@pytest.mark.parametrize("phi", [0.0, 0.9])
def test_batch_errors_match_theory(phi):
    """Over many unit-variance AR(1) series the mean squared batch-means errors match theory:
    var(mean) = (1 + phi) / ((1 - phi) n) and var(std) = (1 + phi^2) / ((1 - phi^2) 2 n) (Bartlett's
    var(s^2) = 2 sigma^4 (1 + 2 sum rho_k^2) / n, delta method). phi = 0.9 inflates var(mean) 19-fold,
    which the naive 1/n would miss. Tolerance 12 %: each replicate's se^2 from B = 8 batches has a
    relative sd of sqrt(2 / 7) = 0.53, so the mean of 300 has 3.1 %; batches of m = 1000 samples bias
    se^2 of phi = 0.9 low by about 2 sum_k k rho_k / (m tau) = 2 * 90 / (1000 * 19) = 1 %."""
    n, reps, batches = 8000, 300, 8
    x = _ar1(np.random.default_rng(7), phi, n, reps)
    se = np.array([batch_errors(row, batches) for row in x])
    var_mean = (1 + phi) / ((1 - phi) * n)
    var_std = (1 + phi * phi) / ((1 - phi * phi) * 2 * n)
    assert np.mean(se[:, 0] ** 2) == pytest.approx(var_mean, rel=0.12)
    assert np.mean(se[:, 1] ** 2) == pytest.approx(var_std, rel=0.12)


def test_paired_errors():
    """Errors of differences from the batch-wise differences. Two independent AR(1) series (phi = 0.5):
    the variances add, 2 (1 + phi) / ((1 - phi) n) for the mean and 2 (1 + phi^2) / ((1 - phi^2) 2 n)
    for the std. x + e against x, e white of sd 0.1: only e is left, var(mean) = 0.01 / n, and the
    std changes by mean(x e) / sigma_x to first order, var 0.01 / n. Against itself: exactly 0.
    Tolerance 12 % as in test_batch_errors_match_theory (300 replicates, B = 8)."""
    n, reps, batches, phi = 8000, 300, 8, 0.5
    rng = np.random.default_rng(11)
    x, y = _ar1(rng, phi, n, reps), _ar1(rng, phi, n, reps)
    noisy = x + 0.1 * rng.standard_normal((reps, n))
    independent = np.array([batch_errors(a, batches, b) for a, b in zip(x, y, strict=True)])
    assert np.mean(independent[:, 0] ** 2) == pytest.approx(2 * (1 + phi) / ((1 - phi) * n), rel=0.12)
    assert np.mean(independent[:, 1] ** 2) == pytest.approx((1 + phi**2) / ((1 - phi**2) * n), rel=0.12)
    close = np.array([batch_errors(a, batches, b) for a, b in zip(noisy, x, strict=True)])
    assert np.mean(close[:, 0] ** 2) == pytest.approx(0.01 / n, rel=0.12)
    assert np.mean(close[:, 1] ** 2) == pytest.approx(0.01 / n, rel=0.12)
    assert batch_errors(x[0], batches, x[0]) == (0.0, 0.0)
