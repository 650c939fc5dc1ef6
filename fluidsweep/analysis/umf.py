"""Minimum fluidisation velocity from pressure-drop time series (PHYSICS.md 10).

Two definitions, side by side:

- fluctuation: below u_mf the bed's pressure drop is steady, above it fluctuates; u_mf is where the
  standard deviation of Delta P(t) steps up. Located by a continuous hinge fit (`umf_fluctuation`).
- classical: the velocity of the maximum of the mean Delta P against u (`umf_classical`).

Every locator returns a dict with a `status`: "located", "not_enough_data", "below_range" (u_mf is
below the lowest measured velocity) or "above_range" (above the highest), and a readable `message`.
"""

import math

import numpy as np
from scipy.optimize import brentq, least_squares, minimize_scalar
from scipy.stats import f as f_dist

FLUCTUATION_MIN_POINTS = 4  # the hinge model has 3 parameters: one residual degree of freedom at least
CLASSICAL_MIN_POINTS = 3  # a maximum needs a neighbour on each side
STEP_SIGNIFICANCE = 0.01  # F-test level at which the hinge must beat a constant std
SCAN_POINTS = 121  # breakpoints scanned (then refined); the grid step is (scan range) / 120


def pressure_drop_stats(t, dp, start_up: float, min_samples: int = 10) -> dict:
    """Mean, standard deviation (ddof = 1) and count of Delta P(t) over the window t >= start_up.

    Also `log_std_err`, the standard error of log(std) for a correlated stationary Gaussian series
    (Bartlett): var(s^2) / sigma^4 = (2 / n) (1 + 2 sum_k rho_k^2), so
    se(log s) = sqrt((1 + 2 sum_k rho_k^2) / (2 n)); the autocorrelations rho_k are summed up to the
    first lag where rho_k <= 0. Raises ValueError when the window holds fewer than `min_samples`
    samples (or fewer than 3).
    """
    t = np.asarray(t, dtype=float)
    dp = np.asarray(dp, dtype=float)
    if t.shape != dp.shape or t.ndim != 1:
        raise ValueError(f"t and pressure drop must be 1-D of equal length, got {t.shape} and {dp.shape}")
    window = dp[t >= start_up - 1e-12 * max(1.0, abs(start_up))]  # as the run summary's window
    need = max(int(min_samples), 3)
    if window.size < need:
        span = f"{t.min():g} to {t.max():g} s" if t.size else "nothing"
        raise ValueError(
            f"pressure-drop window t >= {start_up:g} s holds {window.size} samples, need at least {need} "
            f"(series spans {span})"
        )
    n = window.size
    x = window - window.mean()
    spectrum = np.fft.rfft(x, 2 * n)
    acov = np.fft.irfft(spectrum * spectrum.conj())[:n]
    rho = acov[1:] / acov[0] if acov[0] > 0.0 else np.zeros(n - 1)
    positive = np.flatnonzero(rho <= 0.0)
    rho = rho[: positive[0] if positive.size else rho.size]
    return {
        "mean": float(window.mean()),
        "std": float(window.std(ddof=1)),
        "n": int(n),
        "log_std_err": float(math.sqrt((1.0 + 2.0 * np.sum(rho**2)) / (2.0 * n))),
    }


def _sorted_pairs(velocities, values, name: str):
    u = np.asarray(velocities, dtype=float)
    y = np.asarray(values, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        raise ValueError(f"velocities and {name} must be 1-D of equal length, got {u.shape} and {y.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ValueError(f"velocities and {name} must be finite")
    order = np.argsort(u)
    u, y = u[order], y[order]
    if np.any(np.diff(u) <= 0.0):
        raise ValueError("velocities must be distinct")
    return u, y


def _not_enough(method: str, n: int, need: int) -> dict:
    return {
        "status": "not_enough_data",
        "u_mf": math.nan,
        "uncertainty": math.nan,
        "method": method,
        "message": f"{n} velocities given, {method} needs at least {need}",
    }


def _hinge_fit(u, log_s, weight, breakpoint: float):
    """Weighted least squares of the hinge in log std at a fixed breakpoint: (SSE, log a, log k).

    log std(u) = 0.5 log(a^2 + k^2 h^2), h = max(0, u - u_b); the Jacobian in (log a, log k) is
    (q, 1 - q) with q = a^2 / (a^2 + k^2 h^2).
    """
    h = np.maximum(u - breakpoint, 0.0)
    log_h2 = 2.0 * np.log(np.where(h > 0.0, h, 1.0))
    rising = h > 0.0

    def model(p):
        out = np.full(u.shape, p[0])
        out[rising] = 0.5 * np.logaddexp(2.0 * p[0], 2.0 * p[1] + log_h2[rising])
        return out

    def jac(p):
        q = np.ones(u.shape)
        q[rising] = np.exp(2.0 * p[0] - 2.0 * model(p)[rising])
        return np.column_stack([q, 1.0 - q]) * weight[:, None]

    floor = log_s[~rising]
    log_a0 = float(floor.mean()) if floor.size else float(log_s.min()) - 1.0
    top = int(np.argmax(h))
    rise = max(math.exp(2.0 * log_s[top]) - math.exp(2.0 * log_a0), 1e-6 * math.exp(2.0 * log_s[top]))
    start = (log_a0, 0.5 * math.log(rise) - math.log(max(h[top], 1e-300)))
    fit = least_squares(lambda p: (model(p) - log_s) * weight, start, jac=jac)
    return float(2.0 * fit.cost), float(fit.x[0]), float(fit.x[1])


def umf_fluctuation(velocities, std_dp, log_std_err=None) -> dict:
    """u_mf where the standard deviation of Delta P steps up, by a continuous hinge fit.

    Model: std(u) = sqrt(a^2 + k^2 max(0, u - u_mf)^2). Above u_mf the fluctuation's standard
    deviation grows linearly with u - u_mf (Puncochar et al. 1985, Chem. Eng. Commun. 35, 81), and the
    steady bed's floor `a` (noise, residual vibration) adds to it in quadrature as an independent
    signal. The fit is least squares in log std: a standard deviation estimated from a finite series
    has a relative sampling error, so log std has errors of comparable size at every velocity and
    neither the floor nor the largest values dominate. With `log_std_err` (one standard error of
    log std per velocity, e.g. `pressure_drop_stats(...)["log_std_err"]`) the fit is weighted by
    them; this matters because a bubbling bed's pressure signal is correlated in time, so its std is
    far less certain than the steady bed's white noise.

    The breakpoint is scanned on a grid from u_min - (u_max - u_min) (clipped at 0) to u_max; at
    each breakpoint a and k are fitted, so the hinge may sit between measured velocities. u_mf is
    the breakpoint of least (weighted) SSE, refined by a bounded scalar minimisation around the best
    grid point. Its uncertainty is the profile-likelihood interval
    {u_b : SSE(u_b) <= SSE_min + c}, the 68 % (Delta chi^2 = 1) interval for one parameter, with the
    residual variance c = SSE_min / (n - 3) for unit weights, and c = max(1, SSE_min / (n - 3)) with
    given errors (scaled up when the scatter exceeds them). That interval takes the linear rise as
    right; between two measured velocities the data cannot tell a linear rise from a concave one
    (which puts the hinge at the last steady velocity) or a convex one (past the onset), so
    `uncertainty` adds in quadrature to the interval's half-width the standard deviation of a
    uniform error over the bracket of measured velocities around u_mf, its width / sqrt(12)
    (`bracket`; the profile half-width alone is `profile_uncertainty`).

    The step must be significant: an F-test of the hinge (3 parameters) against a constant std
    (1 parameter) at level STEP_SIGNIFICANCE. No significant step means a flat std, read as a steady
    bed over the whole range ("above_range"). A best breakpoint below u_min means the std already
    rises from the first velocity ("below_range"; the extrapolated breakpoint is given as
    `extrapolated`).
    """
    method = "hinge fit of log std(Delta P), sqrt(a^2 + k^2 max(0, u - u_mf)^2)"
    u, s = _sorted_pairs(velocities, std_dp, "std_dp")
    n = u.size
    if n < FLUCTUATION_MIN_POINTS:
        return _not_enough(method, n, FLUCTUATION_MIN_POINTS)
    if np.any(s <= 0.0):
        raise ValueError("standard deviations must be positive")
    log_s = np.log(s)
    if log_std_err is None:
        weight = np.ones(n)
    else:
        err = np.asarray(log_std_err, dtype=float)
        if err.shape != (n,) or not np.all(err > 0.0):
            raise ValueError("log_std_err must hold one positive standard error per velocity")
        weight = 1.0 / err[np.argsort(np.asarray(velocities, dtype=float))]
    lo = max(0.0, u[0] - (u[-1] - u[0]))
    grid = np.linspace(lo, u[-1], SCAN_POINTS)

    def profile(b):
        return _hinge_fit(u, log_s, weight, b)[0]

    sse = np.array([profile(b) for b in grid])
    best = int(np.argmin(sse))
    refined = minimize_scalar(
        profile, bounds=(grid[max(best - 1, 0)], grid[min(best + 1, grid.size - 1)]), method="bounded"
    )
    u_b = float(refined.x) if refined.fun < sse[best] else float(grid[best])
    sse_min, log_a, log_k = _hinge_fit(u, log_s, weight, u_b)
    sse_const = float((((log_s - np.average(log_s, weights=weight**2)) * weight) ** 2).sum())
    dof = n - 3
    if sse_min > 0.0:
        p_value = float(f_dist.sf(max(sse_const - sse_min, 0.0) / 2.0 / (sse_min / dof), 2, dof))
    else:
        p_value = 0.0
    result = {
        "method": method,
        "p_value": p_value,
        "floor_std": math.exp(log_a),
        "slope": math.exp(log_k),
        "breakpoints": grid,
        "sse": sse,
    }
    if p_value >= STEP_SIGNIFICANCE:
        return result | {
            "status": "above_range",
            "u_mf": math.nan,
            "uncertainty": math.nan,
            "message": f"no significant step in std(Delta P) (F-test p = {p_value:.3g}): the bed is steady "
            f"over the measured range, u_mf > {u[-1]:g}",
        }
    if u_b < u[0]:
        return result | {
            "status": "below_range",
            "u_mf": math.nan,
            "uncertainty": math.nan,
            "extrapolated": u_b,
            "message": f"std(Delta P) rises from the lowest velocity: u_mf < {u[0]:g} "
            f"(hinge extrapolates to {u_b:.4g})",
        }
    scale = sse_min / dof if log_std_err is None else max(1.0, sse_min / dof)
    threshold = sse_min + scale
    interval_lo = _crossing(profile, grid[grid < u_b][::-1], u_b, threshold)
    interval_hi = _crossing(profile, grid[grid > u_b], u_b, threshold)
    half = 0.5 * (interval_hi - interval_lo)
    below, above = float(u[u <= u_b].max()), float(u[u > u_b].min()) if u_b < u[-1] else float(u[-1])
    total = math.hypot(half, (above - below) / math.sqrt(12.0))
    return result | {
        "status": "located",
        "u_mf": u_b,
        "uncertainty": total,
        "profile_uncertainty": half,
        "interval": (interval_lo, interval_hi),
        "bracket": (below, above),
        "message": f"u_mf = {u_b:.4g} +/- {total:.2g} (hinge fit, F-test p = {p_value:.2g})",
    }


def _crossing(profile, outward, start: float, threshold: float) -> float:
    """Where profile(u_b) first rises through `threshold` going from `start` along the grid `outward`.

    Root-found (Brent) between the last grid point below the threshold and the first above; the last
    grid point when the profile stays below it to the end of the scan.
    """
    inside = start
    for b in outward:
        if profile(b) > threshold:
            return float(brentq(lambda x: profile(x) - threshold, inside, b, xtol=1e-12 * max(abs(b), 1.0)))
        inside = b
    return float(inside)


def umf_classical(velocities, mean_dp, refine: bool = False) -> dict:
    """u_mf as the velocity of the maximum of mean Delta P against u (classical definition).

    The velocity of the largest measured mean; with `refine`, the vertex of the parabola through it
    and its two neighbours (clipped to them). The default is no refinement: a bed's overshoot is a
    kink (the Ergun rise meets the fall to the bed weight), where a parabola is biased; it helps only
    for a smooth, symmetric peak. For a single-peaked curve the maximum lies between the neighbours
    of the largest sample, `interval`; `uncertainty` is the standard deviation of a uniform
    distribution over it, half-width / sqrt(3). A maximum at the highest velocity means Delta P is
    still rising ("above_range"); at the lowest, that it falls over the whole range ("below_range").
    """
    method = "maximum of mean Delta P" + (
        ", parabola through the maximum and its neighbours" if refine else ""
    )
    u, m = _sorted_pairs(velocities, mean_dp, "mean_dp")
    n = u.size
    if n < CLASSICAL_MIN_POINTS:
        return _not_enough(method, n, CLASSICAL_MIN_POINTS)
    i = int(np.argmax(m))
    edge = {"u_mf": math.nan, "uncertainty": math.nan, "method": method, "max_mean_dp": float(m[i])}
    if i == n - 1:
        return edge | {
            "status": "above_range",
            "message": f"mean Delta P still rises at the highest velocity: u_mf >= {u[-1]:g}",
        }
    if i == 0:
        return edge | {
            "status": "below_range",
            "message": f"mean Delta P is largest at the lowest velocity: u_mf <= {u[0]:g}",
        }
    x, y = u[i - 1 : i + 2], m[i - 1 : i + 2]
    u_mf = float(u[i])
    if refine:
        c2, c1, _ = np.polyfit(x, y, 2)
        u_mf = float(np.clip(-c1 / (2.0 * c2), x[0], x[2])) if c2 < 0.0 else u_mf
    half = 0.5 * float(x[2] - x[0])
    return edge | {
        "status": "located",
        "u_mf": u_mf,
        "uncertainty": half / math.sqrt(3.0),
        "interval": (float(x[0]), float(x[2])),
        "message": f"max of mean Delta P at u = {u_mf:.4g}, between {x[0]:g} and {x[2]:g}",
    }


def umf_change_percent(umf: float, umf_dry: float, umf_err: float = 0.0, umf_dry_err: float = 0.0):
    """Percentage change of u_mf from the dry value, 100 (u_mf / u_mf,dry - 1), and its standard error.

    First-order propagation of independent errors: sigma = 100 (u_mf / u_mf,dry)
    sqrt((sigma_u / u_mf)^2 + (sigma_dry / u_mf,dry)^2). Returns (value, stderr); stderr is 0 when
    no errors are given.
    """
    if not umf_dry > 0.0 or not umf > 0.0:
        raise ValueError(f"u_mf values must be positive, got {umf!r} and dry {umf_dry!r}")
    ratio = umf / umf_dry
    stderr = 100.0 * ratio * math.hypot(umf_err / umf, umf_dry_err / umf_dry)
    return 100.0 * (ratio - 1.0), stderr


def umf_from_series(cases, start_up: float, umf_dry: float | None = None, umf_dry_err: float = 0.0) -> dict:
    """Both u_mf definitions from pressure-drop time series at several gas velocities.

    `cases`: a list of dicts {velocity, t, pressure_drop_pa} (one run each), or a long-format pandas
    DataFrame with columns velocity, t, pressure_drop_pa. Statistics are taken over t >= start_up
    (`pressure_drop_stats`). With `umf_dry`, the percentage change of the fluctuation u_mf from it is
    added as `change_percent` and `change_percent_err` (NaN unless u_mf is located).
    """
    if hasattr(cases, "groupby"):
        missing = {"velocity", "t", "pressure_drop_pa"} - set(cases.columns)
        if missing:
            raise ValueError(f"pressure-drop table lacks columns {sorted(missing)}")
        cases = [
            {"velocity": v, "t": g["t"].to_numpy(), "pressure_drop_pa": g["pressure_drop_pa"].to_numpy()}
            for v, g in cases.groupby("velocity", sort=True)
        ]
    rows = sorted(cases, key=lambda c: c["velocity"])
    stats = [pressure_drop_stats(c["t"], c["pressure_drop_pa"], start_up) for c in rows]
    velocities = np.array([c["velocity"] for c in rows], dtype=float)
    mean = np.array([s["mean"] for s in stats])
    std = np.array([s["std"] for s in stats])
    out = {
        "velocity": velocities,
        "mean_dp": mean,
        "std_dp": std,
        "n": np.array([s["n"] for s in stats]),
        "log_std_err": np.array([s["log_std_err"] for s in stats]),
        "fluctuation": umf_fluctuation(velocities, std, [s["log_std_err"] for s in stats]),
        "classical": umf_classical(velocities, mean),
    }
    if umf_dry is not None:
        fluct = out["fluctuation"]
        if fluct["status"] == "located":
            out["change_percent"], out["change_percent_err"] = umf_change_percent(
                fluct["u_mf"], umf_dry, fluct["uncertainty"], umf_dry_err
            )
        else:
            out["change_percent"], out["change_percent_err"] = math.nan, math.nan
    return out


def eps_mf(velocities, void_fractions, u_mf: float) -> dict:
    """The bed's void fraction at minimum fluidisation: the mean over the fixed-bed runs, u <= u_mf.

    Below u_mf the bed does not expand, so every run there measures the packed bed that the gas
    starts to fluidise (thesis 4.2; studies/umf-dry). Returns eps, stderr (sd / sqrt(n), ddof = 1;
    NaN for one run), n, status ("measured", or "not_enough_data" without a finite void fraction
    at u <= u_mf) and message.
    """
    u = np.asarray(velocities, dtype=float)
    eps = np.asarray(void_fractions, dtype=float)
    fixed = eps[(u <= u_mf) & np.isfinite(eps)] if math.isfinite(u_mf) else eps[:0]
    if fixed.size == 0:
        return {"eps": math.nan, "stderr": math.nan, "n": 0, "status": "not_enough_data",
                "message": f"no run with a void fraction at u <= u_mf = {u_mf:.4g}"}
    err = float(fixed.std(ddof=1) / math.sqrt(fixed.size)) if fixed.size > 1 else math.nan
    return {"eps": float(fixed.mean()), "stderr": err, "n": int(fixed.size), "status": "measured",
            "message": f"eps_mf = {fixed.mean():.4g}: mean bed void fraction of {fixed.size} runs at "
                       f"u <= {u_mf:.4g}"}
