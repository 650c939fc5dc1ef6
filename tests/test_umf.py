"""Minimum fluidisation velocity from pressure-drop series (PHYSICS.md 10), on synthetic data.

The synthetic bed: Delta P(t) = W + white noise of std S0 (the steady bed) + A max(0, u - U0) x(t),
where x is a unit-variance AR(1) process with correlation time TAU (the bubbling fluctuation), plus a
start-up transient that the window t >= START_UP must cut off. The fluctuation's std therefore rises
linearly from U0 and adds to the floor in quadrature, the model `umf_fluctuation` fits.
"""

import math

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from fluidsweep.analysis.umf import (
    pressure_drop_stats,
    umf_change_percent,
    umf_classical,
    umf_fluctuation,
    umf_from_series,
)

W, S0, A, U0 = 1500.0, 2.0, 600.0, 0.63  # Pa, Pa, Pa s/m, m/s
DT, TAU, DURATION, START_UP = 1e-3, 5e-3, 2.0, 0.3  # s
VELOCITIES = np.linspace(0.3, 0.9, 11)  # U0 lies between two of them


def ar1(rng, n, phi):
    """Unit-variance AR(1) series x_i = phi x_{i-1} + sqrt(1 - phi^2) e_i, started stationary."""
    e = rng.standard_normal(n)
    e[0] /= math.sqrt(1.0 - phi**2)
    return lfilter([math.sqrt(1.0 - phi**2)], [1.0, -phi], e)


def bed_series(u, rng, u0=U0):
    """(t, Delta P) of the synthetic bed at superficial velocity u."""
    t = np.arange(int(round(DURATION / DT))) * DT
    fluct = A * max(u - u0, 0.0) * ar1(rng, t.size, math.exp(-DT / TAU))
    transient = 800.0 * np.exp(-t / 0.03)  # 800 Pa start-up kick, below 1e-2 Pa by t = START_UP
    return t, W + S0 * rng.standard_normal(t.size) + fluct + transient


def bed_cases(velocities, seed, u0=U0):
    rng = np.random.default_rng(seed)
    cases = []
    for u in velocities:
        t, dp = bed_series(u, rng, u0)
        cases.append({"velocity": u, "t": t, "pressure_drop_pa": dp})
    return cases


def test_stats_window_and_bartlett_error():
    # 400 AR(1) series with phi = exp(-0.2): the reported se(log std) must match both Bartlett's
    # analytic value sqrt((1 + phi^2) / (1 - phi^2) / (2 n)) and the scatter of log std over the
    # realisations. The scatter of a std from 400 samples is known to 1/sqrt(800) = 3.5 %: 12 % is
    # over 3 of those; the estimate's truncated autocorrelation sum is good to a few % at n = 1500.
    rng = np.random.default_rng(3)
    n, phi = 1500, math.exp(-0.2)
    t = np.arange(n + 100, dtype=float)
    log_std, errors = [], []
    for _ in range(400):
        x = np.concatenate([np.full(100, 1e6), 5.0 + ar1(rng, n, phi)])  # a huge transient before t = 100
        s = pressure_drop_stats(t, x, start_up=100.0)
        assert s["n"] == n
        log_std.append(math.log(s["std"]))
        errors.append(s["log_std_err"])
    analytic = math.sqrt((1.0 + phi**2) / (1.0 - phi**2) / (2.0 * n))
    assert np.mean(errors) == pytest.approx(analytic, rel=0.05)
    assert np.std(log_std) == pytest.approx(analytic, rel=0.12)
    # The window excludes the 1e6 transient: mean is 5 within 5 standard errors of the AR(1) mean
    # (sqrt(tau_int / n) with tau_int = (1 + phi) / (1 - phi)).
    assert s["mean"] == pytest.approx(5.0, abs=5.0 * math.sqrt((1 + phi) / (1 - phi) / n))


def test_stats_empty_or_short_window():
    t = np.linspace(0.0, 1.0, 101)
    with pytest.raises(ValueError, match="holds 0 samples"):
        pressure_drop_stats(t, np.ones_like(t), start_up=2.0)
    with pytest.raises(ValueError, match="holds 6 samples, need at least 10"):
        pressure_drop_stats(t, np.ones_like(t), start_up=0.95)


def test_fluctuation_onset_within_stated_uncertainty():
    # Over 10 seeds the known onset U0 must lie within 3 stated sigmas every time, and the sigmas
    # must be honest in both directions: the rms of (u_mf - U0) / sigma must be near 1 (its sampling
    # spread over 10 seeds is about 1/sqrt(20) = 0.22; 0.5 to 1.6 allows over 2.5 of those). A
    # stated sigma below a quarter of the velocity spacing (0.015 m/s) shows the hinge resolves the
    # onset between measured velocities rather than only bracketing it.
    z = []
    for seed in range(10):
        result = umf_from_series(bed_cases(VELOCITIES, seed), start_up=START_UP)
        fluct = result["fluctuation"]
        assert fluct["status"] == "located"
        assert fluct["uncertainty"] < 0.015
        lo, hi = fluct["interval"]
        assert lo <= fluct["u_mf"] <= hi
        z.append((fluct["u_mf"] - U0) / fluct["uncertainty"])
    assert np.max(np.abs(z)) < 3.0
    assert 0.5 < math.sqrt(np.mean(np.square(z))) < 1.6


def test_fluctuation_exact_hinge_unweighted():
    # Noise-free std values of the model itself, unit weights: the fit must return the breakpoint to
    # the optimiser's precision (1e-6 m/s, far below the 0.06 m/s spacing).
    std = np.sqrt(S0**2 + (A * np.maximum(VELOCITIES - U0, 0.0)) ** 2)
    fluct = umf_fluctuation(VELOCITIES, std)
    assert fluct["status"] == "located"
    assert fluct["u_mf"] == pytest.approx(U0, abs=1e-6)
    assert fluct["floor_std"] == pytest.approx(S0, rel=1e-6)
    assert fluct["slope"] == pytest.approx(A, rel=1e-6)


def test_fluctuation_no_step_and_too_few():
    # All velocities below U0: a steady bed throughout, u_mf above the range.
    steady = umf_from_series(bed_cases(np.linspace(0.2, 0.55, 8), seed=1), start_up=START_UP)["fluctuation"]
    assert steady["status"] == "above_range"
    assert math.isnan(steady["u_mf"])
    assert "u_mf > 0.55" in steady["message"]
    # All above U0: the std rises from the first velocity, u_mf below the range; the hinge's
    # extrapolation to the floor lands near U0 (seed-to-seed spread about 0.006 m/s; 0.03 is 5 of those).
    rising = umf_from_series(bed_cases(np.linspace(0.7, 1.2, 8), seed=1), start_up=START_UP)["fluctuation"]
    assert rising["status"] == "below_range"
    assert "u_mf < 0.7" in rising["message"]
    assert rising["extrapolated"] == pytest.approx(U0, abs=0.03)
    # Three velocities cannot fit a three-parameter hinge with any residual freedom.
    few = umf_fluctuation([0.5, 0.6, 0.7], [2.0, 2.0, 40.0])
    assert few["status"] == "not_enough_data"
    assert math.isnan(few["u_mf"])


def ergun_overshoot(u, u_peak, overshoot=0.06, decay=0.05):
    """Mean Delta P: Ergun rise a u + b u^2 (70 % viscous at the peak) up to W (1 + overshoot) at
    u_peak, then an exponential fall (scale `decay`) to the bed weight W."""
    peak = W * (1.0 + overshoot)
    a, b = 0.7 * peak / u_peak, 0.3 * peak / u_peak**2
    return np.where(u <= u_peak, a * u + b * u**2, W * (1.0 + overshoot * np.exp(-(u - u_peak) / decay)))


@pytest.mark.parametrize("refine", [False, True])
def test_classical_overshoot_location(refine):
    # For a single-peaked curve the true maximum lies between the neighbours of the largest sample:
    # `interval` must contain it for every peak position, and the error stays within 2 stated sigmas
    # (half-width / sqrt(3) of that bracket; the largest error a kinked peak gives is 0.045 m/s with
    # 0.06 m/s spacing, 1.3 sigmas).
    for u_peak in np.linspace(0.42, 0.78, 25):
        result = umf_classical(VELOCITIES, ergun_overshoot(VELOCITIES, u_peak), refine=refine)
        assert result["status"] == "located"
        lo, hi = result["interval"]
        assert lo <= u_peak <= hi
        assert abs(result["u_mf"] - u_peak) < 2.0 * result["uncertainty"]
    # A smooth symmetric peak: the parabola is exact for a parabola's vertex.
    smooth = umf_classical(VELOCITIES, W - 1e3 * (VELOCITIES - 0.613) ** 2, refine=True)
    assert smooth["u_mf"] == pytest.approx(0.613, abs=1e-9)


def test_classical_edges_and_too_few():
    rising = umf_classical(VELOCITIES, ergun_overshoot(VELOCITIES, 2.0))
    assert rising["status"] == "above_range"
    assert "u_mf >= 0.9" in rising["message"]
    falling = umf_classical(VELOCITIES, W * (1.0 + np.exp(-VELOCITIES)))
    assert falling["status"] == "below_range"
    assert umf_classical([0.5, 0.6], [1.0, 2.0])["status"] == "not_enough_data"


def test_change_percent():
    # 100 (1.3 / 1.0 - 1) = 30 %; first-order error 100 * 1.3 * sqrt(0.01^2 + 0.01^2) = 1.8385 %.
    value, err = umf_change_percent(1.3, 1.0, 0.013, 0.01)
    assert value == pytest.approx(30.0, rel=1e-12)
    assert err == pytest.approx(130.0 * math.sqrt(2.0) * 0.01, rel=1e-12)
    assert umf_change_percent(0.5, 0.625) == pytest.approx((-20.0, 0.0), rel=1e-12)
    with pytest.raises(ValueError, match="positive"):
        umf_change_percent(0.5, 0.0)


def test_from_series_dataframe_matches_list():
    # The long table and the list of runs are the same data: identical results.
    cases = bed_cases(VELOCITIES, seed=4)
    table = pd.concat(
        [
            pd.DataFrame({"velocity": c["velocity"], "t": c["t"], "pressure_drop_pa": c["pressure_drop_pa"]})
            for c in cases
        ]
    )
    from_list = umf_from_series(cases[::-1], start_up=START_UP, umf_dry=0.5, umf_dry_err=0.005)
    from_table = umf_from_series(table, start_up=START_UP, umf_dry=0.5, umf_dry_err=0.005)
    np.testing.assert_array_equal(from_list["velocity"], VELOCITIES)
    np.testing.assert_array_equal(from_list["std_dp"], from_table["std_dp"])
    assert from_list["fluctuation"]["u_mf"] == from_table["fluctuation"]["u_mf"]
    value, err = umf_change_percent(
        from_list["fluctuation"]["u_mf"], 0.5, from_list["fluctuation"]["uncertainty"], 0.005
    )
    assert from_table["change_percent"] == pytest.approx(value, rel=1e-12)
    assert from_table["change_percent_err"] == pytest.approx(err, rel=1e-12)
    with pytest.raises(ValueError, match="lacks columns"):
        umf_from_series(table.drop(columns="t"), start_up=START_UP)
