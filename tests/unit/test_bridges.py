"""Liquid-bridge force laws (PHYSICS.md 5) against independent calculations.

The references are computed here, from first principles, not from the laws under test:
- the exact (Young-Laplace) meniscus between two equal spheres, for the capillary force and the
  rupture distance, itself checked against the published rupture criteria of Lian et al. (1993) and
  Willett et al. (2000) and against the toroidal (Fisher) approximation;
- Reynolds' thin-film equation between two spheres (normal lubrication), integrated numerically
  with the exact spherical gap;
- the thin-film equation of a sphere sliding past a plane (tangential lubrication), solved
  numerically for its cos(theta) pressure mode, which gives the 8/15 of Goldman, Cox & Brenner (1967)
  and O'Neill & Stewartson (1967) without using it.
"""

import functools
import math

import numpy as np
import pytest
from scipy.integrate import quad, simpson
from scipy.linalg import solve_banded
from scipy.optimize import brentq, minimize_scalar

from fluidsweep.materials import Material, auto_time_step, effective_youngs, shear_modulus
from fluidsweep.physics.bridges import (
    bridge_radius,
    capillary_force,
    lubrication_normal,
    lubrication_normal_coefficient,
    lubrication_tangential,
    lubrication_time_step_bound,
    mikami_coefficients,
    rupture_distance,
)
from fluidsweep.scene import SCHEMA

R = 5.0e-4
GAMMA = 0.072
S_O = SCHEMA["liquid"]["min_separation"][1]  # the scene's default asperity size

# ----- the exact meniscus (Young-Laplace) between two equal spheres -------------------------------
#
# Unit spheres (lengths over R), contact angle theta, bridge symmetric about the mid-plane x = 0 with
# its neck (radius y0) there. A meniscus of constant mean curvature transmits the same axial force
# through every cross-section (Orr, Scriven & Rivas 1975, J. Fluid Mech. 67, 723):
#   F / (pi gamma R) = 2 y cos(psi) - k y^2,  k = (p_in - p_out) R / gamma,  tan(psi) = dy/dx,
# so cos(psi) = (f + k y^2) / (2 y) along the meridian, f = F / (pi gamma R) = 2 y0 - k y0^2 at the
# neck. The meridian meets the sphere (centre at x = h/2 + 1) at filling angle phi, the point
# (h/2 + 1 - cos phi, sin phi), with psi = pi/2 - phi - theta there (the contact angle); that
# fixes k for given (phi, y0). Integrating dx/dy = 1/tan(psi) from the neck to the contact line gives
# the gap h and, with the two spherical caps removed, the volume. Valid for meridians that rise
# monotonically from the neck (concave bridges: theta up to about 0.5 at these volumes).


def _meniscus(phi, y0, theta):
    """(h, V, f) of the meniscus with neck radius y0 and filling angle phi (unit spheres):
    surface gap h / R, liquid volume V / R^3, force F / (pi gamma R). Raises ValueError when the
    meridian turns back before reaching the sphere (then the bridge holds more liquid)."""
    s, st = math.sin(phi), math.sin(phi + theta)
    k = 2.0 * (s * st - y0) / (s * s - y0 * y0)
    f = 2.0 * y0 - k * y0 * y0

    def dxdy(y):  # 1 / tan(psi); y = y0 + u^2 takes out the square-root singularity at the neck
        c = (f + k * y * y) / (2.0 * y)
        return c / math.sqrt(1.0 - c * c)

    top = math.sqrt(s - y0)
    opts = dict(epsabs=1e-13, epsrel=1e-11, limit=200)
    x_c = quad(lambda u: 2.0 * u * dxdy(y0 + u * u), 0.0, top, **opts)[0]
    v = quad(lambda u: 2.0 * u * math.pi * (y0 + u * u) ** 2 * dxdy(y0 + u * u), 0.0, top, **opts)[0]
    cap = 1.0 - math.cos(phi)  # the height of the wetted spherical cap
    return 2.0 * (x_c - cap), 2.0 * (v - math.pi * cap * cap * (3.0 - cap) / 3.0), f


def _meniscus_at_volume(y0, v_hat, theta):
    """(h, f) of the meniscus of neck radius y0 holding the volume v_hat (the filling angle root-found;
    the volume grows from below zero at phi = asin(y0))."""
    lo = math.asin(y0) + 1e-6 * y0

    def excess(phi):
        try:
            return _meniscus(phi, y0, theta)[1] - v_hat
        except ValueError:
            return 1.0
    step = 1e-3
    while excess(lo + step) < 0.0:
        step *= 1.5
    phi = brentq(excess, lo, lo + step, xtol=1e-14)
    h, _, f = _meniscus(phi, y0, theta)
    return h, f


@functools.cache
def young_laplace_rupture(v_hat, theta):
    """(h_c / R, neck radius at rupture): at fixed volume the gap of the meniscus family has a maximum
    over the neck radius, the stability limit beyond which no bridge exists (the rupture distance)."""
    fit = minimize_scalar(lambda ly: -_meniscus_at_volume(math.exp(ly), v_hat, theta)[0],
                          bounds=(math.log(1e-3), math.log(0.3)), method="bounded", options={"xatol": 1e-7})
    return -fit.fun, math.exp(fit.x)


def _stable_neck(h_hat, v_hat, theta):
    """The neck radius of the stable meniscus (wider than at rupture) at the gap h_hat."""
    _, y_rupture = young_laplace_rupture(v_hat, theta)
    hi = y_rupture
    while _meniscus_at_volume(hi, v_hat, theta)[0] > h_hat:
        hi *= 1.25
    return brentq(lambda y: _meniscus_at_volume(y, v_hat, theta)[0] - h_hat, hi / 1.25, hi, xtol=1e-13)


def young_laplace_force(h_hat, v_hat, theta):
    """F / (pi gamma R) of the stable meniscus at the gap h_hat = h / R."""
    return _meniscus_at_volume(_stable_neck(h_hat, v_hat, theta), v_hat, theta)[1]


def young_laplace_branch(v_hat, theta, n=41):
    """(h, f) along the stable branch, n necks from contact (h = 0) to rupture, spaced evenly in the
    filling of the gap (cosine spacing of the neck radius, dense at both ends)."""
    _, y_rupture = young_laplace_rupture(v_hat, theta)
    y_contact = _stable_neck(0.0, v_hat, theta)
    t = 0.5 * (1.0 - np.cos(np.linspace(0.0, math.pi, n)))
    pairs = [_meniscus_at_volume(y, v_hat, theta) for y in y_contact + (y_rupture - y_contact) * t]
    return np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])


def toroidal_force(h_hat, v_hat, theta=0.0):
    """F / (pi gamma R) of the toroidal (Fisher 1926) bridge at the gap h_hat = h / R (unit spheres).

    The meridian is a circular arc of radius r1 meeting each sphere at filling angle phi with contact
    angle theta: r1 = (h/2 + 1 - cos phi) / cos(phi + theta), neck radius
    r2 = sin phi - r1 (1 - sin(phi + theta)); phi is solved from the liquid volume (solid of revolution
    minus the two spherical caps). Gorge method: F = 2 pi gamma r2 + pi r2^2 dp,
    dp = gamma (1/r1 - 1/r2), i.e. F / (pi gamma) = r2 + r2^2 / r1.
    """

    def geometry(phi):
        r1 = (0.5 * h_hat + 1.0 - math.cos(phi)) / math.cos(phi + theta)
        r2 = math.sin(phi) - r1 * (1.0 - math.sin(phi + theta))
        zc = 0.5 * h_hat + 1.0 - math.cos(phi)
        cap = 1.0 - math.cos(phi)

        def area(z):
            return math.pi * (r2 + r1 - math.sqrt(r1 * r1 - z * z)) ** 2

        solid = quad(area, -zc, zc, epsrel=1e-12)[0]
        return solid - 2.0 * math.pi * cap**2 * (3.0 - cap) / 3.0, r2 + r2 * r2 / r1

    phi = brentq(lambda p: geometry(p)[0] - v_hat, 1e-3, 1.0, xtol=1e-14)
    return geometry(phi)[1]


def toroidal_contact_force(v_hat):
    """F / (pi R gamma) of a toroidal bridge (theta = 0) between two touching unit spheres: the
    meridian arc tangent to both spheres, r1 = (1 - cos phi) / cos phi, r2 = tan phi - r1."""
    return toroidal_force(0.0, v_hat, 0.0)


# Published closed forms for the rupture distance of a bridge between equal spheres (lengths over R,
# volume over R^3): Lian, Thornton & Adams (1993), J. Colloid Interface Sci. 161, 138:
# h_c = (1 + theta/2) V^(1/3); Willett, Adams, Johnson & Seville (2000), Langmuir 16, 9396, for
# equal spheres: h_c = (1 + theta/2) (V^(1/3) + 0.1 V^(2/3)).
def lian_rupture(v_hat, theta):
    return (1.0 + 0.5 * theta) * v_hat ** (1.0 / 3.0)


def willett_rupture(v_hat, theta):
    return (1.0 + 0.5 * theta) * (v_hat ** (1.0 / 3.0) + 0.1 * v_hat ** (2.0 / 3.0))


@pytest.mark.parametrize("v_hat, theta", [(1e-4, 0.0), (1e-3, 0.0), (1e-2, 0.0), (1e-3, 0.3), (1e-3, 0.5)])
def test_young_laplace_reference_reproduces_published_rupture_criteria(v_hat, theta):
    # The reference solver's stability limit against the two published criteria, which were fitted to
    # Young-Laplace solutions and experiments. Measured: Willett within 0.2-0.5 % at theta = 0
    # (2.6-4 % at theta = 0.3-0.5, where its (1 + theta/2) factor is a rough fit), Lian within 0.5-1.6 %
    # at theta = 0 and 1.6-3 % at theta > 0. Tolerances: 1 % (Willett, theta = 0), 4.5 % (all others).
    h_c, _ = young_laplace_rupture(v_hat, theta)
    tight = 0.01 if theta == 0.0 else 0.045
    assert willett_rupture(v_hat, theta) == pytest.approx(h_c, rel=tight)
    assert lian_rupture(v_hat, theta) == pytest.approx(h_c, rel=0.045)


@pytest.mark.parametrize("v_hat", [1e-6, 1e-4, 1e-3])
def test_young_laplace_reference_at_contact(v_hat):
    # Two independent limits of the reference at contact: Fisher's 2 pi R gamma as V -> 0 (the
    # contact force falls as about 2 - phi: 1.98 at V = 1e-6, phi = 0.03) and the toroidal bridge,
    # which Lian et al. (1993) found close to the exact meniscus at small volumes (measured here: 0.3 %
    # at 1e-6 to 1.5 % at 1e-3; tolerance 2 %).
    f = young_laplace_force(0.0, v_hat, 0.0)
    assert f == pytest.approx(toroidal_contact_force(v_hat), rel=0.02)
    if v_hat <= 1e-6:
        assert f == pytest.approx(2.0, rel=0.02)


def fhat_contact_printed(v_hat, normalisation):
    """Fhat(0) = exp(B) + C at theta = 0, times `normalisation` (in units of pi R gamma)."""
    ln_v = math.log(v_hat)
    return normalisation * (math.exp(-0.019 * ln_v + 0.48) + 0.0042 * ln_v + 0.078)


@pytest.mark.parametrize("v_hat", [1e-5, 1e-4])
def test_capillary_contact_force_is_fishers_limit_at_small_volume(v_hat):
    # Fisher's 2 pi R gamma is the V -> 0 limit for two equal touching spheres (theta = 0); the
    # brief's 5 % (issue 3). The fit gives 2.041 (1e-5) and 1.964 (1e-4) pi R gamma.
    f = capillary_force(0.0, R, GAMMA, v_hat, 0.0)
    assert f == pytest.approx(2.0 * math.pi * R * GAMMA, rel=0.05)


@pytest.mark.parametrize("v_hat", [1e-4, 1e-3])
def test_capillary_contact_force_matches_toroidal_bridge(v_hat):
    # At finite volume the contact force falls below Fisher's limit, F ~ pi R gamma (2 - phi): at
    # Vhat = 1e-3 the toroidal bridge gives 1.844 and the fit 1.892 pi R gamma (5.4 % below 2).
    # The toroidal (gorge) approximation is within a few per cent of the exact Laplace-Young
    # solution at these small volumes (Lian et al. 1993); the fit and it differ by 2.8 and 2.6 %.
    # 5 % covers both approximations.
    f = capillary_force(0.0, R, GAMMA, v_hat, 0.0) / (math.pi * R * GAMMA)
    assert f == pytest.approx(toroidal_contact_force(v_hat), rel=0.05)


def test_printed_normalisation_would_break_fishers_limit():
    # The printed 2 pi R gamma normalisation of eq 2-15 gives 3.78 pi R gamma at Vhat = 1e-3: 89 %
    # above Fisher's 2 pi R gamma, the maximum for two equal spheres. The corrected law is pi R gamma.
    printed = fhat_contact_printed(1e-3, 2.0)
    assert printed == pytest.approx(3.783, abs=1e-3)
    assert printed > 1.8 * 2.0
    implemented = capillary_force(0.0, R, GAMMA, 1e-3, 0.0) / (math.pi * R * GAMMA)
    assert implemented == pytest.approx(fhat_contact_printed(1e-3, 1.0), rel=1e-12)


# The Mikami fit against the exact meniscus, theta = 0, measured over 0 <= h < h_c(fit): at contact
# 1.0-3.0 % above; over the whole range within 11 % at Vhat = 1e-3 and 1e-2 and up to 26 % below
# at Vhat = 1e-4 (its exponential decays too fast in mid-range, 0.4-0.8 h_c); the work of rupture
# (the force integrated to the rupture distance) within 1.8-4.0 %. These are the fit's own errors,
# not the reference's (converged to 1e-6, and within 0.5 % of Willett's rupture criterion).
# Tolerances: 4 % at contact, the measured envelope plus 1 % elsewhere, 5 % on the work.
FIT_ENVELOPE = {1e-4: 0.27, 1e-3: 0.12, 1e-2: 0.12}


@pytest.mark.parametrize("v_hat", [1e-4, 1e-3, 1e-2])
def test_capillary_force_decays_monotonically_and_matches_young_laplace(v_hat):
    theta = 0.0
    h_c = rupture_distance(R, v_hat, theta)
    hs = np.linspace(0.0, h_c, 2001)
    f = np.array([capillary_force(h, R, GAMMA, v_hat, theta) for h in hs])
    assert np.all(np.diff(f) < 0.0)
    assert np.all(f > 0.0)
    # Overlap (h < 0) gets exactly the contact value.
    for h in (-1e-9, -1e-6, -0.05 * R):
        assert capillary_force(h, R, GAMMA, v_hat, theta) == f[0]
    fit = f / (math.pi * R * GAMMA)
    h_exact, f_exact = young_laplace_branch(v_hat, theta)
    assert h_exact[0] == pytest.approx(0.0, abs=1e-12)
    assert fit[0] == pytest.approx(f_exact[0], rel=0.04)
    inside = h_exact < h_c / R  # where both bridges exist
    fit_there = [capillary_force(h * R, R, GAMMA, v_hat, theta) / (math.pi * R * GAMMA)
                 for h in h_exact[inside]]
    np.testing.assert_allclose(fit_there, f_exact[inside], rtol=FIT_ENVELOPE[v_hat])
    # the work of rupture, the force integrated from contact to rupture (the reference's h runs from
    # 0 up to its stability limit)
    assert simpson(fit, x=hs / R) == pytest.approx(simpson(f_exact, x=h_exact), rel=0.05)


@pytest.mark.xfail(strict=True, reason=(
    "PHYSICS.md 5 contact-angle caution confirmed by the exact meniscus: with the printed B the fit's "
    "contact force rises with theta (2.14 at theta = 0.3, 2.66 at 0.5, in pi R gamma) while the exact "
    "one falls (1.78, 1.62): 20 % and 64 % high. The theta^2 term of eq 2-16 needs checking against "
    "Mikami et al. (1998); strict, so that a corrected B shows up as XPASS."))
@pytest.mark.parametrize("theta", [0.3, 0.5])
def test_capillary_force_with_contact_angle_matches_young_laplace(theta):
    fit = capillary_force(0.0, R, GAMMA, 1e-3, theta) / (math.pi * R * GAMMA)
    assert fit == pytest.approx(young_laplace_force(0.0, 1e-3, theta), rel=0.05)


@pytest.mark.parametrize("v_hat, theta", [(1e-4, 0.0), (1e-3, 0.0), (1e-2, 0.0), (1e-3, 0.3), (1e-3, 0.5)])
def test_rupture_distance(v_hat, theta):
    # Against the stability limit of the exact meniscus (the reference itself within 0.5 % of
    # Willett et al. 2000 at theta = 0). Mikami's fit (eq 2-17) ruptures 5.6-7.4 % short of it at
    # theta = 0 (and differs from Lian's (1 + theta/2) V^(1/3) by 0.7-6.9 %) and
    # within 1 % at theta = 0.3-0.5. Tolerance 8 %: the fit's own error, no more.
    h_exact, _ = young_laplace_rupture(v_hat, theta)
    assert rupture_distance(R, v_hat, theta) / R == pytest.approx(h_exact, rel=0.08)
    # dimensional: h_c scales with the bridge radius
    assert rupture_distance(2.0 * R, v_hat, theta) == pytest.approx(2.0 * rupture_distance(R, v_hat, theta),
                                                                    rel=1e-12)


def test_bridge_radius_is_harmonic_mean():
    assert bridge_radius(R, R) == pytest.approx(R, rel=1e-15)
    # 1/R = (1/R1 + 1/R2)/2: R1 = 1 mm, R2 = 0.25 mm -> 0.4 mm.
    assert bridge_radius(1e-3, 2.5e-4) == pytest.approx(4e-4, rel=1e-14)
    assert bridge_radius(2.5e-4, 1e-3) == bridge_radius(1e-3, 2.5e-4)


def test_lubrication_normal_scales_as_inverse_separation_and_is_floored():
    mu, v_n = 1e-3, 0.3
    ref = lubrication_normal(S_O, R, mu, v_n, S_O)
    # eq 2-18 at h = S_o recomputed by hand (round-off only).
    assert ref == pytest.approx(-6.0 * math.pi * mu * R**2 * v_n / (2.0 * S_O), rel=1e-12)
    for k in (1.0, 2.0, 7.5, 100.0, 1e3):
        assert lubrication_normal(k * S_O, R, mu, v_n, S_O) * k == pytest.approx(ref, rel=1e-12)
    for h in (0.999 * S_O, 1e-9, 0.0, -1e-6, -0.05 * R):
        assert lubrication_normal(h, R, mu, v_n, S_O) == ref
    assert math.isfinite(ref)
    # Opposes the normal relative velocity: resists separation (v_n > 0) and approach (v_n < 0).
    assert ref < 0.0
    assert lubrication_normal(3 * S_O, R, mu, -v_n, S_O) > 0.0
    assert lubrication_normal_coefficient(3 * S_O, R, mu, S_O) * v_n == pytest.approx(
        -lubrication_normal(3 * S_O, R, mu, v_n, S_O), rel=1e-15
    )


def thin_film_squeeze(eps, curved=2):
    """Reynolds' thin-film force between two unit spheres at surface gap eps approaching at unit speed,
    F / (6 pi mu v R), numerically, with the exact spherical gap g(r) = eps + 2 (1 - sqrt(1 - r^2))
    (curved = 1: a unit sphere and a plane, g(r) = eps + 1 - sqrt(1 - r^2)).

    Squeeze flow: the flux out through radius r is pi r^2 v = -(2 pi r g^3 / (12 mu)) dp/dr, so
    dp/dr = -6 mu v r / g^3, and with p = 0 at the equator F = int 2 pi r p dr = 6 pi mu v int r^3 / g^3 dr.
    For the parabolic gap the integral is R / (4 eps): Reynolds' 6 pi mu (R/2)^2 v / h, the leading term
    of the exact Stokes solution (Jeffrey & Onishi 1984, J. Fluid Mech. 139, 261; Kim & Karrila 1991,
    Microhydrodynamics: the reduced radius R1 R2 / (R1 + R2) = R/2).
    """
    def integrand(x):
        g = eps + curved * (1.0 - math.sqrt(1.0 - x * x))
        return x**3 / g**3

    knee = math.sqrt(eps)  # the film's width
    edges = [0.0, knee, min(30.0 * knee, 0.5), 1.0]
    pieces = zip(edges[:-1], edges[1:], strict=True)
    return sum(quad(integrand, lo, hi, epsrel=1e-11, limit=200)[0] for lo, hi in pieces)


@pytest.mark.parametrize("h_hat", [1e-4, 1e-3, 4e-3])
def test_lubrication_normal_is_twice_reynolds(h_hat):
    # Eq 2-18 as printed is twice the thin-film (Reynolds) force between two equal spheres
    # (PHYSICS.md 5). The thin film with the exact gap departs from Reynolds' parabolic-gap value
    # R / (4 h) by about 1.4 (h/R) ln(R/h), the curvature of the gap beyond the parabola (measured:
    # 0.13 % at h = 1e-4 R, 0.97 % at 1e-3 R, 3.0 % at 4e-3 R, the default floor S_o = 1e-6 m):
    # tolerance 2 (h/R) ln(R/h). The floor is set below h here so that the law acts at h itself.
    mu, v_n = 1e-3, 0.1
    h = h_hat * R
    tolerance = 2.0 * h_hat * math.log(1.0 / h_hat)
    film = 6.0 * math.pi * mu * v_n * R * thin_film_squeeze(h_hat)
    reynolds = 6.0 * math.pi * mu * (R / 2.0) ** 2 * v_n / h
    assert film == pytest.approx(reynolds, rel=tolerance)
    assert -lubrication_normal(h, R, mu, v_n, 1e-3 * h) == pytest.approx(2.0 * film, rel=tolerance)
    coefficient = lubrication_normal_coefficient(h, R, mu, 1e-3 * h)
    assert coefficient * v_n == pytest.approx(2.0 * film, rel=tolerance)


def sliding_thin_film(eps, n=20001):
    """F / (6 pi mu a U) on a sphere (radius a = 1) sliding without rotation at speed U past a plane at
    surface gap eps, from thin-film theory, numerically (a negative number: the force opposes U).

    Gap H(r) = eps + 1 - sqrt(1 - r^2); the sphere's motion moves the gap pattern, so Reynolds'
    equation reads div(H^3 grad p) = -6 mu U dH/dx; with p = P(r) cos(theta):
    (r H^3 P')' = H^3 P / r - 6 r H', P ~ r at the axis, P = 0 at the rim (r = 0.99). Solved by finite
    differences in s = ln r (tridiagonal). The force on the sphere is the shear stress at its surface,
    mu U / H + (H/2) dp/dx, plus the pressure's x component, p dH/dx, integrated over the film.
    The shear alone gives (1/3) ln(1/eps), the pressure (1/5) ln(1/eps): together the 8/15 of O'Neill &
    Stewartson (1967), J. Fluid Mech. 27, 705, and Goldman, Cox & Brenner (1967), Chem. Eng. Sci. 22,
    637. The O(1) constant (0.9588) needs the outer Stokes flow, which a thin film does not have.
    """
    s = np.linspace(math.log(1e-3 * math.sqrt(eps)), math.log(0.99), n)
    ds = s[1] - s[0]
    r = np.exp(s)

    def gap(x):
        return eps + 1.0 - np.sqrt(1.0 - x * x)

    slope = r / np.sqrt(1.0 - r * r)
    h3, h3f = gap(r) ** 3, gap(np.exp(0.5 * (s[1:] + s[:-1]))) ** 3
    bands, rhs = np.zeros((3, n)), np.zeros(n)
    bands[0, 2:] = h3f[1:] / ds**2
    bands[1, 1:-1] = -(h3f[1:] + h3f[:-1]) / ds**2 - h3[1:-1]
    bands[2, :-2] = h3f[:-1] / ds**2
    rhs[1:-1] = -6.0 * r[1:-1] ** 2 * slope[1:-1]
    bands[1, 0], bands[0, 1] = 1.0, -math.exp(-ds)  # P proportional to r next to the axis
    bands[1, -1] = 1.0  # P = 0 at the rim
    p = solve_banded((1, 1), bands, rhs)
    dp = np.gradient(p, ds) / r
    stress = 2.0 * math.pi / gap(r) + math.pi * 0.5 * gap(r) * (dp + p / r) + math.pi * p * slope
    return -simpson(stress * r * r, x=s) / (6.0 * math.pi)


def test_lubrication_tangential():
    mu, v_t = 1e-3, 0.2
    unit = 6.0 * math.pi * mu * R
    # The logarithm's coefficient, independently: the code's coefficient against ln(R/h) has the
    # thin film's slope (numerical 0.53301 between h = 1e-4 and 1e-5 R, 0.06 % below 8/15: the
    # film's O(h ln h) terms). Tolerance 0.5 %.
    h1, h2 = 1e-4, 1e-5
    film = (sliding_thin_film(h1) - sliding_thin_film(h2)) / math.log(h1 / h2)
    f1, f2 = (lubrication_tangential(h * R, R, mu, v_t, 1e-9 * R) for h in (h1, h2))
    code = (f2 - f1) / (-v_t * unit * math.log(h1 / h2))
    assert film == pytest.approx(8.0 / 15.0, rel=0.005)
    assert code == pytest.approx(film, rel=0.005)
    # The O(1) constant, as printed in Goldman, Cox & Brenner (1967) for a sphere of radius a at gap d
    # from a plane, f = (8/15) ln(a/d) + 0.9588, from O'Neill's (1964) exact solution: no independent
    # value is available to this test, and it is the only part checked against a printed number.
    # Eq 2-19 is that law with a = R and d = 2h (the thesis' R/(2h)).
    for h in (S_O, 3e-6, 1e-5, 1e-4):
        goldman = 8.0 / 15.0 * math.log(R / (2.0 * h)) + 0.9588
        assert -lubrication_tangential(h, R, mu, v_t, S_O) / (v_t * unit) == pytest.approx(goldman, rel=1e-12)
    floor = lubrication_tangential(S_O, R, mu, v_t, S_O)
    for h in (0.5 * S_O, 0.0, -1e-6, -0.05 * R):
        assert lubrication_tangential(h, R, mu, v_t, S_O) == floor
    assert math.isfinite(floor) and floor < 0.0
    assert lubrication_tangential(1e-5, R, mu, -v_t, S_O) > 0.0


def glass(stiffness_scale):
    """Table 4.1 soda-lime glass (PHYSICS.md 2), E optionally softened."""
    return Material(
        radius=R, density=2600.0, youngs_modulus=66e9 * stiffness_scale, poisson_ratio=0.25,
        friction=0.29, restitution=0.9, damping_c=0.0, tangential_damping=False,
    )


def test_lubrication_time_step_bound_against_dem_time_step():
    full = glass(1.0)
    m_star = full.mass / 2.0  # 6.81e-7 kg
    water = lubrication_time_step_bound(m_star, R, 1e-3, S_O)
    glycerol = lubrication_time_step_bound(m_star, R, 1.0, S_O)
    # 2 m* / (6 pi mu R^2 / (2 S_o)) by hand: 5.78e-4 s (water), 5.78e-7 s (glycerol).
    assert glycerol == pytest.approx(2.0 * m_star * 2.0 * S_O / (6.0 * math.pi * R**2), rel=1e-12)
    assert water == pytest.approx(1e3 * glycerol, rel=1e-12)
    # Consistency of the Material used for the DEM dt with the material helpers.
    assert effective_youngs(66e9, 0.25, 66e9, 0.25) == pytest.approx(full.pair_constants()[0])
    assert shear_modulus(66e9, 0.25) == pytest.approx(full.shear_modulus)
    # DEM auto dt (0.2 T_R; T_R = 5.37e-7 s at full E): 1.07e-7 s; at stiffness_scale 1e-3
    # (test-bed, demo-bed) the Hertz time at 1 m/s governs: 0.2 * 4.93e-5 s / 5 = 1.97e-6 s.
    dt_full, info_full = auto_time_step(full, 0.2, 1.0)
    dt_soft, _ = auto_time_step(glass(1e-3), 0.2, 1.0)
    assert info_full["rayleigh_time"] == pytest.approx(5.37e-7, rel=2e-3)
    # Water: the bound is far above the DEM dt either way (5380x full E, 293x softened).
    assert water > 100.0 * dt_soft and water > 1000.0 * dt_full
    # Glycerol (1 Pa s): below the softened DEM dt (0.29x), so that explicit dt is unstable, and
    # at full stiffness only 5.4x above the DEM dt, about the Rayleigh time itself (1.08x).
    assert glycerol < 0.5 * dt_soft
    assert glycerol < 10.0 * dt_full
    assert glycerol < 1.1 * info_full["rayleigh_time"]


# ----- the wet pair kernel against the laws evaluated at every pair --------------------------------
#
# dem.forces.pair_forces_wet skips what is zero or constant (the lubrication of overlapping pairs
# with liquid.contact_lubrication "off", the exponential at contact, the floored coefficients of the
# last bridge radius); the reference here evaluates every law at every bridged pair, as the kernel
# did before (PHYSICS.md 5), on random pairs of unequal spheres: touching, within S_o, stretched,
# beyond rupture, bridged or not.


def reference_wet_pair(x, v, w, a, b, ra, rb, ma, mb, spring, bridged, contact, bridge, dt, own=None):
    """(force on a, torque on a, torque on b, bridged after the step) of the pair (a, b): every law
    of PHYSICS.md 5 at the pair. The geometry (n = d / |d| as d * (1 / |d|), the contact-point
    velocity) and the contact's Hertz-Mindlin part are dem.forces' own (the dry kernel's, verified in
    tests/verification/test_verification.py), so that the comparison is of the liquid's laws.
    `own`: a conserved liquid's bridge, its (h_c, A, B, C), or False for a pair without liquid
    (a dry contact)."""
    from fluidsweep.dem.forces import _contact, _contact_velocity
    from fluidsweep.physics.bridges import capillary_force_fit, lubrication_tangential_coefficient

    gamma, mu_l, s_o, hc_factor, fa, fb, fc, in_contact = bridge
    d = x[a] - x[b]
    dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    h = dist - (ra + rb)
    r = bridge_radius(ra, rb)
    h_c = hc_factor * r
    if own:
        h_c, fa, fb, fc = own
    zero = np.zeros(3)
    if (not bridged and h > 0.0) or (bridged and h > h_c) or (own is False and h >= 0.0):
        return zero, zero, zero, False
    n = d * (1.0 / dist)
    vc = np.array(_contact_velocity(v, w, a, b, ra, rb, *n))
    f_contact = ft_contact = zero
    if h < 0.0:
        m_star = ma * mb / (ma + mb)
        hist = spring.reshape(1, 3).copy()
        out = _contact(*n, -h, *vc, hist, 0, ra * rb / (ra + rb), m_star, dt, contact)
        f_contact, ft_contact = np.array(out[:3]), np.array(out[3:6])
        if own is False:
            return f_contact, -ra * np.cross(n, ft_contact), -rb * np.cross(n, ft_contact), False
    vn = vc @ n
    lub = in_contact if h < 0.0 else 1.0
    c_t = lub * lubrication_tangential_coefficient(h, r, mu_l, s_o)
    c_n = lub * lubrication_normal_coefficient(h, r, mu_l, s_o)
    m_pair = ma * mb / (ma + mb)
    f_n = -capillary_force_fit(h, r, gamma, fa, fb, fc) - c_n / (1.0 + 0.5 * c_n * dt / m_pair) * vn
    lub_t = -c_t * (vc - vn * n)
    ft = ft_contact + lub_t
    torque = -np.cross(n, ft)
    return f_contact + f_n * n + lub_t, ra * torque, rb * torque, True


def assert_pair_matches(f, tq, a, b, force, tq_a, tq_b):
    """The kernel's force and torques on a and b are the reference's to 1e-12 of their size."""
    scale = 1e-12 * max(np.linalg.norm(force), np.linalg.norm(f[a]))
    np.testing.assert_allclose(f[a], force, rtol=0, atol=scale)
    np.testing.assert_allclose(f[b], -force, rtol=0, atol=scale)
    torque = 1e-12 * max(np.linalg.norm(tq_a), np.linalg.norm(tq[a]))
    np.testing.assert_allclose(tq[a], tq_a, rtol=0, atol=torque)
    np.testing.assert_allclose(tq[b], tq_b, rtol=0, atol=torque)


@pytest.mark.parametrize("mode", ["off", "floored", "scaled"])
def test_wet_pair_kernel_matches_the_laws_at_every_pair(mode):
    """2000 random pairs of spheres of 0.3 to 0.7 mm (each pair its own two spheres), surface gaps
    from -2 % of R to 1.3 h_c (a fifth within [0, S_o]), random velocities and spins, half bridged:
    the kernel's force and torques on every sphere equal the reference's to 1e-12 of the pair's
    force (the brief of issue 17 item 5: the cheaper step keeps the law's values to 1e-12; measured
    equal but for round-off in the order of the sums, about 1e-16), and the bridges it keeps,
    forms and ruptures are the reference's."""
    from fluidsweep.dem.forces import pair_forces_wet
    from fluidsweep.materials import Liquid
    from fluidsweep.scene import Scene

    scene = Scene.from_dict({
        "domain": {"width": 0.1, "height": 0.1, "thickness": 0.1},
        "particles": {"count": 0, "youngs_modulus": 66e6},
        "liquid": {"surface_tension": 0.07, "viscosity": 0.05, "contact_lubrication": mode},
        "numerics": {"stiffness_scale": 0.3},
        "run": {"duration": 0.0},
    })
    contact = Material.from_scene(scene).contact_params()
    liquid = Liquid.from_scene(scene)
    bridge = liquid.bridge_params()
    dt = 1e-6
    rng = np.random.default_rng(17)
    pairs_n = 2000
    radius = rng.uniform(3e-4, 7e-4, 2 * pairs_n)
    mass = 2600.0 * 4.0 / 3.0 * math.pi * radius**3
    ra, rb = radius[0::2], radius[1::2]
    h_c = liquid.rupture_distance(1.0) * 2.0 * ra * rb / (ra + rb)
    gap = np.where(rng.uniform(size=pairs_n) < 0.2, rng.uniform(0.0, S_O, pairs_n),
                   rng.uniform(-0.02 * ra, 1.3 * h_c))
    gap[:3] = 0.0, S_O, -1e-12
    direction = rng.normal(size=(pairs_n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    x = np.zeros((2 * pairs_n, 3))
    x[0::2] = rng.uniform(0.0, 0.1, (pairs_n, 3))
    x[1::2] = x[0::2] - direction * (ra + rb + gap)[:, None]
    v = rng.normal(0.0, 0.1, x.shape)
    w = rng.normal(0.0, 100.0, x.shape)
    pairs = np.arange(2 * pairs_n, dtype=np.int32).reshape(pairs_n, 2)
    hist = np.zeros((pairs_n, 4))
    hist[:, :3] = rng.normal(0.0, 1e-7, (pairs_n, 3)) * (gap < 0.0)[:, None]
    hist[:, 3] = rng.uniform(size=pairs_n) < 0.5
    f, tq = np.zeros_like(x), np.zeros_like(x)
    start = hist.copy()
    _, _, _, formed, ruptured = pair_forces_wet(x, v, w, radius, mass, pairs, hist, f, tq, contact, bridge,
                                                None, dt, 2 * pairs_n)
    kept = 0
    for p, (a, b) in enumerate(pairs):
        force, tq_a, tq_b, bridged = reference_wet_pair(
            x, v, w, a, b, radius[a], radius[b], mass[a], mass[b], start[p, :3], start[p, 3] != 0.0,
            contact, bridge, dt)
        assert_pair_matches(f, tq, a, b, force, tq_a, tq_b)
        assert (hist[p, 3] != 0.0) == bridged
        kept += bridged
    was = start[:, 3] != 0.0
    assert formed == np.count_nonzero(~was & (hist[:, 3] != 0.0))
    assert ruptured == np.count_nonzero(was & (hist[:, 3] == 0.0))
    assert kept > 600 and formed > 100 and ruptured > 100  # every branch is exercised


# ----- the conserved liquid (liquid.conserve) ------------------------------------------------------


def test_film_share_is_the_facing_cap_of_the_film():
    """The share is the area fraction (1 - cos phi) / 2 of the cap inside the cone tangent to the
    other sphere: for equal spheres phi = 30 degrees (the 12 caps of the kissing configuration
    claim 0.80 of the film, less than all of it), against a plane (r_other -> inf) half the film."""
    from fluidsweep.physics.bridges import film_share

    assert film_share(R, R) == pytest.approx((1 - math.cos(math.pi / 6)) / 2, rel=1e-15)
    assert 12 * film_share(R, R) == pytest.approx(0.8038, abs=1e-4)
    assert film_share(R, 1e9 * R) == pytest.approx(0.5, abs=1e-4)  # cos phi = sqrt(2e-9)
    small, big = 0.5 * R, 2 * R  # the cap a sphere's partner subtends: larger for a larger partner
    assert film_share(small, big) == pytest.approx((1 - math.cos(math.asin(big / (small + big)))) / 2)
    assert film_share(big, small) < film_share(R, R) < film_share(small, big)


def test_bridge_draws_are_capped_at_the_largest_bridge():
    from fluidsweep.physics.bridges import bridge_draws, film_share

    share = film_share(R, R)
    assert bridge_draws(3e-12, 1e-12, R, R, 1.0) == (share * 3e-12, share * 1e-12)
    assert bridge_draws(0.0, 0.0, R, R, 1.0) == (0.0, 0.0)
    cap = 1e-3 * R**3
    da, db = bridge_draws(0.1 * R**3, 0.3 * R**3, R, R, cap)
    assert da + db == pytest.approx(cap, rel=1e-15)
    assert db == pytest.approx(3 * da, rel=1e-15)  # the excess stays in proportion


def test_bridge_constants_are_the_laws_at_the_bridges_own_volume():
    """h_c and the fit at the bridge's own Vhat = V / R^3; the fit floored at FIT_FLOOR, where its
    contact value is Fisher's limit 2 (within 0.1 %), the rupture distance not."""
    from fluidsweep.physics.bridges import FIT_FLOOR, bridge_constants

    r = 4e-4
    for vhat in (1e-4, 1e-3, 0.05):
        h_c, a, b, c, fit0 = bridge_constants(vhat * r**3, r, 0.2)
        assert h_c == pytest.approx(rupture_distance(r, vhat, 0.2), rel=1e-14)
        assert (a, b, c) == pytest.approx(mikami_coefficients(vhat, 0.2), rel=1e-14)
        assert fit0 == pytest.approx(math.exp(b) + c, rel=1e-15)
    h_c, a, b, c, fit0 = bridge_constants(1e-7 * r**3, r, 0.0)
    assert h_c == pytest.approx(rupture_distance(r, 1e-7, 0.0), rel=1e-14)
    assert (a, b, c) == pytest.approx(mikami_coefficients(FIT_FLOOR, 0.0), rel=1e-14)
    assert fit0 == pytest.approx(2.0, rel=1e-3)


def conserved_pairs(n_pairs, seed):
    """Random pairs of unequal spheres (each its own two), as in the wet kernel's test, with random
    liquid (nearly half the spheres dry) and half of them bridged with a random volume."""
    from fluidsweep.physics.bridges import bridge_constants

    rng = np.random.default_rng(seed)
    radius = rng.uniform(3e-4, 7e-4, 2 * n_pairs)
    mass = 2600.0 * 4.0 / 3.0 * math.pi * radius**3
    ra, rb = radius[0::2], radius[1::2]
    r = 2.0 * ra * rb / (ra + rb)
    volume = rng.uniform(1e-5, 1e-2, n_pairs) * r**3
    h_c = np.array([bridge_constants(vol, rr, 0.1)[0] for vol, rr in zip(volume, r, strict=True)])
    gap = rng.uniform(-0.02 * ra, 1.3 * h_c)
    direction = rng.normal(size=(n_pairs, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    x = np.zeros((2 * n_pairs, 3))
    x[0::2] = rng.uniform(0.0, 0.1, (n_pairs, 3))
    x[1::2] = x[0::2] - direction * (ra + rb + gap)[:, None]
    liquid = rng.uniform(0.0, 0.01, 2 * n_pairs) * 4.0 / 3.0 * math.pi * radius**3
    liquid[rng.uniform(size=2 * n_pairs) < 0.45] = 0.0
    hist = np.zeros((n_pairs, 10))
    hist[:, :3] = rng.normal(0.0, 1e-7, (n_pairs, 3)) * (gap < 0.0)[:, None]
    on = rng.uniform(size=n_pairs) < 0.5
    for p in np.nonzero(on)[0]:
        hist[p, 3] = 1.0
        hist[p, 4] = volume[p]
        hist[p, 5:10] = bridge_constants(volume[p], r[p], 0.1)
    return x, rng.normal(0.0, 0.1, x.shape), rng.normal(0.0, 100.0, x.shape), radius, mass, liquid, hist


def test_conserved_liquid_kernel_matches_the_laws_and_keeps_the_liquid():
    """2000 random pairs with a conserved liquid: each bridge's force is the laws' at its own
    volume (1e-12 of the force, as for the fixed volume), a pair forms a bridge of the film-cap
    draws of its two spheres' liquid where it touches and has liquid, and none where both are dry
    (a dry contact, the dry kernel's force), a rupture gives half to each; the liquid in the
    particles plus the bridges is what it was to 1e-15 of it (round-off of one sum per particle)."""
    from fluidsweep.dem.forces import pair_forces_wet, settle_film
    from fluidsweep.dem.records import Film
    from fluidsweep.materials import Liquid
    from fluidsweep.physics.bridges import bridge_constants, bridge_draws
    from fluidsweep.scene import Scene

    scene = Scene.from_dict({
        "domain": {"width": 0.1, "height": 0.1, "thickness": 0.1},
        "particles": {"count": 0, "youngs_modulus": 66e6},
        "liquid": {"surface_tension": 0.07, "viscosity": 0.05, "contact_angle": 0.1, "conserve": True},
        "numerics": {"stiffness_scale": 0.3},
        "run": {"duration": 0.0},
    })
    contact = Material.from_scene(scene).contact_params()
    bridge = Liquid.from_scene(scene).bridge_params()
    n_pairs, dt = 2000, 1e-6
    x, v, w, radius, mass, liquid, hist = conserved_pairs(n_pairs, 5)
    film = Film(liquid.copy(), np.zeros(2 * n_pairs), np.zeros(2 * n_pairs), 0.1, 0.1)
    pairs = np.arange(2 * n_pairs, dtype=np.int32).reshape(n_pairs, 2)
    f, tq = np.zeros_like(x), np.zeros_like(x)
    start = hist.copy()
    total = math.fsum(liquid) + math.fsum(hist[:, 4])
    _, _, _, formed, ruptured = pair_forces_wet(x, v, w, radius, mass, pairs, hist, f, tq, contact, bridge,
                                                film, dt, 2 * n_pairs)
    settle_film(film, 2 * n_pairs)
    counts = {"kept": 0, "formed": 0, "dry": 0, "ruptured": 0}
    for p, (a, b) in enumerate(pairs):
        r = bridge_radius(radius[a], radius[b])
        h = np.linalg.norm(x[a] - x[b]) - radius[a] - radius[b]
        was = start[p, 3] != 0.0
        own = tuple(start[p, 5:9])
        expect_a, expect_b = liquid[a], liquid[b]
        if not was and h <= 0.0:
            da, db = bridge_draws(liquid[a], liquid[b], radius[a], radius[b], 0.1 * r**3)
            own = tuple(bridge_constants(da + db, r, 0.1)[:4]) if da + db > 0 else False
            expect_a, expect_b = liquid[a] - da, liquid[b] - db
            if own:
                assert hist[p, 4] == da + db and tuple(hist[p, 5:9]) == own
        force, tq_a, tq_b, bridged = reference_wet_pair(
            x, v, w, a, b, radius[a], radius[b], mass[a], mass[b], start[p, :3], was, contact, bridge, dt,
            own)
        if was and not bridged:
            expect_a, expect_b = liquid[a] + 0.5 * start[p, 4], liquid[b] + 0.5 * start[p, 4]
            assert (hist[p, 3:] == 0.0).all()
        assert_pair_matches(f, tq, a, b, force, tq_a, tq_b)
        assert (hist[p, 3] != 0.0) == bridged
        assert (film.liquid[a], film.liquid[b]) == (expect_a, expect_b)
        key = "kept" if was and bridged else "ruptured" if was else "formed" if bridged else (
            "dry" if own is False else None)
        if key:
            counts[key] += 1
    assert formed == counts["formed"] and ruptured == counts["ruptured"]
    assert min(counts.values()) > 20, counts  # every branch is exercised
    after = math.fsum(film.liquid) + math.fsum(hist[:, 4])
    assert after == pytest.approx(total, rel=1e-15, abs=0)
    assert (film.liquid >= 0).all() and not film.change.any() and not film.deficit.any()


def test_simultaneous_bridges_draw_on_the_liquid_at_the_start_of_the_step():
    """A sphere touching six others at once (a planar hexagon) forms six bridges in one step, each
    of the film-cap draws of the liquid it had before the step: the centre keeps
    (1 - 6 share) of it, and the bridges' volumes do not depend on the order of the pairs."""
    from fluidsweep.dem.forces import pair_forces_wet, settle_film
    from fluidsweep.dem.records import Film
    from fluidsweep.materials import Liquid
    from fluidsweep.physics.bridges import film_share
    from fluidsweep.scene import Scene

    scene = Scene.from_dict({"domain": {"width": 0.1, "height": 0.1, "thickness": 0.1},
                             "particles": {"count": 0}, "run": {"duration": 0.0},
                             "liquid": {"surface_tension": 0.07, "conserve": True}})
    contact = Material.from_scene(scene).contact_params()
    bridge = Liquid.from_scene(scene).bridge_params()
    angle = np.arange(6) * math.pi / 3
    x = np.zeros((7, 3))
    x[1:, 0], x[1:, 1] = 2 * R * np.cos(angle), 2 * R * np.sin(angle)
    x[1:] *= 1 - 1e-6  # every neighbour just touches
    liquid = np.full(7, 4e-3 * R**3)
    results = []
    for order in (np.arange(6), np.array([3, 0, 5, 1, 4, 2])):
        pairs = np.stack([np.zeros(6), 1 + order], axis=1).astype(np.int32)
        hist = np.zeros((6, 10))
        film = Film(liquid.copy(), np.zeros(7), np.zeros(7), 0.0, 1e-3)
        zeros = np.zeros((7, 3))
        _, _, _, formed, _ = pair_forces_wet(x, zeros, zeros, np.full(7, R), np.ones(7), pairs, hist,
                                             zeros.copy(), zeros.copy(), contact, bridge, film, 1e-9, 7)
        settle_film(film, 7)
        assert formed == 6 and not film.deficit.any()
        results.append((film.liquid.copy(), dict(zip(order.tolist(), hist[:, 4].tolist(), strict=True))))
    share = film_share(R, R)
    for kept, volumes in results:
        assert kept[0] == pytest.approx(liquid[0] * (1 - 6 * share), rel=1e-15)
        assert set(volumes.values()) == {share * liquid[0] + share * liquid[1]}
    assert results[0][1] == results[1][1]


def form_pinched(pinched, path, liquid, order=slice(None)):
    """Bridge the pinched sphere's pairs (conftest `Pinched`, r = 0.1 mm; every pair of the nine,
    in this order) within S_o of contact in one step, by `path`: "gas" (the liquid added at rest,
    forces.form_bridges) or "contact" (the wet kernel, then the settle). Returns (the film after
    the step, the pair history, the radii, the pairs)."""
    from fluidsweep.dem.forces import form_bridges, pair_forces_wet, settle_film
    from fluidsweep.dem.records import Film
    from fluidsweep.materials import Liquid
    from fluidsweep.scene import Scene

    x, radius = pinched(1e-4)
    pairs = np.array([(a, b) for a in range(9) for b in range(a + 1, 9)], dtype=np.int32)
    pairs = np.ascontiguousarray(pairs[order])
    hist = np.zeros((len(pairs), 10))
    film = Film(liquid.copy(), np.zeros(9), np.zeros(9), 0.0, 0.1)
    if path == "gas":
        form_bridges(x, radius, pairs, hist, S_O, 9, film)
        return film, hist, radius, pairs
    scene = Scene.from_dict({"domain": {"width": 0.1, "height": 0.1, "thickness": 0.1},
                             "particles": {"count": 0}, "run": {"duration": 0.0},
                             "liquid": {"surface_tension": 0.07, "conserve": True}})
    contact = Material.from_scene(scene).contact_params()
    bridge = Liquid.from_scene(scene).bridge_params()
    zeros = np.zeros((9, 3))
    x = x * (1 - 1e-9)  # every touching pair at h < 0
    pair_forces_wet(x, zeros, zeros, radius, np.ones(9), pairs, hist, zeros.copy(), zeros.copy(), contact,
                    bridge, film, 1e-9, 9)
    settle_film(film, 9)
    return film, hist, radius, pairs


@pytest.mark.parametrize("path", ["gas", "contact"])
def test_a_pinched_small_sphere_is_floored_at_zero_and_its_excess_counted(pinched, path):
    """Issue 17, the weak point of the film-cap rule with unequal spheres: the pinched sphere's
    eight bridges, formed in one step, claim pinched.claim = 1.097 of its liquid L (each below the
    cap, bridge_volume 0.1 R^3 here, so each draws its full share). Its liquid is floored at 0
    and the excess L (claim - 1) = 0.097 L is its deficit, to 1e-12 (the draws' sum rounds
    at 1e-16 of L, over 0.097 L); the others keep theirs and have none, and the liquid in the
    particles plus the bridges is the initial plus the deficit (1e-15 of it: one sum a particle).
    The pair order changes neither the bridges' volumes (bit for bit) nor the deficit (1e-15)."""
    from fluidsweep.physics.bridges import film_share

    _, radius = pinched(1e-4)
    assert 2 * film_share(radius[0], radius[1]) + 6 * film_share(radius[0], radius[3]) == pytest.approx(
        pinched.claim, rel=1e-15)
    liquid = 1e-3 * 4.0 / 3.0 * math.pi * radius**3
    film, hist, _, pairs = form_pinched(pinched, path, liquid)
    assert np.count_nonzero(hist[:, 3]) == 2 + 6 + 6  # the centre's eight, the ring's six
    assert film.liquid[0] == 0.0 and (film.liquid[1:] > 0).all()
    assert film.deficit[0] == pytest.approx(liquid[0] * (pinched.claim - 1.0), rel=1e-12)
    assert not film.deficit[1:].any()
    total = math.fsum(film.liquid) + math.fsum(hist[:, 4])
    assert total == pytest.approx(math.fsum(liquid) + film.deficit[0], rel=1e-15)
    order = np.random.default_rng(3).permutation(len(pairs))
    shuffled, hist_shuffled, _, _ = form_pinched(pinched, path, liquid, order)
    np.testing.assert_array_equal(hist_shuffled, hist[order])
    assert shuffled.deficit[0] == pytest.approx(film.deficit[0], rel=1e-15)


# ----- wall bridges (liquid.wall_bridges): the sphere-plane laws -----------------------------------


def toroidal_plane_force(h_hat, v_hat):
    """F / (pi gamma R) of the toroidal bridge (theta = 0) between a unit sphere and a plane at the
    gap h_hat, holding the volume v_hat = V / R^3: the meridian arc of radius r1 tangent to the
    plane (its centre at height r1) and to the sphere at filling angle phi (its centre on the
    sphere's normal there, at 1 + r1 from the sphere's centre), so r1 = (1 + h - cos phi) /
    (1 + cos phi); neck radius r2 = (1 + r1) sin phi - r1; gorge method as for two spheres,
    F / (pi gamma) = r2 + r2^2 / r1; phi from the volume of revolution less the sphere's cap."""

    def geometry(phi):
        c = math.cos(phi)
        r1 = (1.0 + h_hat - c) / (1.0 + c)
        rho = (1.0 + r1) * math.sin(phi)
        solid = quad(lambda z: math.pi * (rho - math.sqrt(max(r1 * r1 - (z - r1) ** 2, 0.0))) ** 2,
                     0.0, 1.0 + h_hat - c, epsrel=1e-12)[0]
        cap = 1.0 - c
        r2 = rho - r1
        return solid - math.pi * cap * cap * (3.0 - cap) / 3.0, r2 + r2 * r2 / r1

    phi = brentq(lambda p: geometry(p)[0] - v_hat, 1e-4, 1.2, xtol=1e-14)
    return geometry(phi)[1]


def test_toroidal_plane_bridge_tends_to_the_sphere_plane_limit():
    """The reference's own check: a vanishing sphere-plane bridge pulls with 4 pi R gamma (Orr,
    Scriven & Rivas 1975), its force falling like the pair's as the volume grows."""
    assert toroidal_plane_force(0.0, 1e-7) == pytest.approx(4.0, rel=0.01)
    assert toroidal_plane_force(0.0, 1e-3) < toroidal_plane_force(0.0, 1e-5) < 4.0


# The wall law (the pair fit at R_b = 2 R, Vhat = V / (2 R)^3) against the toroidal sphere-plane
# bridge, theta = 0, over 0 <= h < 0.9 h_c (37 gaps), measured: 2.9-4.5 % above at contact; at
# most 34 % (V = 1e-4 R^3), 19.5 % (1e-3) and 15 % (1e-2) apart in mid-range, where the pair fit
# also departs most from the exact meniscus (FIT_ENVELOPE); the work of rupture within 2.7, 1.8
# and 6.7 %. Both are approximations (the toroidal one a few per cent from the exact meniscus at
# small volumes). Tolerances: 5 % at contact, the measured envelope plus 1 %, 8 % on the work.
WALL_ENVELOPE = {1e-4: 0.35, 1e-3: 0.21, 1e-2: 0.16}


@pytest.mark.parametrize("volume", [1e-4, 1e-3, 1e-2])
def test_wall_capillary_force_matches_the_toroidal_sphere_plane_bridge(volume):
    from fluidsweep.physics.bridges import wall_capillary_force, wall_rupture_distance

    v_hat = volume / 8.0  # over (2 R)^3
    h_c = wall_rupture_distance(R, v_hat, 0.0)
    assert h_c == rupture_distance(2.0 * R, v_hat, 0.0)
    hs = np.linspace(0.0, 0.9 * h_c, 37)
    fit = np.array([wall_capillary_force(h, R, GAMMA, v_hat, 0.0) for h in hs]) / (math.pi * R * GAMMA)
    assert np.all(np.diff(fit) < 0.0)
    assert fit[0] == capillary_force(0.0, 2.0 * R, GAMMA, v_hat, 0.0) / (math.pi * R * GAMMA)
    toroidal = np.array([toroidal_plane_force(h / R, volume) for h in hs])
    assert fit[0] == pytest.approx(toroidal[0], rel=0.05)
    np.testing.assert_allclose(fit, toroidal, rtol=WALL_ENVELOPE[volume])
    assert simpson(fit, x=hs) == pytest.approx(simpson(toroidal, x=hs), rel=0.08)


@pytest.mark.parametrize("h_hat", [1e-4, 1e-3, 4e-3])
def test_wall_lubrication_normal_is_reynolds_sphere_plane(h_hat):
    """F = 6 pi mu R^2 v / h (Brenner 1961's leading term): the thin film between a sphere and a
    plane with the exact gap departs from it by 2.4-2.6 (h/R) ln(R/h) (measured at h = 1e-4 to
    4e-3 R: the gap's curvature beyond the parabola, more than between two spheres' 1.4):
    tolerance 3 (h/R) ln(R/h)."""
    from fluidsweep.physics.bridges import wall_lubrication_normal_coefficient

    mu, v_n = 1e-3, 0.1
    h = h_hat * R
    tolerance = 3.0 * h_hat * math.log(1.0 / h_hat)
    film = 6.0 * math.pi * mu * v_n * R * thin_film_squeeze(h_hat, curved=1)
    coefficient = wall_lubrication_normal_coefficient(h, R, mu, 1e-3 * h)
    assert coefficient * v_n == pytest.approx(film, rel=tolerance)
    assert coefficient == pytest.approx(6.0 * math.pi * mu * R * R / h, rel=1e-15)
    floor = wall_lubrication_normal_coefficient(S_O, R, mu, S_O)
    for below in (0.5 * S_O, 0.0, -0.01 * R):
        assert wall_lubrication_normal_coefficient(below, R, mu, S_O) == floor


def test_wall_lubrication_tangential_is_goldman_cox_brenner():
    """The logarithm's slope is the sliding thin film's (sphere and plane, 8/15, to 0.5 %), the
    constant Goldman, Cox & Brenner's printed 0.9588 at d = h (not the pair law's 2 h)."""
    from fluidsweep.physics.bridges import wall_lubrication_tangential_coefficient

    mu = 1e-3
    unit = 6.0 * math.pi * mu * R
    h1, h2 = 1e-4, 1e-5
    film = (sliding_thin_film(h1) - sliding_thin_film(h2)) / math.log(h1 / h2)
    c1, c2 = (wall_lubrication_tangential_coefficient(h * R, R, mu, 1e-9 * R) for h in (h1, h2))
    assert (c2 - c1) / (unit * math.log(h1 / h2)) == pytest.approx(film, rel=0.005)
    for h in (S_O, 1e-5, 1e-4):
        goldman = 8.0 / 15.0 * math.log(R / h) + 0.9588
        coefficient = wall_lubrication_tangential_coefficient(h, R, mu, S_O)
        assert coefficient / unit == pytest.approx(goldman, rel=1e-14)
    assert wall_lubrication_tangential_coefficient(0.0, R, mu, S_O) == (
        wall_lubrication_tangential_coefficient(S_O, R, mu, S_O))
