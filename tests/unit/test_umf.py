"""Minimum fluidisation velocity from pressure-drop series (PHYSICS.md 10).

Three kinds of data:
- the hinge bed: Delta P(t) = W + white noise of std S0 (the steady bed) + A max(0, u - U0) x(t),
  where x is a unit-variance AR(1) process with correlation time TAU, plus a start-up transient that
  the window t >= START_UP must cut off. Its std rises linearly from U0 and adds to the floor in
  quadrature: the very model `umf_fluctuation` fits, so it checks the mechanics (window, exact
  hinge, edges), not the location of a real onset;
- the bubbling bed, not generated from the fitted model: the two-phase theory's bubbles as shot
  noise (Poisson eruptions, each a decaying pressure pulse), with a sharp, known onset U0;
- the committed dry u_mf study's simulated series (tests/unit/data/umf_dry_pressure_drop.csv), against
  Ergun's u_mf at the bed's measured void fraction.
"""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from fluidsweep import numbers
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


def series_cases(series, velocities, seed):
    """One run per velocity, {velocity, t, pressure_drop_pa}, from `series(u, rng)`, one rng."""
    rng = np.random.default_rng(seed)
    runs = [(u, *series(u, rng)) for u in velocities]
    return [{"velocity": u, "t": t, "pressure_drop_pa": dp} for u, t, dp in runs]


def bed_cases(velocities, seed, u0=U0):
    return series_cases(lambda u, rng: bed_series(u, rng, u0), velocities, seed)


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


def bubbling_series(u, rng, size_exponent, rate=400.0, amplitude=60.0, tau=0.02):
    """(t, Delta P) of a bubbling bed at superficial velocity u: the two-phase theory (Toomey &
    Johnstone 1952, Chem. Eng. Prog. 48, 220) sends the gas in excess of u_mf = U0 through the bed as
    bubbles, so bubbles erupt at a rate proportional to u - U0 (`rate` per s per m/s, Poisson in
    time), each a pressure pulse of random sign and size, amplitude (h / 0.27)^q N(0, 1) with
    h = u - U0, decaying over tau; the steady bed's white noise S0 and the start-up transient of
    `bed_series` come on top. By Campbell's theorem the pulses' variance is rate h <a^2> tau / 2, so
    std grows as h^(1/2 + q): q = 0, bubbles of one size (a square-root onset); q = 1/2, bubbles
    growing with the excess gas (a linear rise, as Puncochar et al. 1985 measured); q = 1, faster.
    The signal is intermittent (a few bubbles per second just above U0), not Gaussian."""
    t = np.arange(int(round(DURATION / DT))) * DT
    h = max(u - U0, 0.0)
    arrivals = rng.integers(0, t.size, rng.poisson(rate * h * DURATION))
    kicks = np.zeros_like(t)
    np.add.at(kicks, arrivals, amplitude * (h / 0.27) ** size_exponent * rng.standard_normal(arrivals.size))
    pulses = lfilter([1.0], [1.0, -math.exp(-DT / tau)], kicks)
    return t, W + S0 * rng.standard_normal(t.size) + pulses + 800.0 * np.exp(-t / 0.03)


def bubbling_cases(size_exponent, seed):
    return series_cases(lambda u, rng: bubbling_series(u, rng, size_exponent), VELOCITIES, seed)


@pytest.mark.parametrize("size_exponent", [0.0, 0.5, 1.0])
def test_fluctuation_onset_of_a_bubbling_bed_within_its_velocity_bracket(size_exponent):
    # The data set is not the fitted model's: shot noise (intermittent, non-Gaussian), and for q = 0
    # and 1 a rise of another shape (std ~ h^0.5, h^1.5) than the hinge's linear one. A linear rise
    # extrapolated from a concave one (q = 0) lands below the onset, at the last steady velocity
    # (measured 0.598-0.606 over 20 seeds); from a convex one (q = 1) above it (0.642-0.655); q = 1/2:
    # 0.607-0.644. Without knowing the shape, the data locate the onset only within the bracket of
    # the measured velocities around it, (0.60, 0.66): that, less 0.005 m/s (a twelfth of the 0.06
    # spacing, for the q = 0 hug of the last steady point), is the tolerance.
    below, above = VELOCITIES[VELOCITIES < U0].max(), VELOCITIES[VELOCITIES > U0].min()
    for seed in range(3):
        fluct = umf_from_series(bubbling_cases(size_exponent, seed), start_up=START_UP)["fluctuation"]
        assert fluct["status"] == "located"
        assert below - 0.005 <= fluct["u_mf"] <= above, (seed, fluct["u_mf"])


@pytest.mark.parametrize("size_exponent", [0.0, 0.5, 1.0])
def test_fluctuation_uncertainty_covers_a_bubbling_onset(size_exponent):
    # The stated uncertainty must cover the true onset of data the fit's model did not make. Before
    # it included the rise's shape (the bracket's width / sqrt(12)), it stated about 0.002 m/s on
    # the one-size bubbles (q = 0) and missed U0 by 0.03 m/s (rms z 15 over 20 seeds). Now, over 20
    # seeds: max |z| 1.87, 1.22, 1.42 for q = 0, 1/2, 1 (rms 1.76, 0.54, 1.09). Weighting by a
    # kurtosis-corrected se(log std) instead made it worse (the intermittent points near the onset
    # lose weight, and the convex rise's hinge moved out of its bracket, z = 3.1). Bound: every
    # |z| < 3 over 6 seeds of each shape (a 3-sigma miss of a Gaussian error has probability
    # 0.003 a try, so 18 tries pass by chance with 0.95 if the error is right).
    for seed in range(6):
        fluct = umf_from_series(bubbling_cases(size_exponent, seed), start_up=START_UP)["fluctuation"]
        assert fluct["status"] == "located"
        z = (fluct["u_mf"] - U0) / fluct["uncertainty"]
        assert abs(z) < 3.0, (seed, fluct["u_mf"], fluct["uncertainty"])


# The committed dry study's bed void fraction below u_mf: mean summary.bed_void_fraction of its
# fixed-bed cases, 0.2 to 0.7 m/s (studies/umf-dry/results.parquet; README: 0.4407).
STUDY_EPS_MF = 0.4407


def test_fluctuation_onset_of_the_simulated_dry_bed_is_ergun():
    # The simulated thesis bed (studies/umf-dry: 9 velocities, window t >= 0.15 s, 201 samples each):
    # the hinge must find the step between 0.70 m/s (std 0.03 Pa, a fixed bed) and 0.75 m/s (5 Pa),
    # and agree with Ergun's u_mf at the bed's measured void fraction, 0.715 m/s, within 5 %: the
    # simulated fixed bed's pressure drop is 1.7-2.0 % below Ergun's, so it balances the weight at
    # 0.722 m/s (README), 1 % later, and the step is resolved to half the 0.05 m/s spacing (3.5 %).
    # Measured: 0.744 +/- 0.013 (3.9 % above Ergun).
    table = pd.read_csv(Path(__file__).parent / "data" / "umf_dry_pressure_drop.csv", comment="#")
    result = umf_from_series(table, start_up=0.15)
    fluct = result["fluctuation"]
    assert fluct["status"] == "located"
    assert 0.70 < fluct["u_mf"] <= 0.75
    ergun = numbers.u_mf_ergun(5e-4, 2600.0, 1.23, 1.8e-5, STUDY_EPS_MF)  # Table 4.1 glass in air
    assert ergun == pytest.approx(0.715, abs=1e-3)
    assert fluct["u_mf"] == pytest.approx(ergun, rel=0.05)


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
