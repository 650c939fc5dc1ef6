"""The intensity of segregation and the mixing rate constant (PHYSICS.md 10, thesis 4.2).

Local concentration of particle i: the fraction of colour 1 among its k = 20 nearest neighbours,
i itself NOT counted. Intensity of segregation I = standard deviation (population, ddof = 0) of
the local concentrations over all particles: 0.5 for a fully segregated bed less an interface
effect, sqrt(p (1 - p) / k) (0.1118 for p = 1/2) for a random mixture. The mixing rate constant k
comes from the fit I(t) = I_inf + (I_0 - I_inf) exp(-k t).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.optimize import OptimizeWarning, curve_fit
from scipy.spatial import cKDTree

NEIGHBOURS = 20
MIN_POINTS = 5  # fewer points than this (3 parameters + 2 degrees of freedom) cannot be fitted
# the output after the start must come before 2/k, where the decay still has e^-2 = 14 % of its
# amplitude; a faster decay is a step between two outputs and its fitted rate is noise (calibrated
# on synthetic series up to k dt = 2, tests/test_mixing.py)
MAX_RATE_TIMES_INTERVAL = 2.0
SIGNIFICANCE = 2.0  # a fitted amplitude or rate below 2 standard errors is not a measurement
# A bed whose intensity falls by less than this fraction of the way from I_0 to a random mixture did
# not mix: its rate is 0, whatever an exponential fitted to that small wobble says (a cohesive bed
# that barely moves gives a tiny, well-determined and fast "decay" otherwise)
MIN_MIXED_FRACTION = 0.1
RANDOM_INTENSITY = math.sqrt(0.25 / NEIGHBOURS)  # sqrt(p (1 - p) / k) at p = 1/2


def segregation_intensity(x, color, k: int = NEIGHBOURS) -> float:
    """Standard deviation over all particles of the fraction of colour 1 among each particle's k
    nearest neighbours (the particle itself excluded), by a KD-tree on the positions as given
    (N, d): 3D distances for pseudo-2D beds, where z is constant in planar beds.

    Returns NaN with k or fewer particles (no particle has k others).
    """
    x = np.asarray(x, dtype=float)
    c1 = np.asarray(color) == 1
    if len(x) <= k:
        return math.nan
    _, idx = cKDTree(x).query(x, k=k + 1)
    # column 0 is the particle itself (distance 0; coincident particles do not occur in a DEM bed)
    local = c1[idx[:, 1:]].mean(axis=1)
    return float(local.std())


def mixing_progress(intensity) -> float | None:
    """(I_first - I_last) / (I_first - I_random): the fraction of the way to a random mixture that the
    bed went during the series (0 unmixed, 1 random), straight from the data; None without two
    finite values. Defined for runs too short to fit a rate."""
    y = np.asarray(intensity, dtype=float)
    y = y[np.isfinite(y)]
    if y.size < 2 or y[0] <= RANDOM_INTENSITY:
        return None
    return float((y[0] - y[-1]) / (y[0] - RANDOM_INTENSITY))


def _decay(t, i_inf, i_0, rate):
    return i_inf + (i_0 - i_inf) * np.exp(-rate * t)


def fit_mixing_rate(t, intensity) -> dict:
    """Fit I(t) = I_inf + (I_0 - I_inf) exp(-k (t - t[0])) by bounded least squares (k >= 0, and
    I_inf, I_0 >= 0: an intensity is a standard deviation).

    t[0] is the gas start. The standard errors come from curve_fit's covariance scaled by the
    residual variance (absolute_sigma=False): the noise level of I(t) is not known beforehand and
    the residuals estimate it, assuming independent residuals of equal variance.

    Returns mixing_rate_per_s, mixing_rate_stderr, intensity_initial (I_0), intensity_final (I_inf),
    n_points, status and reason. status is "ok"; or "no_mixing", with rate 0 and NaN error (the
    series rises, or the fitted curve falls over the run by less than MIN_MIXED_FRACTION of the way
    from I_0 to a random mixture); or, with NaN rate and error: "not_enough_data" (fewer than
    MIN_POINTS finite points) or "unresolved" (a decay, but its amplitude or its rate is within
    SIGNIFICANCE standard errors of zero: slower than
    the run or faster than the output interval; or k times the first output interval is above
    MAX_RATE_TIMES_INTERVAL). Where status is not "ok", intensity_initial and
    intensity_final are the first and last measured values.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(intensity, dtype=float)
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    out = {
        "mixing_rate_per_s": math.nan,
        "mixing_rate_stderr": math.nan,
        "intensity_initial": float(y[0]) if len(y) else math.nan,
        "intensity_final": float(y[-1]) if len(y) else math.nan,
        "n_points": int(len(y)),
    }
    if len(y) < MIN_POINTS:
        return out | {
            "status": "not_enough_data",
            "reason": f"{len(y)} finite points after the gas start, at least {MIN_POINTS} needed",
        }
    order = np.argsort(t)
    t, y = t[order] - t[order][0], y[order]
    span = t[-1]
    if span <= 0.0:
        return out | {"status": "not_enough_data", "reason": "all points at the same time"}
    # Starting point: for a fixed k the model is linear in (I_inf, I_0 - I_inf), so scan k over a
    # log grid from a tenth of 1/span to ten per output interval, solving the linear least squares
    # at each (variable projection); the surface is not convex in k, and the scan finds the basin.
    dt_min = float(np.diff(t)[np.diff(t) > 0].min())
    best = (math.inf, None)
    for k0 in np.geomspace(0.1 / span, 10.0 / dt_min, 60):
        design = np.column_stack([np.ones_like(t), np.exp(-k0 * t)])
        (c_inf, amp), *_ = np.linalg.lstsq(design, y, rcond=None)
        cost = float(((design @ (c_inf, amp) - y) ** 2).sum())
        if cost < best[0]:
            best = (cost, (c_inf, c_inf + amp, k0))
    still = out | {"mixing_rate_per_s": 0.0, "status": "no_mixing"}
    if best[1][1] <= best[1][0]:
        return still | {"reason": "the series rises: the best exponential grows"}
    try:
        with warnings.catch_warnings():  # an unidentifiable fit gives inf covariance: judged below
            warnings.simplefilter("ignore", OptimizeWarning)
            start = (max(best[1][0], 0.0), max(best[1][1], 0.0), best[1][2])  # inside the bounds
            (i_inf, i_0, rate), cov = curve_fit(_decay, t, y, p0=start, bounds=([0.0, 0.0, 0.0], np.inf),
                                                method="trf", max_nfev=20000)
    except (RuntimeError, ValueError):
        return out | {"status": "unresolved",
                      "reason": "the least-squares fit did not converge: a decay too slow for the run to "
                                "separate I_inf from k"}
    err = np.sqrt(np.abs(np.diag(cov)))
    # stderr of the amplitude A = I_0 - I_inf: var(I_0) + var(I_inf) - 2 cov(I_0, I_inf)
    amp_err = math.sqrt(abs(cov[0, 0] + cov[1, 1] - 2.0 * cov[0, 1]))
    drop = (i_0 - i_inf) * (1.0 - math.exp(-rate * span))  # the fitted fall over the run
    if drop < MIN_MIXED_FRACTION * (i_0 - RANDOM_INTENSITY):
        return still | {
            "reason": f"the intensity fell by {drop:.3g} over the run, under {MIN_MIXED_FRACTION:g} of the "
                      f"way from I_0 = {i_0:.3g} to a random mixture ({RANDOM_INTENSITY:.3g}): "
                      "the bed did not mix",
        }
    if not (i_0 - i_inf > SIGNIFICANCE * amp_err):
        return out | {
            "status": "unresolved",
            "reason": f"fitted amplitude {i_0 - i_inf:.3g} is not {SIGNIFICANCE:g} standard errors "
                      f"({amp_err:.3g}) above zero: the decay is too slow for the run to separate I_inf "
                      "from k",
        }
    if not (rate > SIGNIFICANCE * err[2]):
        return out | {
            "status": "unresolved",
            "reason": f"fitted rate {rate:.3g} /s is not {SIGNIFICANCE:g} standard errors ({err[2]:.3g} "
                      f"/s) above zero: the decay is slower than the {span:.3g} s run or faster "
                      f"than the {dt_min:.3g} s output interval",
        }
    first = float(t[t > 0][0])
    if rate * first > MAX_RATE_TIMES_INTERVAL:
        return out | {
            "status": "unresolved",
            "reason": f"fitted decay time {1 / rate:.3g} s is under 1/{MAX_RATE_TIMES_INTERVAL:g} of the "
                      f"first output interval ({first:.3g} s): the outputs do not resolve the decay",
        }
    return out | {
        "mixing_rate_per_s": float(rate),
        "mixing_rate_stderr": float(err[2]),
        "intensity_initial": float(i_0),
        "intensity_final": float(i_inf),
        "status": "ok",
        "reason": None,
    }
