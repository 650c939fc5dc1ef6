"""Particle size distributions: the scene key particles.radius_distribution (README "Size distributions").

Three kinds, radii in metres:
- ``{kind = "uniform", min = R_lo, max = R_hi}``: R uniform on [R_lo, R_hi];
- ``{kind = "lognormal", median = R_50, geometric_sd = s_g, min = R_lo, max = R_hi}``: ln R normal
  with mean ln R_50 and standard deviation ln s_g, truncated to [R_lo, R_hi] (drawn by the inverse
  of the truncated CDF, so no radius is clamped onto a bound); the bounds are required, because
  the time step (the smallest sphere) and the ghost range and cell size (the largest) need them;
- ``{kind = "explicit", radii = [R_0, R_1, ...]}``: one radius per particle, in particle order (the
  order of particles.positions, or of the pour's lattice).

The radii are drawn once, from the scene alone: a generator seeded by run.seed on a stream of its
own (`RADIUS_STREAM`), so that a scene is reproducible and the pour's lattice perturbation (seeded
by run.seed on the default stream) is the one it was without a distribution. With a distribution,
particles.radius is the reference radius of the derived numbers (Bo_g, Ca_g, u_mf; the scene checks
that it lies within the distribution's range) and of the neighbour skin (numerics.neighbor_skin);
the laws take each sphere's own radius, the time step the smallest, the neighbour cells, ghost
range and pour lattice the largest.
"""

from __future__ import annotations

import math

import numpy as np

from fluidsweep.errors import SceneError

KINDS = ("uniform", "lognormal", "explicit")
PARAMETERS = {"uniform": ("min", "max"), "lognormal": ("median", "geometric_sd", "min", "max"),
              "explicit": ("radii",)}
RADIUS_STREAM = 1  # the generator's second seed word: run.seed's stream of radii
WHERE = "particles.radius_distribution"


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SceneError(f"{WHERE}.{name} = {value!r}: expected a finite number")
    if value <= 0:
        raise SceneError(f"{WHERE}.{name} = {value!r}: must be > 0 (a radius in m)")
    return float(value)


def check(spec) -> dict:
    """The distribution table, checked: its kind and exactly that kind's parameters, as floats.
    SceneError naming the parameter otherwise."""
    if not isinstance(spec, dict):
        raise SceneError(f'{WHERE} must be a table, e.g. {{kind = "uniform", min = 4e-4, max = 6e-4}}')
    kind = spec.get("kind")
    if kind not in KINDS:
        raise SceneError(f"{WHERE}.kind = {kind!r}: must be one of {', '.join(map(repr, KINDS))}")
    names = PARAMETERS[kind]
    extra = sorted(set(spec) - {"kind", *names})
    missing = [k for k in names if k not in spec]
    if extra or missing:
        raise SceneError(f"{WHERE} of kind {kind!r} takes exactly {', '.join(names)}"
                         + (f"; unknown: {', '.join(extra)}" if extra else "")
                         + (f"; missing: {', '.join(missing)}" if missing else ""))
    if kind == "explicit":
        radii = spec["radii"]
        if not isinstance(radii, list) or not radii:
            raise SceneError(f"{WHERE}.radii must be a non-empty list of radii in m, one per particle")
        return {"kind": kind, "radii": [_number(f"radii[{i}]", r) for i, r in enumerate(radii)]}
    out = {"kind": kind, **{k: (_number(k, spec[k]) if k != "geometric_sd" else spec[k]) for k in names}}
    if not out["min"] < out["max"]:
        raise SceneError(f"{WHERE}: min = {out['min']} must be below max = {out['max']} (equal "
                         "radii: leave the distribution out and set particles.radius)")
    if kind == "lognormal":
        sd = out["geometric_sd"]
        if isinstance(sd, bool) or not isinstance(sd, int | float) or not math.isfinite(sd) or sd <= 1:
            raise SceneError(f"{WHERE}.geometric_sd = {sd!r}: must be a number > 1 (exp of the sd of ln R)")
        out["geometric_sd"] = float(sd)
        if not out["min"] < out["median"] < out["max"]:
            raise SceneError(f"{WHERE}: the median {out['median']} must lie strictly between min = "
                             f"{out['min']} and max = {out['max']}")
    return out


def _phi(z: float) -> float:
    """The standard normal CDF."""
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


def _lognormal_z(spec: dict) -> tuple[float, float, float]:
    """(s, z_lo, z_hi): the sd of ln R and the bounds in standard units of ln R."""
    s = math.log(spec["geometric_sd"])
    mu = math.log(spec["median"])
    return s, (math.log(spec["min"]) - mu) / s, (math.log(spec["max"]) - mu) / s


def moment(spec: dict, k: int) -> float:
    """E[R^k] of the distribution, exactly: (b^(k+1) - a^(k+1)) / ((k + 1)(b - a)) for uniform;
    R_50^k exp(k^2 s^2 / 2) (Phi(z_hi - k s) - Phi(z_lo - k s)) / (Phi(z_hi) - Phi(z_lo)) for the
    truncated lognormal (s = ln s_g); the sample moment for explicit radii."""
    kind = spec["kind"]
    if kind == "explicit":
        return float(np.mean(np.asarray(spec["radii"]) ** k))
    if kind == "uniform":
        a, b = spec["min"], spec["max"]
        return (b ** (k + 1) - a ** (k + 1)) / ((k + 1) * (b - a))
    s, lo, hi = _lognormal_z(spec)
    mass = _phi(hi) - _phi(lo)
    return spec["median"] ** k * math.exp(0.5 * (k * s) ** 2) * (_phi(hi - k * s) - _phi(lo - k * s)) / mass


def mean(spec: dict) -> float:
    """The mean radius."""
    return moment(spec, 1)


def bounds(spec: dict) -> tuple[float, float]:
    """(smallest, largest) radius the distribution can give."""
    if spec["kind"] == "explicit":
        return min(spec["radii"]), max(spec["radii"])
    return spec["min"], spec["max"]


def sample(spec: dict, count: int, seed: int) -> np.ndarray:
    """`count` radii in particle order, drawn from run.seed's stream of radii (`RADIUS_STREAM`).
    Explicit radii must number `count`."""
    kind = spec["kind"]
    if kind == "explicit":
        if len(spec["radii"]) != count:
            raise SceneError(f"{WHERE}.radii has {len(spec['radii'])} radii for {count} particles; "
                             "give one per particle")
        return np.array(spec["radii"], dtype=float)
    rng = np.random.default_rng([seed, RADIUS_STREAM])
    if kind == "uniform":
        return rng.uniform(spec["min"], spec["max"], count)
    from scipy.special import ndtri

    s, lo, hi = _lognormal_z(spec)
    u = rng.uniform(_phi(lo), _phi(hi), count)
    r = spec["median"] * np.exp(s * ndtri(u))
    return np.clip(r, spec["min"], spec["max"])  # round-off only: u lies within the bounds' CDF


def radii(scene) -> np.ndarray | float:
    """The particles' radii of a scene: its array of radii (particle order), or the one radius."""
    p = scene["particles"]
    spec = p["radius_distribution"]
    if spec is None:
        return p["radius"]
    return sample(spec, p["count"], scene["run"]["seed"])


def radius_range(scene) -> tuple[float, float]:
    """(smallest, largest) radius of a scene's particles."""
    p = scene["particles"]
    spec = p["radius_distribution"]
    return (p["radius"], p["radius"]) if spec is None else bounds(spec)
