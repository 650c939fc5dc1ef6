"""Wet head-on collisions: the critical approach speed of a bridged pair, `fluidsweep verify
wet-collision` (issue 3).

Two equal glass spheres (the thesis-bed material, d = 1 mm, e = 0.9) approach head-on at relative
speed v, gravity off, exactly planar. They feel nothing until they touch (a bridge forms only on
contact), then the contact phase (Hertz + Tsuji damping, the capillary pull at contact F_c(0) and
the lubrication c_n(S_o) times the factor of liquid.contact_lubrication: 1 "floored", 0 "off",
the default) ends at h = 0 with the rebound speed v_1 = e_wet v. From there
the bridge pulls, F_c(h) (eqs 2-15, 2-16), and damps, c_n(h) = 3 pi mu R^2 / max(h, S_o)
(eq 2-18), until it ruptures at h_c (eq 2-17): the pair separates. If instead the pair turns
round first it is stuck for good: the bridge is conservative (F_c) plus passive (c_n, contact
damping), so every later rebound starts with less energy than the first one needed.

Simulation: bisection on v between a stuck and a separated collision (`simulated_critical_speed`).

Estimate (`critical_speed_estimate`): the work-energy balance over the separation,
1/2 m* v_1^2 = W_cap + W_visc, W_cap = int_0^h_c F_c dh, W_visc = int_0^h_c c_n(h) v(h) dh,
v_crit = v_1 / e_wet(v_crit). The viscous work needs the speed v(h) on the way out; the exact
path obeys dv/dh = -F_c / (m* v) - c_n / m*. The estimate takes
v(h) = sqrt(v_1^2 - 2 W_cap(h) / m*) - C(h) / m*, C(h) = int_0^h c_n dh: the capillary
deceleration at the inviscid speed plus the viscous velocity loss, which does not depend on v. It
is exact in both limits (inviscid; purely viscous, where it gives the Stokes-number criterion)
and, since the inviscid speed is above the true one, it is never below the true v(h) (comparison
of the two ODEs), so the estimate is an upper bound on the critical speed of the laws. Putting
its viscous work back into the energy balance, K(h) = K_1 - W_cap(h) - int_0^h c_n v dh, gives a
speed never above the true one, so the same balance with that speed is a lower bound
(`lower` in the results): the exact critical speed of the laws lies between the two. That exact
value, from scipy integrations of the contact and the separation (`laws` in the results), tells
the estimate's approximation (estimate / laws) from the engine's time integration (sim / laws).

e_wet is the restitution of the wet contact, from an independent ODE integration of its laws
(`contact_restitution`): the dry e of the Tsuji damping is speed independent, but with
liquid.contact_lubrication "floored" lubrication at the floor c_n(S_o) acts throughout the
contact and removes a share of order c_n(S_o) alpha_max / (m* v), which grows at low speed
(alpha_max ~ v^0.8) and with mu.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.integrate import cumulative_trapezoid, solve_ivp
from scipy.optimize import brentq

from fluidsweep.engine import Simulation
from fluidsweep.io.tables import markdown
from fluidsweep.materials import Liquid, Material
from fluidsweep.physics.bridges import (
    CONTACT_LUBRICATION,
    capillary_force,
    lubrication_normal_coefficient,
    mikami_coefficients,
)
from fluidsweep.scene import Scene
from fluidsweep.verify.common import thesis_material, write_study

SURFACE_TENSIONS = (0.02, 0.07)  # N/m: a low one and water's
# Pa s. Water first: at its critical speeds both parts matter (viscous work 25-41 % of the
# rebound energy); 1e-5 is capillary dominated (v_crit ~ sqrt(gamma)), 1e-2 and 0.1 are viscous
# dominated (v_crit nearly independent of gamma: the Stokes-number criterion).
VISCOSITIES = (1e-3,)
FULL_VISCOSITIES = (1e-5, 1e-3, 1e-2, 0.1)
GAP = 1e-6  # m: surface gap at the start; nothing acts before contact, so any gap will do
MAX_STEPS = 5_000_000  # per collision: a guard against a collision that never decides
GRID = 4000  # separation grid of the estimate's quadratures (log-spaced above S_o)


def pair_scene(speed: float, surface_tension: float, viscosity: float, stiffness_scale: float = 1.0,
               dt_safety: float = 0.2, contact_lubrication: str | None = None) -> Scene:
    """Two equal spheres at relative approach speed `speed` (+-speed/2 each) along x, gravity off,
    planar (thickness 2R, z = R), a surface gap GAP apart in the middle of a box 20 R wide;
    liquid.contact_lubrication as given (None: the scene default)."""
    material = thesis_material()
    r = material["radius"]
    w = 20.0 * r
    return Scene.from_dict(
        {
            "name": "wet-collision",
            "domain": {"width": w, "height": 4.0 * r, "thickness": 2.0 * r, "gravity": 0.0},
            "particles": dict(
                material,
                positions=[[0.5 * (w - GAP) - r, 2.0 * r, r], [0.5 * (w + GAP) + r, 2.0 * r, r]],
                velocities=[[0.5 * speed, 0.0, 0.0], [-0.5 * speed, 0.0, 0.0]],
            ),
            "liquid": dict({"surface_tension": surface_tension, "viscosity": viscosity},
                           **({} if contact_lubrication is None
                              else {"contact_lubrication": contact_lubrication})),
            "numerics": {"stiffness_scale": stiffness_scale, "dt_safety": dt_safety},
            "run": {"duration": 0.0},
            "output": {"snapshots": False},
        }
    )


def collide(scene: Scene, follow: float = 0.0, chunk: int = 100) -> dict:
    """Run the head-on collision of `pair_scene` until it decides: "separated" when the bridge
    ruptures, "stuck" when the pair turns round (v_n < 0) with the bridge intact after the first
    rebound. e_contact = v_n / v where the contact ends (h = 0, interpolated between steps). With
    follow > 0 a stuck pair is run `follow` s further: bridged_end, the largest separation then
    (h_max_follow, at chunk ends), the separation h_end and relative speed at the end."""
    sim = Simulation(scene)
    s = sim.state
    r2 = s.radius[0] + s.radius[1]
    h_c = sim.liquid.rupture_distance(s.radius[0])
    speed = s.v[0, 0] - s.v[1, 0]

    def gap():
        return s.x[1, 0] - s.x[0, 0] - r2

    def v_n():
        return s.v[1, 0] - s.v[0, 0]

    def bridged():
        return bool(len(s.hist) and s.hist[0, 3] != 0.0)

    sim.advance(max(0, math.floor(gap() / (speed * sim.dt)) - 1))  # free flight
    touched = False
    while not (touched and gap() > 0.0):
        h0, v0 = gap(), v_n()
        sim.advance(1)
        touched = touched or gap() < 0.0
        if s.step > MAX_STEPS:
            raise RuntimeError(f"collision at {speed:g} m/s: the contact never ended")
    # v_n at h = 0, interpolated linearly in h between the last step in contact and the first out
    e_contact = (v0 + (v_n() - v0) * h0 / (h0 - gap())) / speed
    out = {"speed": speed, "e_contact": e_contact, "dt_s": sim.dt}
    h_max = gap()
    while sim.bridges_ruptured == 0 and v_n() >= 0.0:
        sim.advance(chunk)
        h_max = max(h_max, gap())
        if s.step > MAX_STEPS:
            raise RuntimeError(f"collision at {speed:g} m/s undecided after {s.step} steps")
    out.update(outcome="separated" if sim.bridges_ruptured else "stuck", t_decided_s=s.time,
               h_max_over_hc=h_max / h_c)
    if follow > 0.0 and out["outcome"] == "stuck":
        h_follow = gap()
        for _ in range(math.ceil(follow / (chunk * sim.dt))):
            sim.advance(chunk)
            h_follow = max(h_follow, gap())
        out.update(bridged_end=bridged(), ruptures=sim.bridges_ruptured,
                   h_max_follow_over_hc=h_follow / h_c, h_end=gap(), v_rel_end=abs(v_n()))
    return out


def simulated_critical_speed(surface_tension: float, viscosity: float, guess: float, rtol: float = 2e-3,
                             stiffness_scale: float = 1.0, dt_safety: float = 0.2,
                             contact_lubrication: str | None = None) -> dict:
    """Bisection (in log v) for the approach speed between stuck and separated collisions, from
    guess / 1.25 and guess * 1.25 (widened until they bracket), to hi / lo - 1 < rtol. Returns the
    geometric mean, the bracket, the runs and e_contact of the highest stuck run."""
    def run(v):
        return collide(pair_scene(v, surface_tension, viscosity, stiffness_scale, dt_safety,
                                  contact_lubrication))

    lo, hi = guess / 1.25, guess * 1.25
    stuck, runs = run(lo), 1
    while stuck["outcome"] != "stuck":
        lo /= 1.5
        stuck, runs = run(lo), runs + 1
    while run(hi)["outcome"] != "separated":
        hi *= 1.5
        runs += 1
    runs += 1
    while hi / lo - 1.0 > rtol:
        mid = math.sqrt(lo * hi)
        res = run(mid)
        runs += 1
        if res["outcome"] == "stuck":
            lo, stuck = mid, res
        else:
            hi = mid
    return {"speed": math.sqrt(lo * hi), "lo": lo, "hi": hi, "runs": runs,
            "e_contact": stuck["e_contact"], "dt_s": stuck["dt_s"]}


def capillary_work(h, radius: float, surface_tension: float, bridge_volume: float, contact_angle: float):
    """W_cap(h) = int_0^h F_c dh' for the Mikami fit (eqs 2-15, 2-16), h >= 0:
    pi R gamma (R e^B (1 - e^(A h / R)) / (-A) + C h)."""
    a, b, c = mikami_coefficients(bridge_volume, contact_angle)
    h = np.asarray(h, dtype=float)
    return math.pi * radius * surface_tension * (
        radius * math.exp(b) * -np.expm1(a * h / radius) / -a + c * h)


def viscous_path_coefficient(h, radius: float, viscosity: float, min_separation: float):
    """C(h) = int_0^h c_n dh' for c_n = 3 pi mu R^2 / max(h, S_o) (eq 2-18 floored):
    c_n(S_o) h below S_o, 3 pi mu R^2 (1 + ln(h / S_o)) above (the viscous impulse per metre)."""
    h = np.asarray(h, dtype=float)
    k = 3.0 * math.pi * viscosity * radius * radius
    return np.where(h <= min_separation, k * h / min_separation,
                    k * (1.0 + np.log(np.maximum(h, min_separation) / min_separation)))


def contact_restitution(speed: float, material: Material, liquid: Liquid) -> float:
    """Restitution of the wet contact of two equal spheres at approach speed v: the laws of the pair
    kernel during overlap (Hertz k alpha^(3/2) with Tsuji damping, clipped at zero; capillary
    F_c(0); lubrication c_n(S_o) times the liquid's overlap factor, liquid.contact_lubrication)
    integrated with scipy from alpha = 0 to the exit at alpha = 0.

    Scaled by the elastic peak overlap L = (5 m* v^2 / (4 k))^(2/5) and L / v:
    a'' = -max(5/4 a^(3/2) + c sqrt(5/4) a^(1/4) a', 0) + F_c(0) L / (m* v^2) - c_n(S_o) L / (m* v) a'.
    """
    r, m_star = material.radius, 0.5 * material.mass
    k = 4.0 / 3.0 * material.pair_constants()[0] * math.sqrt(0.5 * r)
    length = (5.0 * m_star * speed**2 / (4.0 * k)) ** 0.4
    f0 = capillary_force(0.0, r, liquid.surface_tension, liquid.bridge_volume, liquid.contact_angle)
    f0 *= length / (m_star * speed**2)
    lam = lubrication_normal_coefficient(0.0, r, liquid.viscosity, liquid.min_separation)
    lam *= liquid.contact_lubrication * length / (m_star * speed)
    damp = material.damping_c * math.sqrt(1.25)

    def rhs(_t, y):
        a = max(y[0], 0.0)
        return [y[1], -max(1.25 * a**1.5 + damp * a**0.25 * y[1], 0.0) + f0 - lam * y[1]]

    def exit_(_t, y):
        return y[0]

    exit_.terminal = True
    exit_.direction = -1
    sol = solve_ivp(rhs, (0.0, 100.0), [0.0, 1.0], events=exit_, rtol=1e-10, atol=1e-12)
    if sol.t_events[0].size == 0:
        raise RuntimeError(f"the wet contact at {speed:g} m/s never ends (the bridge holds it)")
    return -float(sol.y_events[0][0][1])


def critical_rebound_speeds(material: Material, liquid: Liquid) -> dict:
    """The rebound speed v_1 at h = 0 that just reaches h_c, by the work-energy balance
    1/2 m* v_1^2 = W_cap + int_0^h_c c_n v dh (module docstring): `upper` with
    v(h) = sqrt(v_1^2 - 2 W_cap(h) / m*) - C(h) / m* (the estimate), `lower` with the speed of
    K(h) = K_1 - W_cap(h) - int_0^h c_n v_upper dh'. Quadratures by the trapezoidal rule on a grid
    uniform below S_o and log-spaced to h_c. Also W_cap and the estimate's W_visc."""
    r, m_star = material.radius, 0.5 * material.mass
    q = liquid
    h_c = q.rupture_distance(r)
    s_o = min(q.min_separation, h_c)
    h = np.unique(np.concatenate([np.linspace(0.0, s_o, 64), np.geomspace(s_o, h_c, GRID)]))
    w = capillary_work(h, r, q.surface_tension, q.bridge_volume, q.contact_angle)
    big_c = viscous_path_coefficient(h, r, q.viscosity, q.min_separation)
    c_n = 3.0 * math.pi * q.viscosity * r * r / np.maximum(h, q.min_separation)

    def v_upper(v1):
        return np.maximum(np.sqrt(np.maximum(v1 * v1 - 2.0 * w / m_star, 0.0)) - big_c / m_star, 0.0)

    def v_lower(v1):
        k = 0.5 * m_star * v1 * v1 - w - cumulative_trapezoid(c_n * v_upper(v1), h, initial=0.0)
        return np.sqrt(2.0 * np.maximum(k, 0.0) / m_star)

    def balance(v1, profile):
        return 0.5 * m_star * v1 * v1 - w[-1] - np.trapezoid(c_n * profile(v1), h)

    # at the inviscid speed the balance is <= 0; at it plus 2 C(h_c) / m* it is >= 0 (any v <= v_1)
    v_cap = math.sqrt(2.0 * w[-1] / m_star)
    top = v_cap + 2.0 * big_c[-1] / m_star
    upper = brentq(balance, v_cap, top, args=(v_upper,), xtol=1e-12, rtol=1e-10)
    lower = brentq(balance, v_cap, top, args=(v_lower,), xtol=1e-12, rtol=1e-10)
    return {"upper": upper, "lower": lower, "w_cap": float(w[-1]),
            "w_visc": float(np.trapezoid(c_n * v_upper(upper), h))}


def separation_ode_rebound_speed(material: Material, liquid: Liquid, guess: float) -> float:
    """The critical rebound speed of the separation laws, m* h'' = -F_c(h) - c_n(h) h' from h = 0
    until h' = 0 (stuck) or h = h_c (separated), integrated with scipy; root found by brentq on
    (h' at h_c) or (h_max - h_c), which is continuous through the critical speed."""
    r, m_star, q = material.radius, 0.5 * material.mass, liquid
    h_c = q.rupture_distance(r)

    def rhs(_t, y):
        f = capillary_force(y[0], r, q.surface_tension, q.bridge_volume, q.contact_angle)
        return [y[1], (-f - lubrication_normal_coefficient(y[0], r, q.viscosity, q.min_separation) * y[1])
                / m_star]

    def turned(_t, y):
        return y[1]

    def ruptured(_t, y):
        return y[0] - h_c

    turned.terminal = ruptured.terminal = True
    turned.direction = -1

    def miss(v1):
        sol = solve_ivp(rhs, (0.0, 1.0), [0.0, v1], events=[turned, ruptured], method="LSODA",
                        rtol=1e-10, atol=[1e-12 * h_c, 1e-12 * v1])
        return sol.y[1, -1] if sol.t_events[1].size else sol.y[0, -1] - h_c

    return brentq(miss, 0.5 * guess, 2.0 * guess, xtol=1e-12, rtol=1e-9)


def _approach_speed(v1: float, material: Material, liquid: Liquid) -> tuple[float, float]:
    """The v with e_wet(v) v = v_1, by fixed-point iteration (e_wet varies slowly with v); (v, e_wet)."""
    v = v1 / material.restitution
    for _ in range(100):
        e = contact_restitution(v, material, liquid)
        if abs(v1 / e - v) <= 1e-8 * v:
            return v1 / e, e
        v = v1 / e
    raise RuntimeError(f"no approach speed for rebound {v1:g} m/s")


def critical_speed_estimate(scene: Scene) -> dict:
    """The energy-balance estimate of the critical approach speed for the scene's material and
    liquid (module docstring): `speed` (the estimate, an upper bound of the laws' value), `lower`,
    `laws` (the exact value of the laws, by ODE), `speed_dry_e` (the estimate with the dry e
    instead of e_wet), e_wet at `speed`, the critical rebound speed and its W_cap and W_visc."""
    material, liquid = Material.from_scene(scene), Liquid.from_scene(scene)
    v1 = critical_rebound_speeds(material, liquid)
    speed, e_wet = _approach_speed(v1["upper"], material, liquid)
    exact = separation_ode_rebound_speed(material, liquid, v1["upper"])
    return {
        "speed": speed,
        "lower": _approach_speed(v1["lower"], material, liquid)[0],
        "laws": _approach_speed(exact, material, liquid)[0],
        "speed_dry_e": v1["upper"] / material.restitution,
        "e_wet": e_wet,
        "rebound_speed": v1["upper"],
        "w_cap": v1["w_cap"],
        "w_visc": v1["w_visc"],
    }


def compare(surface_tension: float, viscosity: float, rtol: float, stiffness_scale: float = 1.0,
            dt_safety: float = 0.2, contact_lubrication: str | None = None) -> dict:
    """One row: the estimate, the simulated critical speed (bisection started at the estimate)
    and their ratio."""
    scene = pair_scene(1.0, surface_tension, viscosity, stiffness_scale, dt_safety, contact_lubrication)
    est = critical_speed_estimate(scene)
    sim = simulated_critical_speed(surface_tension, viscosity, est["speed"], rtol, stiffness_scale, dt_safety,
                                   contact_lubrication)
    return {
        "surface_tension": surface_tension,
        "viscosity": viscosity,
        "v_crit_sim": sim["speed"],
        "v_crit_sim_lo": sim["lo"],
        "v_crit_sim_hi": sim["hi"],
        "runs": sim["runs"],
        "v_crit_estimate": est["speed"],
        "ratio": sim["speed"] / est["speed"],
        "v_crit_lower_bound": est["lower"],
        "v_crit_laws": est["laws"],
        "sim_over_laws": sim["speed"] / est["laws"],
        "v_crit_dry_e": est["speed_dry_e"],
        "e_wet_ode": est["e_wet"],
        "e_contact_sim": sim["e_contact"],
        "rebound_speed": est["rebound_speed"],
        "w_cap_j": est["w_cap"],
        "w_visc_j": est["w_visc"],
        "visc_share": est["w_visc"] / (est["w_cap"] + est["w_visc"]),
        "dt_s": sim["dt_s"],
        "stiffness_scale": stiffness_scale,
        "dt_safety": dt_safety,
        "contact_lubrication": scene["liquid"]["contact_lubrication"],
    }


STIFFNESS_SCALES = (1.0, 0.1, 0.01, 1e-3)  # issue 13 item 4: the studies soften E 1000-fold


def softening(surface_tensions, scales, viscosity: float, rtol: float, dt_safety: float = 0.2,
              modes=(None,)) -> list[dict]:
    """The wet contact's accuracy under softening (PHYSICS.md 5, softening warning): for each
    surface tension, liquid.contact_lubrication mode (None: the scene default) and stiffness scale,
    the simulated critical speed and wet restitution (from `compare`), their relative errors against
    the first scale (full stiffness) of the same mode, the time step and the wall time of the
    bisection. The ODE's e_wet at the same stiffness is beside the simulated one, so that
    softening's bias (the laws) is told from the time integration's. Where "floored" (the thesis'
    laws) is among the modes, `v_crit_error_floored` and `e_wet_error_floored` are the errors
    against its full-stiffness row: how far a mode's answer is from that of today's laws unsoftened."""
    rows = []
    for gamma in surface_tensions:
        floored = None
        for mode in modes:
            ref = None
            for scale in scales:
                t0 = time.perf_counter()
                row = compare(gamma, viscosity, rtol, scale, dt_safety, mode)
                row["wall_s"] = time.perf_counter() - t0
                ref = ref or row
                if row["contact_lubrication"] == "floored" and floored is None:
                    floored = row
                row["v_crit_error"] = row["v_crit_sim"] / ref["v_crit_sim"] - 1.0
                row["e_wet_error"] = row["e_contact_sim"] / ref["e_contact_sim"] - 1.0
                row["cost_per_simulated_s"] = ref["dt_s"] / row["dt_s"]
                rows.append(row)
        for row in rows:
            if floored is not None and row["surface_tension"] == gamma:
                row["v_crit_error_floored"] = row["v_crit_sim"] / floored["v_crit_sim"] - 1.0
                row["e_wet_error_floored"] = row["e_contact_sim"] / floored["e_contact_sim"] - 1.0
    return rows


SOFTENING_COLUMNS = {
    "surface_tension": "gamma (N/m)",
    "contact_lubrication": "contact lubrication",
    "stiffness_scale": "E scale",
    "v_crit_sim": "v_crit sim (m/s)",
    "v_crit_error": "v_crit error",
    "v_crit_error_floored": "v_crit error vs floored E x 1",
    "e_contact_sim": "e_wet (sim)",
    "e_wet_ode": "e_wet (ODE)",
    "e_wet_error": "e_wet error",
    "e_wet_error_floored": "e_wet error vs floored E x 1",
    "dt_s": "dt (s)",
    "cost_per_simulated_s": "cost / simulated s",
    "wall_s": "bisection wall (s)",
}

COLUMNS = {
    "surface_tension": "gamma (N/m)",
    "viscosity": "mu (Pa s)",
    "v_crit_sim": "v_crit sim (m/s)",
    "v_crit_estimate": "estimate (m/s)",
    "ratio": "sim / estimate",
    "v_crit_lower_bound": "lower bound (m/s)",
    "v_crit_laws": "laws, ODE (m/s)",
    "sim_over_laws": "sim / laws",
    "v_crit_dry_e": "estimate, dry e (m/s)",
    "e_wet_ode": "e_wet (ODE)",
    "e_contact_sim": "e_wet (sim)",
    "visc_share": "W_visc / (W_cap + W_visc)",
    "dt_s": "dt (s)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="bench-results/wet-collision",
                        help="folder for the CSV and markdown")
    parser.add_argument("--quick", action="store_true",
                        help=f"water only (mu = {VISCOSITIES[0]:g}) and a coarse bisection")
    parser.add_argument("--surface-tensions", type=float, nargs="+", default=list(SURFACE_TENSIONS),
                        help="N/m (default: %(default)s)")
    parser.add_argument("--viscosities", type=float, nargs="+",
                        help=f"Pa s (default {' '.join(map(str, FULL_VISCOSITIES))}; --quick: "
                        f"{VISCOSITIES[0]:g})")
    parser.add_argument("--rtol", type=float,
                        help="bisection bracket hi / lo - 1 (default 1e-3; --quick 1e-2)")
    parser.add_argument("--stiffness-scale", type=float, default=1.0, help="factor on E (default 1)")
    parser.add_argument("--dt-safety", type=float, default=0.2, help="numerics.dt_safety (default 0.2)")
    parser.add_argument("--softening", action="store_true",
                        help="the softening table instead: --stiffness-scales at the first viscosity "
                        f"(default {VISCOSITIES[0]:g}), errors against the first scale")
    parser.add_argument("--stiffness-scales", type=float, nargs="+", default=list(STIFFNESS_SCALES),
                        help="with --softening (default: %(default)s)")
    parser.add_argument("--contact-lubrication", nargs="+", choices=CONTACT_LUBRICATION,
                        help="liquid.contact_lubrication, the lubrication while the spheres overlap "
                        "(default: the scene default; with --softening all of "
                        f"{', '.join(CONTACT_LUBRICATION)})")


def main(args: argparse.Namespace) -> int:
    wall0 = time.perf_counter()
    viscosities = args.viscosities or (VISCOSITIES if args.quick else FULL_VISCOSITIES)
    rtol = args.rtol or (1e-2 if args.quick else 1e-3)
    if args.softening:
        mu = args.viscosities[0] if args.viscosities else VISCOSITIES[0]
        modes = args.contact_lubrication or CONTACT_LUBRICATION
        rows = softening(args.surface_tensions, args.stiffness_scales, mu, rtol, args.dt_safety, modes)
        text = "\n".join([
            "# Wet head-on collisions under softening", "",
            f"mu = {mu:g} Pa s, dt_safety {args.dt_safety:g}, bisection to hi / lo - 1 < {rtol:g}; errors "
            f"against E scale {args.stiffness_scales[0]:g} of the same contact lubrication and, "
            f"'vs floored', of \"floored\" (the thesis' laws); cost: its dt over this dt. Contact "
            "lubrication (liquid.contact_lubrication): the lubrication while the spheres overlap; "
            "floored: at h = S_o; off: none; scaled: floored x stiffness_scale^0.4.", "",
            markdown(rows, SOFTENING_COLUMNS), "",
            f"Total wall time: {time.perf_counter() - wall0:.0f} s.", ""])
        write_study(args.out, {"softening.csv": rows}, {"softening.md": text}, done=None)
        return 0
    if args.contact_lubrication and len(args.contact_lubrication) > 1:
        raise SystemExit("verify wet-collision: one --contact-lubrication without --softening")
    mode = args.contact_lubrication[0] if args.contact_lubrication else None
    rows = []
    for mu in viscosities:
        for gamma in args.surface_tensions:
            rows.append(compare(gamma, mu, rtol, args.stiffness_scale, args.dt_safety, mode))
            print(f"gamma {gamma:g} N/m, mu {mu:g} Pa s: v_crit {rows[-1]['v_crit_sim']:.4g} m/s "
                  f"(estimate {rows[-1]['v_crit_estimate']:.4g})", flush=True)
    text = report(rows, rtol, args.stiffness_scale, args.dt_safety, time.perf_counter() - wall0)
    write_study(args.out, {"wet_collision.csv": rows}, {"wet_collision.md": text})
    return 0


def report(rows: list[dict], rtol: float, stiffness_scale: float, dt_safety: float, total: float) -> str:
    m = thesis_material()
    return "\n".join([
        "# Wet head-on collisions: critical approach speed",
        "",
        f"Two glass spheres (d = {2e3 * m['radius']:g} mm, rho = {m['density']:g} kg/m^3, "
        f"E = {m['youngs_modulus'] / 1e9:g} GPa x {stiffness_scale:g}, dry e = {m['restitution']:g}), "
        "head-on, gravity off; bridge Vhat = 1e-3, theta = 0, S_o = 1 um (scene defaults). "
        f"Auto dt at dt_safety {dt_safety:g} (dt column). v is the relative approach speed. "
        "Simulated: bisection between a stuck and a separated collision to hi / lo - 1 < "
        f"{rtol:g}.",
        "",
        markdown(rows, COLUMNS),
        "",
        "- estimate: 1/2 m* (e_wet v)^2 = W_cap + W_visc over 0 < h < h_c, with "
        "v(h) = sqrt(v_1^2 - 2 W_cap(h)/m*) - C(h)/m*, C(h) = int_0^h c_n: exact when either "
        "part is alone and never below the true v(h), so an upper bound of the laws' critical speed.",
        "- lower bound: the same balance with the speed that the estimate's viscous work leaves "
        "(K(h) = K_1 - W_cap(h) - W_visc(h)); the laws' exact value lies between the two.",
        "- laws, ODE: the exact critical speed of the same laws (scipy integrations of the contact "
        "and of the separation); sim / laws is the engine's time-integration error.",
        "- estimate, dry e: the same balance with the dry restitution in place of e_wet.",
        "- e_wet (ODE): the wet contact's restitution at the estimate (Hertz + Tsuji + F_c(0) + "
        "c_n(S_o), scipy); e_wet (sim): v_n / v where the contact ends (h = 0, interpolated between "
        "steps) in the highest stuck run.",
        "- W_visc / (W_cap + W_visc): the viscous share of the rebound energy at the estimate.",
        "",
        f"Total wall time: {total:.0f} s.",
        "",
    ])
