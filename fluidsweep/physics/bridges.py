"""Pendular liquid-bridge force laws: capillary force, rupture distance, lubrication (PHYSICS.md 5).

Scalar functions only, like `fluidsweep.physics.contact`; the pair kernel computes the geometry
(separation h = |x1 - x2| - R1 - R2, normal and tangential relative velocity) once and composes
these. All quantities SI; `bridge_volume` is the dimensionless Vhat = V_bridge / R^3 of the scene
key liquid.bridge_volume; `contact_angle` is in radians. R is the bridge radius of
`bridge_radius` (the harmonic mean for unequal spheres). Every parameter is an argument: numba
freezes globals at compile time. The defaults are the scene's (fluidsweep.scene, PHYSICS.md 5).
"""

import math

from numba import njit

# The lubrication of overlapping particles (scene key liquid.contact_lubrication, default "off"):
# "floored", the laws at h_eff = S_o throughout the contact (the thesis' reading); "off", none while
# h < 0 (the floored value still acts at 0 <= h <= S_o); "scaled", the floored value times
# stiffness_scale^0.4, so that a softened contact dissipates what the full-stiffness one does.
CONTACT_LUBRICATION = ("floored", "off", "scaled")


@njit(cache=True)
def bridge_radius(r1, r2):
    """R = 2 R1 R2 / (R1 + R2), the harmonic mean used by eqs 2-15 to 2-19 for unequal spheres.

    For equal spheres R is the particle radius (not the effective radius R* = R/2 of the contact laws).
    """
    return 2.0 * r1 * r2 / (r1 + r2)


@njit(cache=True)
def rupture_distance(radius, bridge_volume, contact_angle):
    """h_c = R (0.62 theta + 0.99) Vhat^0.34 (eq 2-17: Mikami et al. 1998's fit, not Lian et al.
    1993's criterion (1 + theta / 2) V^(1/3)), Vhat = V / R^3; within 8 % of the exact meniscus's
    rupture (tests/unit/test_bridges.py)."""
    return radius * (0.62 * contact_angle + 0.99) * bridge_volume**0.34


@njit(cache=True)
def mikami_coefficients(bridge_volume, contact_angle):
    """(A, B, C) of the Mikami et al. (1998) particle-particle fit (eq 2-16, with C corrected):

    A = -1.1 Vhat^-0.53, B = (-0.34 ln Vhat - 0.96) theta^2 - 0.019 ln Vhat + 0.48,
    C = 0.0042 ln Vhat + 0.078 (the printed 0.0078 drops a digit of Mikami's constant).
    """
    ln_v = math.log(bridge_volume)
    a = -1.1 * bridge_volume ** (-0.53)
    b = (-0.34 * ln_v - 0.96) * contact_angle * contact_angle - 0.019 * ln_v + 0.48
    c = 0.0042 * ln_v + 0.078
    return a, b, c


@njit(cache=True)
def capillary_force_fit(h, radius, surface_tension, a, b, c):
    """F_c = pi R gamma (exp(A hhat + B) + C), hhat = max(h, 0) / R (eq 2-15), with the fit's
    (A, B, C) from `mikami_coefficients`: the form the pair kernel calls, coefficients computed once."""
    return math.pi * radius * surface_tension * (math.exp(a * max(h, 0.0) / radius + b) + c)


@njit(cache=True)
def capillary_fit_at_contact(b, c):
    """Fhat(0) = exp(B) + C: the fit at contact, which overlapping particles (h < 0) also get; the
    same for every pair of a liquid, so the pair kernel computes it once per call."""
    return math.exp(b) + c


@njit(cache=True)
def capillary_force_at_contact(radius, surface_tension, fit_at_contact):
    """F_c(h <= 0) = pi R gamma Fhat(0), Fhat(0) from `capillary_fit_at_contact`: bit for bit
    `capillary_force_fit` at h <= 0 (there A max(h, 0) / R = -0 and exp(-0 + B) = exp(B)), without
    its exponential."""
    return math.pi * radius * surface_tension * fit_at_contact


@njit(cache=True)
def capillary_force(h, radius, surface_tension, bridge_volume, contact_angle):
    """Attractive capillary force magnitude (>= 0) of a bridge at surface separation h (eqs 2-15, 2-16).

    Mikami et al. (1998) particle-particle fit: F_c = pi R gamma Fhat(hhat), Fhat = exp(A hhat + B) + C,
    hhat = max(h, 0) / R, A, B, C of `mikami_coefficients`. Overlapping particles (h < 0) get the
    contact value. The caller applies the direction (pulling the centres together) and the rupture
    test (h > h_c: no force).

    Two departures from the printed thesis (PHYSICS.md 5): (a) the fit is normalised by pi R gamma,
    not the printed 2 pi R gamma, which would give about 3.8 pi R gamma at contact, far above
    Fisher's limit 2 pi R gamma for two equal spheres; with pi R gamma the contact value is
    1.9 to 2.0 pi R gamma for small volumes; (b) C = 0.0042 ln Vhat + 0.078 (Mikami's constant):
    the printed 0.0078 drops a digit.
    """
    a, b, c = mikami_coefficients(bridge_volume, contact_angle)
    return capillary_force_fit(h, radius, surface_tension, a, b, c)


@njit(cache=True)
def lubrication_normal_coefficient(h, radius, viscosity, min_separation):
    """c_n = 6 pi mu_l R^2 / (2 h_eff), h_eff = max(h, S_o): the c in F_vn = -c_n v_n (eq 2-18).

    As printed, eq 2-18 is twice Reynolds' lubrication force between two equal spheres,
    6 pi mu_l (R/2)^2 v_n / h with the effective radius R/2; PHYSICS.md keeps the thesis' form.
    The floor S_o (asperity size) keeps it finite at contact and under overlap (h < 0).
    """
    return 6.0 * math.pi * viscosity * radius * radius / (2.0 * max(h, min_separation))


@njit(cache=True)
def lubrication_normal(h, radius, viscosity, v_n, min_separation):
    """Normal viscous force of a bridge, F_vn = -6 pi mu_l R^2 v_n / (2 h_eff) (eq 2-18).

    v_n is the normal relative velocity, > 0 when the surfaces separate; the returned value is the
    force along n on particle 1 (n from 2 to 1), so it opposes v_n: it resists both approach and
    separation. h_eff = max(h, S_o); see `lubrication_normal_coefficient` for the factor 2 relative
    to Reynolds.
    """
    return -lubrication_normal_coefficient(h, radius, viscosity, min_separation) * v_n


@njit(cache=True)
def lubrication_tangential_coefficient(h, radius, viscosity, min_separation):
    """c_t = (8/15 ln(R / (2 h_eff)) + 0.9588) 6 pi mu_l R: the c in F_vt = -c_t v_t (eq 2-19).

    h_eff = max(h, S_o) as in the normal law, which keeps the logarithm finite at contact and under
    overlap.
    """
    h_eff = max(h, min_separation)
    return (8.0 / 15.0 * math.log(radius / (2.0 * h_eff)) + 0.9588) * 6.0 * math.pi * viscosity * radius


@njit(cache=True)
def lubrication_tangential(h, radius, viscosity, v_t, min_separation):
    """Tangential viscous force F_vt = -(8/15 ln(R / (2 h_eff)) + 0.9588) 6 pi mu_l R v_t (eq 2-19).

    v_t is a component (or the magnitude) of the tangential relative velocity of particle 1 against
    particle 2; the returned value opposes it.
    """
    return -lubrication_tangential_coefficient(h, radius, viscosity, min_separation) * v_t


def contact_lubrication_factor(mode, stiffness_scale):
    """The factor on both lubrication coefficients while the particles overlap (h < 0), for the
    scene key liquid.contact_lubrication: 1 for "floored", 0 for "off", stiffness_scale^0.4 for
    "scaled".

    Why s^0.4: the floored damper c_n(S_o) dissipates W = c_n(S_o) int v_n^2 dt over a contact;
    in Hertz's scaling (overlap by the elastic peak L = (5 m* v^2 / (4 k_n))^(2/5), time by L / v)
    W = c_n(S_o) v L int a'^2 dtau, and the integral depends on E only through this small damper
    itself, so to first order in c_n(S_o) L / (m* v) W scales as L, that is as E^-0.4. Softening E
    by s multiplies L by s^-0.4; the factor s^0.4 restores the full-stiffness loss.
    """
    if mode == "floored":
        return 1.0
    if mode == "off":
        return 0.0
    if mode == "scaled":
        return float(stiffness_scale) ** 0.4
    raise ValueError(f"contact lubrication {mode!r}: must be one of {', '.join(CONTACT_LUBRICATION)}")


@njit(cache=True)
def lubrication_time_step_bound(m_star, radius, viscosity, min_separation):
    """dt_max = 2 m* / c_n(S_o), c_n(S_o) = 6 pi mu_l R^2 / (2 S_o): explicit stability of eq 2-18.

    The largest lubrication coefficient (at h <= S_o) acting on the reduced mass m* is a linear
    damper m* dv/dt = -c_n v; an explicit step is stable only while dt < 2 m* / c_n (PHYSICS.md 5,
    stiffness warning). Far above the contact time step for water, not for glycerol-like liquids.
    """
    return 2.0 * m_star / lubrication_normal_coefficient(min_separation, radius, viscosity, min_separation)


# Conserved liquid (liquid.conserve, README "Conserved liquid"): each bridge has its own volume.
# The fit's coefficients are taken at Vhat >= FIT_FLOOR: there the particle-particle fit at theta = 0
# reaches Fisher's limit Fhat(0) = 2 (2 pi R gamma), and below it it would pass that limit (2.04 at
# 1e-5, 2.12 at 1e-6) while a vanishing bridge tends to it. The rupture distance keeps the bridge's
# own Vhat, so a small bridge still breaks sooner.
FIT_FLOOR = 3.4e-5


@njit(cache=True)
def film_share(r_own, r_other):
    """The share of a particle's liquid film that a bridge forming with a sphere of radius r_other
    gathers from it: the film on the cap of its surface inside the cone from its centre tangent to
    the other sphere, (1 - cos phi) / 2 with sin phi = r_other / (r_own + r_other) (the film-cap
    assumption of Shi & McCarthy 2008: the bridge is made of the liquid on the facing parts of
    both surfaces). Equal spheres: (1 - sqrt(3)/2) / 2 = 0.0670; their caps are the 30 degree caps
    of the kissing configuration, so a particle's bridges never claim the same film twice."""
    s = r_other / (r_own + r_other)
    return 0.5 * (1.0 - math.sqrt(1.0 - s * s))


@njit(cache=True)
def bridge_draws(liquid_a, liquid_b, r_a, r_b, max_volume):
    """(draw from a, draw from b) of a bridge forming between particles that carry liquid_a and
    liquid_b: each gives `film_share` of its liquid; where the two exceed max_volume
    (liquid.bridge_volume R^3) both are scaled down to it in proportion, the rest staying on the
    particles (the cap of the liquid-migration model of Mani et al. 2015, MercuryDPM's
    LiquidMigrationWillet). The bridge holds their sum."""
    da = film_share(r_a, r_b) * liquid_a
    db = film_share(r_b, r_a) * liquid_b
    total = da + db
    if total > max_volume:
        scale = max_volume / total
        da *= scale
        db *= scale
    return da, db


@njit(cache=True)
def bridge_constants(volume, radius, contact_angle):
    """(h_c, A, B, C, Fhat(0)) of a bridge of its own volume V between spheres of bridge radius R:
    Vhat = V / R^3, h_c = `rupture_distance`(R, Vhat, theta) (eq 2-17), the Mikami fit's A, B, C
    (eq 2-16, `mikami_coefficients`) at max(Vhat, FIT_FLOOR), and Fhat(0) = exp(B) + C. Computed
    once when the bridge forms and kept in its pair's history."""
    vhat = volume / (radius * radius * radius)
    a, b, c = mikami_coefficients(max(vhat, FIT_FLOOR), contact_angle)
    return rupture_distance(radius, vhat, contact_angle), a, b, c, capillary_fit_at_contact(b, c)


# Wall bridges (liquid.wall_bridges, README "Wall bridges"): a sphere of radius R and a plane wall.
@njit(cache=True)
def wall_bridge_radius(radius):
    """R_b = 2 R: the harmonic mean 2 R1 R2 / (R1 + R2) of `bridge_radius` as R2 -> infinity. In
    Derjaguin's approximation a sphere-plane gap h + r^2 / (2 R) is the gap of two spheres of
    radius 2 R, so the sphere-plane bridge is the pair law (eqs 2-15 to 2-17) at R_b = 2 R and
    Vhat = V / R_b^3; its contact force tends to 2 pi R_b gamma = 4 pi R gamma, the sphere-plane
    limit of a vanishing bridge (Orr, Scriven & Rivas 1975)."""
    return 2.0 * radius


@njit(cache=True)
def wall_lubrication_normal_coefficient(h, radius, viscosity, min_separation):
    """c_n = 6 pi mu_l R^2 / h_eff, h_eff = max(h, S_o): the c in F = -c_n v_n of a sphere
    approaching a plane through a liquid, the leading term of Brenner's (1961) exact solution
    (Cox & Brenner 1967). Not doubled as eq 2-18 is for two spheres (PHYSICS.md 5)."""
    return 6.0 * math.pi * viscosity * radius * radius / max(h, min_separation)


@njit(cache=True)
def wall_lubrication_tangential_coefficient(h, radius, viscosity, min_separation):
    """c_t = (8/15 ln(R / h_eff) + 0.9588) 6 pi mu_l R: a sphere translating parallel to a plane
    at gap h_eff = max(h, S_o) (Goldman, Cox & Brenner 1967, the law eq 2-19 takes at d = 2 h)."""
    h_eff = max(h, min_separation)
    return (8.0 / 15.0 * math.log(radius / h_eff) + 0.9588) * 6.0 * math.pi * viscosity * radius


@njit(cache=True)
def wall_capillary_force(h, radius, surface_tension, bridge_volume, contact_angle):
    """The capillary pull of a sphere-plane bridge of Vhat = V / (2 R)^3 at gap h: `capillary_force`
    at the bridge radius 2 R (`wall_bridge_radius`)."""
    return capillary_force(h, wall_bridge_radius(radius), surface_tension, bridge_volume, contact_angle)


@njit(cache=True)
def wall_rupture_distance(radius, bridge_volume, contact_angle):
    """h_c = 2 R (0.62 theta + 0.99) Vhat^0.34, Vhat = V / (2 R)^3: `rupture_distance` at 2 R."""
    return rupture_distance(wall_bridge_radius(radius), bridge_volume, contact_angle)
