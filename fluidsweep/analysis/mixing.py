"""The intensity of segregation and the mixing rate constant (PHYSICS.md 10, thesis 4.2).

Local concentration of particle i: the fraction of colour 1 among its k = 20 nearest neighbours,
i itself NOT counted. Intensity of segregation I = standard deviation (population, ddof = 0) of
the local concentrations over all particles: 0.5 for a fully segregated bed less an interface
effect. A random mixture of this bed has I_r (`random_intensity`: the colours shuffled over the
bed's own neighbour lists), close to the analytic sqrt(p (1 - p) / k) (0.1118 at p = 1/2), which
ignores that neighbour lists overlap and that a shuffle keeps the colour counts. The mixing rate
constant k comes from the fit I(t) = I_r + (I_0 - I_r) exp(-k t) with I_r fixed: a run that does
not reach a random mixture cannot identify a free asymptote. The free fit is kept as a diagnostic.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit, least_squares
from scipy.spatial import cKDTree
from scipy.stats import t as student_t

NEIGHBOURS = 20
SHUFFLES = 20  # colourings averaged in I_r: its shuffle-to-shuffle sd over sqrt(20) (< 0.001)
BATCHES = 6  # batch means of the residuals: 6 batches, and 12 for the extrapolation
MIN_POINTS = 4 * BATCHES  # two points in each of the 12 short batches
# the output after the start must come before 2/k, where the decay still has e^-2 = 14 % of its
# amplitude; a faster decay is a step between two outputs and its fitted rate is noise
MAX_RATE_TIMES_INTERVAL = 2.0
SIGNIFICANCE = 2.0  # a fitted amplitude or rate below 2 standard errors is not a measurement
# A bed whose intensity falls by less than this fraction of the way from I_0 to I_r did not mix:
# its rate is 0, whatever an exponential fitted to that small wobble says
MIN_MIXED_FRACTION = 0.1
MIXED_FRACTION = 0.9  # mixing_time: the time to get 90 % of the way from the first value to I_r


def analytic_random_intensity(p: float = 0.5, k: int = NEIGHBOURS) -> float:
    """sqrt(p (1 - p) / k): the sd of a Binomial(k, p) / k local concentration."""
    return math.sqrt(p * (1.0 - p) / k)


RANDOM_INTENSITY = analytic_random_intensity()


def neighbour_lists(x, k: int = NEIGHBOURS) -> np.ndarray:
    """(N, k) indices of each particle's k nearest neighbours (itself excluded), by a KD-tree on
    the positions as given (3D distances; z is constant in planar beds)."""
    x = np.asarray(x, dtype=float)
    _, idx = cKDTree(x).query(x, k=k + 1)
    # column 0 is the particle itself (distance 0; coincident particles do not occur in a DEM bed)
    return idx[:, 1:]


def segregation_intensity(x, color, k: int = NEIGHBOURS) -> float:
    """Standard deviation over all particles of the fraction of colour 1 among each particle's k
    nearest neighbours. NaN with k or fewer particles (no particle has k others)."""
    if len(x) <= k:
        return math.nan
    c1 = np.asarray(color) == 1
    return float(c1[neighbour_lists(x, k)].mean(axis=1).std())


def random_intensity(x, color, k: int = NEIGHBOURS, shuffles: int = SHUFFLES, seed: int = 0) -> float:
    """I_r: the rms of the intensity of segregation over `shuffles` random permutations of the
    colours over the particles, on the bed's own neighbour lists (so that I_r^2 estimates the
    exact E[I^2] of a shuffle, tests/unit/test_mixing.py). Pass x and color in particle-id order for a
    result that does not depend on the run's order. NaN with k or fewer particles."""
    if len(x) <= k:
        return math.nan
    idx = neighbour_lists(x, k)
    c1 = np.asarray(color) == 1
    rng = np.random.default_rng(seed)
    return float(np.sqrt(np.mean([rng.permutation(c1)[idx].mean(axis=1).var() for _ in range(shuffles)])))


def mixing_progress(intensity, i_r: float = RANDOM_INTENSITY) -> float | None:
    """(I_first - I_last) / (I_first - I_r): the fraction of the way to a random mixture that the
    bed went during the series (0 unmixed, 1 random), straight from the data; None without two
    finite values. Defined for runs too short to fit a rate."""
    y = np.asarray(intensity, dtype=float)
    y = y[np.isfinite(y)]
    if y.size < 2 or y[0] <= i_r:
        return None
    return float((y[0] - y[-1]) / (y[0] - i_r))


def mixing_time(t, intensity, i_r: float, fraction: float = MIXED_FRACTION) -> float:
    """The time from the first point until I first falls to I_first - fraction (I_first - I_r),
    linearly interpolated between the two outputs around the crossing; NaN if never reached."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(intensity, dtype=float)
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    if y.size < 2 or not y[0] > i_r:
        return math.nan
    level = y[0] - fraction * (y[0] - i_r)
    below = np.nonzero(y <= level)[0]
    if below.size == 0:
        return math.nan
    j = below[0]
    return float(t[j - 1] + (y[j - 1] - level) / (y[j - 1] - y[j]) * (t[j] - t[j - 1]) - t[0])


def _batch_variance(r, jac, cinv, batches: int) -> float:
    """Long-run variance of the residuals by batch means: sum_b L_b m_b^2 / B, divided by its
    expected value for unit white noise, (1/B) sum_b L_b [P (I - H) P^T]_bb (P: batch averaging,
    H = J C J^T the fit's hat matrix), so that it is exact for white noise although the fit
    absorbed part of the residuals' slow component."""
    parts = np.array_split(np.arange(len(r)), batches)
    means = np.array([r[p].mean() for p in parts])
    lengths = np.array([len(p) for p in parts])
    jbar = np.array([jac[p].mean(axis=0) for p in parts])  # P J
    white = 1.0 - lengths * np.einsum("bi,ij,bj->b", jbar, cinv, jbar)  # L_b [P (I - H) P^T]_bb
    return float((lengths * means**2).sum() / white.sum())


def batch_means_covariance(r, jac) -> tuple[np.ndarray, float]:
    """The parameter covariance C s^2 (C = (J^T J)^-1) with s^2 the residuals' long-run variance,
    which holds for autocorrelated residuals slow on the scale of the points' spacing and fast
    on the decay's. s^2 by batch means (`_batch_variance`), extrapolated in the batch length L:
    V(L) = s^2 - c / L for short-memory noise, so s^2 = 2 V(L) - V(L / 2) with BATCHES and
    2 BATCHES batches (floored at V(L)). Then scaled by t_5(0.8413)^2, so that one standard error
    is a 68 % interval with BATCHES - 1 degrees of freedom. Returns (covariance, s^2)."""
    cinv = np.linalg.inv(jac.T @ jac)
    v_long = _batch_variance(r, jac, cinv, BATCHES)
    v_short = _batch_variance(r, jac, cinv, 2 * BATCHES)
    s2 = max(2.0 * v_long - v_short, v_long)
    widen = student_t.ppf(0.5 * (1.0 + math.erf(1.0 / math.sqrt(2.0))), BATCHES - 1)
    return cinv * s2 * widen**2, s2


def _free_fit(t, y, start) -> tuple[float, float]:
    """Diagnostic: (k, I_inf) of the fit with a free asymptote, NaN where it does not converge."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", OptimizeWarning)
            (i_inf, _, rate), _ = curve_fit(lambda t, a, b, k: a + (b - a) * np.exp(-k * t), t, y,
                                            p0=start, bounds=([0.0, 0.0, 0.0], np.inf), max_nfev=20000)
        return float(rate), float(i_inf)
    except (RuntimeError, ValueError):
        return math.nan, math.nan


def fit_mixing_rate(t, intensity, i_r: float = RANDOM_INTENSITY) -> dict:
    """Fit I(t) = I_r + A exp(-k (t - t[0])), A = I_0 - I_r >= 0, k >= 0, I_r fixed, by least
    squares; t[0] is the gas start. Errors by batch means over the residuals
    (`batch_means_covariance`), calibrated on AR(1) series in tests/unit/test_mixing.py.

    Returns mixing_rate_per_s, mixing_rate_stderr, intensity_fit_initial (I_0),
    intensity_fit_asymptote (I_r), free_fit_rate_per_s and free_fit_asymptote (the diagnostic fit
    with I_inf free), n_points, status and reason. status is "ok"; or "no_mixing", with rate 0 and
    NaN error (the series does not fall, or the fitted curve falls over the run by less than
    MIN_MIXED_FRACTION of the way from I_0 to I_r); or, with NaN rate and error:
    "not_enough_data" (fewer than MIN_POINTS finite points) or "unresolved" (the amplitude or the
    rate within SIGNIFICANCE standard errors of zero, or k times the first output interval above
    MAX_RATE_TIMES_INTERVAL).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(intensity, dtype=float)
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    out = {"mixing_rate_per_s": math.nan, "mixing_rate_stderr": math.nan,
           "intensity_fit_initial": math.nan, "intensity_fit_asymptote": float(i_r),
           "free_fit_rate_per_s": math.nan, "free_fit_asymptote": math.nan, "n_points": int(len(y))}
    if len(y) < MIN_POINTS:
        return out | {"status": "not_enough_data",
                      "reason": f"{len(y)} finite points after the gas start, at least {MIN_POINTS} needed"}
    order = np.argsort(t)
    t, y = t[order] - t[order][0], y[order]
    span, first = t[-1], t[1]
    if first <= 0.0:
        return out | {"status": "not_enough_data", "reason": "two points at the gas start"}
    # start: for fixed k the model is linear in A; scan k from 0.1 / span to 10 per output interval
    z = y - i_r
    best = (math.inf, 0.0, 0.0)
    for k0 in np.geomspace(0.1 / span, 10.0 / first, 60):
        e = np.exp(-k0 * t)
        amp = float(e @ z / (e @ e))
        cost = float(((amp * e - z) ** 2).sum())
        if cost < best[0]:
            best = (cost, amp, k0)
    if best[1] <= 0.0:
        return out | {"mixing_rate_per_s": 0.0, "status": "no_mixing",
                      "reason": f"the series does not fall towards I_r = {i_r:.3g}"}

    def residual(p):
        return p[0] * np.exp(-p[1] * t) - z

    def jacobian(p):
        e = np.exp(-p[1] * t)
        return np.column_stack([e, -p[0] * t * e])

    sol = least_squares(residual, best[1:], jac=jacobian, bounds=([0.0, 0.0], np.inf), method="trf")
    amp, rate = (float(v) for v in sol.x)
    free_rate, free_inf = _free_fit(t, y, (i_r, i_r + amp, rate))
    out |= {"intensity_fit_initial": i_r + amp, "free_fit_rate_per_s": free_rate,
            "free_fit_asymptote": free_inf}
    drop = amp * (1.0 - math.exp(-rate * span))
    if drop < MIN_MIXED_FRACTION * amp or amp == 0.0:
        return out | {
            "mixing_rate_per_s": 0.0, "status": "no_mixing",
            "reason": f"the fitted intensity fell by {drop:.3g} over the run, under "
                      f"{MIN_MIXED_FRACTION:g} of the way from I_0 = {i_r + amp:.3g} to I_r = {i_r:.3g}: "
                      "the bed did not mix"}
    cov, _ = batch_means_covariance(residual(sol.x), jacobian(sol.x))
    amp_err, rate_err = (math.sqrt(v) for v in np.diag(cov))
    if not amp > SIGNIFICANCE * amp_err:
        return out | {"status": "unresolved",
                      "reason": f"fitted amplitude {amp:.3g} is not {SIGNIFICANCE:g} standard errors "
                                f"({amp_err:.3g}) above zero"}
    if not rate > SIGNIFICANCE * rate_err:
        return out | {"status": "unresolved",
                      "reason": f"fitted rate {rate:.3g} /s is not {SIGNIFICANCE:g} standard errors "
                                f"({rate_err:.3g} /s) above zero: the decay is slower than the "
                                f"{span:.3g} s run or faster than the {first:.3g} s output interval"}
    if rate * first > MAX_RATE_TIMES_INTERVAL:
        return out | {"status": "unresolved",
                      "reason": f"fitted decay time {1 / rate:.3g} s is under 1/{MAX_RATE_TIMES_INTERVAL:g} "
                                f"of the first output interval ({first:.3g} s): the outputs do not "
                                "resolve the decay"}
    return out | {"mixing_rate_per_s": rate, "mixing_rate_stderr": rate_err, "status": "ok",
                  "reason": None}
