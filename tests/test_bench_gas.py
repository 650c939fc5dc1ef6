"""`fluidsweep bench gas --quick`: the table it writes, and its batch-means errors on known series."""

import argparse
import math

import numpy as np
import pandas as pd
import pytest

from fluidsweep.bench import gas

COLUMNS = {
    "knob", "value", "reference", "cells", "cells_across", "gas_substeps", "gas_tolerance", "mean_pa",
    "se_mean_pa", "std_pa", "se_std_pa", "d_mean_pa", "d_mean_err_pa", "d_std_pa", "d_std_err_pa",
    "mean_over_weight", "iterations_per_step", "cpu_per_sim_s", "wall_per_sim_s", "cpu_vs_ref", "status",
}


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    out = tmp_path_factory.mktemp("gas")
    parser = argparse.ArgumentParser()
    gas.add_arguments(parser)
    assert gas.main(parser.parse_args(["--quick", "--out", str(out)])) == 0
    assert "| knob | value | ref |" in (out / "gas.md").read_text()
    return pd.read_csv(out / "gas.csv")


def test_table_structure(table):
    assert COLUMNS <= set(table.columns)
    assert (table["status"] == "ok").all()
    groups = {k: list(g["value"].astype(str)) for k, g in table.groupby("knob", sort=False)}
    assert groups == {
        "cells_across": ["5", "10"],
        "gas_substeps": ["10", "20"],
        "gas_tolerance": ["1e-06", "0.0001"],
        "repeat": ["base", "base, v + 1e-06 m/s noise"],
    }
    for col in ("mean_pa", "std_pa", "se_mean_pa", "se_std_pa", "cpu_per_sim_s", "iterations_per_step"):
        assert (table[col] > 0).all(), col


def test_reference_rows(table):
    """One reference per knob, its most accurate value (finest grid, fewest substeps, tightest
    tolerance), whose differences are exactly zero; every other row has a positive finite error."""
    refs = table[table["reference"]]
    assert list(refs["knob"]) == ["cells_across", "gas_substeps", "gas_tolerance", "repeat"]
    assert list(refs["value"].astype(str)) == ["10", "10", "1e-06", "base"]
    for col in ("d_mean_pa", "d_std_pa", "d_mean_err_pa", "d_std_err_pa"):
        assert (refs[col] == 0.0).all(), col
    assert (refs["cpu_vs_ref"] == 1.0).all()
    others = table[~table["reference"]]
    for col in ("d_mean_err_pa", "d_std_err_pa"):
        assert others[col].map(lambda v: math.isfinite(v) and v > 0).all(), col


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
