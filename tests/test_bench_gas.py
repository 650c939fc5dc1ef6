"""`fluidsweep bench gas --quick`: the table it writes, and its batch-means errors on known series."""

import argparse
import math

import numpy as np
import pandas as pd
import pytest

from fluidsweep.bench import gas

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
    return pd.read_csv(out / "gas.csv")


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("gas"))


def test_table_structure(table):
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
    se = np.array([gas.batch_errors(row, batches) for row in x])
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
    independent = np.array([gas.batch_errors(a, batches, b) for a, b in zip(x, y, strict=True)])
    assert np.mean(independent[:, 0] ** 2) == pytest.approx(2 * (1 + phi) / ((1 - phi) * n), rel=0.12)
    assert np.mean(independent[:, 1] ** 2) == pytest.approx((1 + phi**2) / ((1 - phi**2) * n), rel=0.12)
    close = np.array([gas.batch_errors(a, batches, b) for a, b in zip(noisy, x, strict=True)])
    assert np.mean(close[:, 0] ** 2) == pytest.approx(0.01 / n, rel=0.12)
    assert np.mean(close[:, 1] ** 2) == pytest.approx(0.01 / n, rel=0.12)
    assert gas.batch_errors(x[0], batches, x[0]) == (0.0, 0.0)
