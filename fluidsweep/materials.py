"""Derived material constants, the restitution calibration of the damping, and time-step bounds.

PHYSICS.md sections 2, 3, 5 and 8. One material for particles and walls (a wall is a flat body of
the same material with infinite mass and radius), and the liquid of a wet scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from fluidsweep import sizes
from fluidsweep.dem.records import BridgeParams, ContactParams
from fluidsweep.physics import bridges


def shear_modulus(youngs_modulus: float, poisson_ratio: float) -> float:
    """G = E / (2 (1 + nu))."""
    return youngs_modulus / (2.0 * (1.0 + poisson_ratio))


def effective_youngs(e1: float, nu1: float, e2: float, nu2: float) -> float:
    """1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 (eq 2-6)."""
    return 1.0 / ((1.0 - nu1**2) / e1 + (1.0 - nu2**2) / e2)


def effective_shear(g1: float, nu1: float, g2: float, nu2: float) -> float:
    """Mindlin's 1/G* = (2 - nu1)/G1 + (2 - nu2)/G2.

    The printed eq 2-10 uses (1 - nu^2)/G, which is not Mindlin's result (PHYSICS.md 2).
    """
    return 1.0 / ((2.0 - nu1) / g1 + (2.0 - nu2) / g2)


def _tsuji_restitution(c: float) -> float:
    """Restitution of the dimensionless Tsuji-Hertz contact s'' + c s^(1/4) s' + s^(3/2) = 0.

    Scaling the overlap by (m v0^2 / k_n)^(2/5) and time by that length over v0 removes m, k_n and
    v0 from F = k_n a^(3/2) + c sqrt(m k_n) a^(1/4) a' (PHYSICS.md 3), so e depends on c alone. The
    contact ends when the (non-pulling) force first returns to zero; e is then -s'.
    """
    from scipy.integrate import solve_ivp

    def rhs(_t, y):
        s, v = y
        sp = max(s, 0.0)
        return [v, -(sp**1.5 + c * sp**0.25 * v)]

    def force_zero(_t, y):
        s, v = y
        return max(s, 0.0) ** 1.5 + c * max(s, 0.0) ** 0.25 * v if y[1] < 0 else 1.0

    force_zero.terminal = True
    force_zero.direction = -1
    sol = solve_ivp(rhs, (0.0, 20.0), [0.0, 1.0], events=force_zero, rtol=1e-11, atol=1e-13)
    if sol.t_events[0].size == 0:
        return 0.0
    return -float(sol.y_events[0][0][1])


@lru_cache(maxsize=64)
def damping_from_restitution(e: float) -> float:
    """Tsuji damping constant c with eta_n = c sqrt(m* k_n) that gives restitution e."""
    if e >= 1.0:
        return 0.0
    from scipy.optimize import brentq

    return float(brentq(lambda c: _tsuji_restitution(c) - e, 0.0, 20.0, xtol=1e-12))


def restitution_from_damping(c: float) -> float:
    """The restitution that damping constant c implies (e.g. the thesis' c = 2)."""
    return _tsuji_restitution(c)


def rayleigh_time(radius: float, density: float, shear: float, poisson_ratio: float) -> float:
    """T_R = pi R sqrt(rho / G) / (0.1631 nu + 0.8766) (PHYSICS.md 8)."""
    return math.pi * radius * math.sqrt(density / shear) / (0.1631 * poisson_ratio + 0.8766)


def hertz_contact_time(m_eff: float, r_eff: float, e_eff: float, speed: float) -> float:
    """Duration of an elastic Hertz impact at approach speed v.

    For F = k_n a^(3/2), k_n = (4/3) E* sqrt(R*): the peak overlap is a_max = (5 m* v^2 / (4 k_n))^(2/5)
    and t_c = 2 (a_max / v) int_0^1 (1 - x^(5/2))^(-1/2) dx = 2.9432 a_max / v (Johnson 1985, 11.2).
    """
    k = 4.0 / 3.0 * e_eff * math.sqrt(r_eff)
    a_max = (5.0 * m_eff * speed**2 / (4.0 * k)) ** 0.4
    return 2.0 * 1.4716 * a_max / speed


PAIR_RADII = 33  # partners of the smallest sphere that the bounds of unequal spheres try


@dataclass(frozen=True)
class Material:
    """The constants the contact kernels need, for one material and its walls."""

    radius: float
    density: float
    youngs_modulus: float  # after stiffness_scale
    poisson_ratio: float
    friction: float
    restitution: float  # the e the damping gives
    damping_c: float
    tangential_damping: bool
    rolling_friction: float = 0.0
    # the smallest and largest radius of a bed of unequal spheres (particles.radius_distribution);
    # None: every sphere has `radius`
    radius_range: tuple[float, float] | None = None

    @classmethod
    def from_scene(cls, scene) -> Material:
        p, n = scene["particles"], scene["numerics"]
        if p["damping"] == "critical":
            c = 2.0
            e = restitution_from_damping(c)
        else:
            e = p["restitution"]
            c = damping_from_restitution(e)
        return cls(
            radius=p["radius"],
            density=p["density"],
            youngs_modulus=p["youngs_modulus"] * n["stiffness_scale"],
            poisson_ratio=p["poisson_ratio"],
            friction=p["friction"],
            restitution=e,
            damping_c=c,
            tangential_damping=p["tangential_damping"],
            rolling_friction=p["rolling_friction"],
            radius_range=None if p["radius_distribution"] is None else sizes.radius_range(scene),
        )

    @property
    def shear_modulus(self) -> float:
        return shear_modulus(self.youngs_modulus, self.poisson_ratio)

    @property
    def mass(self) -> float:
        return self.density * 4.0 / 3.0 * math.pi * self.radius**3

    def pair_constants(self) -> tuple[float, float]:
        """(E*, G*) between two particles of this material; a wall has the same pair."""
        e, nu, g = self.youngs_modulus, self.poisson_ratio, self.shear_modulus
        return effective_youngs(e, nu, e, nu), effective_shear(g, nu, g, nu)

    def contact_params(self) -> ContactParams:
        """The contact kernels' record: E*, G*, c_n, c_t, mu, mu_r."""
        e_star, g_star = self.pair_constants()
        c_t = self.damping_c if self.tangential_damping else 0.0
        return ContactParams(float(e_star), float(g_star), float(self.damping_c), float(c_t),
                             float(self.friction), float(self.rolling_friction))

    def sphere_mass(self, radius):
        return self.density * 4.0 / 3.0 * math.pi * radius**3

    def pairs_of_smallest(self) -> list[tuple[float, float]]:
        """(m*, R*) of the smallest sphere paired with each of `PAIR_RADII` radii from itself to the
        largest (geometric steps), for the bounds of a bed of unequal spheres: at a fixed radius
        ratio a pair's contact time and lubrication bound scale as a power of its size, so the
        smallest sphere's pairs hold the minimum; which partner is worst depends on the law."""
        lo, hi = self.radius_range
        m1 = self.sphere_mass(lo)
        out = []
        for r2 in map(float, np.geomspace(lo, hi, PAIR_RADII)):
            m2 = self.sphere_mass(r2)
            out.append((m1 * m2 / (m1 + m2), lo * r2 / (lo + r2)))
        return out

    def time_step_bounds(self, speed: float) -> dict[str, float]:
        """The stability bounds on dt: Rayleigh time and Hertz contact time at `speed`; for unequal
        spheres (`radius_range`) the smallest sphere's Rayleigh time and the shortest contact time
        of the smallest sphere's pairs (`pairs_of_smallest`)."""
        e_star, _ = self.pair_constants()
        if self.radius_range is None:
            m = self.mass
            r, t_c = self.radius, hertz_contact_time(m / 2, self.radius / 2, e_star, speed)
        else:
            r = self.radius_range[0]
            t_c = min(hertz_contact_time(m_star, r_star, e_star, speed)
                      for m_star, r_star in self.pairs_of_smallest())
        return {
            "rayleigh_time": rayleigh_time(r, self.density, self.shear_modulus, self.poisson_ratio),
            "hertz_contact_time": t_c,
        }


@dataclass(frozen=True)
class Liquid:
    """The liquid of the pendular bridges (PHYSICS.md 5), of a scene whose effects have "bridges"."""

    surface_tension: float
    viscosity: float
    bridge_volume: float  # Vhat = V / R^3
    contact_angle: float  # rad
    min_separation: float  # S_o, m
    # factor on the lubrication while the particles overlap (liquid.contact_lubrication and
    # numerics.stiffness_scale: `physics.bridges.contact_lubrication_factor`); 1: the floored laws
    contact_lubrication: float = 1.0

    @classmethod
    def from_scene(cls, scene) -> Liquid:
        q = scene["liquid"]
        factor = bridges.contact_lubrication_factor(q["contact_lubrication"],
                                                    scene["numerics"]["stiffness_scale"])
        return cls(q["surface_tension"], q["viscosity"], q["bridge_volume"], q["contact_angle"],
                   q["min_separation"], factor)

    def rupture_distance(self, radius: float) -> float:
        """h_c (eq 2-17) of a bridge between two spheres of this radius."""
        return float(bridges.rupture_distance(radius, self.bridge_volume, self.contact_angle))

    def bridge_params(self) -> BridgeParams:
        """The wet pair kernel's record: gamma, mu_l, S_o, h_c / R, the Mikami coefficients A, B, C
        (computed once here rather than per pair and step), and the factor on the lubrication while
        the particles overlap (`contact_lubrication`)."""
        a, b, c = bridges.mikami_coefficients(self.bridge_volume, self.contact_angle)
        return BridgeParams(float(self.surface_tension), float(self.viscosity), float(self.min_separation),
                            self.rupture_distance(1.0), float(a), float(b), float(c),
                            float(self.contact_lubrication))

    def lubrication_time_step(self, material: Material) -> float:
        """2 m* / (3 c_n(S_o)) for particles of `material`: the stability limit of the normal
        lubrication of a bed in which every bridge sits at the floor S_o.

        The pair's Crank-Nicolson damper (`dem.forces.pair_forces_wet`) is stable at any step for an
        isolated pair, but the half-step velocities of a particle held by kappa bridges decay only
        while b = c_n dt / m* < 2 / (kappa - 1); close-packed spheres (the largest eigenvalue of
        M^-1 C is 8 c_n / m, kappa = 4) need b < 2/3, a third of the isolated pair's explicit limit
        2 m* / c_n(S_o) (`physics.bridges.lubrication_time_step_bound`).

        For unequal spheres the bound is the least over the smallest sphere's pairs
        (`Material.pairs_of_smallest`): 2 m* / c_n(S_o) at the pair's bridge radius, the harmonic
        mean, over the same 3 of the close-packed equal spheres (a small sphere wedged among large
        ones is not that packing: the factor is the equal-sphere one, not derived for mixtures).

        The bound is the same whatever liquid.contact_lubrication says: with "off" (or "scaled")
        the overlapping pairs lose (or weaken) their damper, but a pair at 0 <= h <= S_o keeps
        c_n(S_o), the largest coefficient, so a bed can still hold bridges at the floor.
        """
        if material.radius_range is None:
            single = bridges.lubrication_time_step_bound(0.5 * material.mass, material.radius, self.viscosity,
                                                         self.min_separation)
        else:  # unequal spheres: the smallest sphere's pairs, each at its harmonic bridge radius 2 R*
            single = min(bridges.lubrication_time_step_bound(m_star, 2.0 * r_star, self.viscosity,
                                                             self.min_separation)
                         for m_star, r_star in material.pairs_of_smallest())
        return float(single / 3.0)


# Steps per Hertz collision that the auto time step guarantees at dt_safety = 1.
STEPS_PER_CONTACT = 5.0


def auto_time_step(
    material: Material, dt_safety: float, speed: float, liquid: Liquid | None = None
) -> tuple[float, dict]:
    """dt = dt_safety * min(T_R, t_c(speed) / 5, dt_lub): at the default safety 0.2, at least 25
    steps per collision at `speed` and 1/5 of the Rayleigh time; in a wet scene dt_lub is the
    stability limit of the lubrication in a close-packed bed with every bridge at the asperity floor
    (`Liquid.lubrication_time_step`, PHYSICS.md 5), so any dt_safety up to 1 is stable there.
    Returns dt and the bounds used."""
    b = material.time_step_bounds(speed)
    bound = min(b["rayleigh_time"], b["hertz_contact_time"] / STEPS_PER_CONTACT)
    if liquid is not None:
        b["lubrication_time_step"] = liquid.lubrication_time_step(material)
        bound = min(bound, b["lubrication_time_step"])
    return dt_safety * bound, dict(b, stability_bound=bound, reference_speed=speed)
