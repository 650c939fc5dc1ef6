"""Liquid-bridge force laws (PHYSICS.md 5) against independent calculations."""

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from fluidsweep.materials import Material, auto_time_step, effective_youngs, shear_modulus
from fluidsweep.physics.bridges import (
    DEFAULT_MIN_SEPARATION,
    bridge_radius,
    capillary_force,
    lubrication_normal,
    lubrication_normal_coefficient,
    lubrication_tangential,
    lubrication_time_step_bound,
    rupture_distance,
)

R = 5.0e-4
GAMMA = 0.072
S_O = DEFAULT_MIN_SEPARATION


def toroidal_contact_force(v_hat):
    """F / (pi R gamma) of a toroidal bridge (theta = 0) between two touching unit spheres.

    Independent of the Mikami fit: the meridian is a circular arc of radius r1 tangent to both
    spheres at filling angle phi, r1 = (1 - cos phi) / cos phi, neck radius r2 = tan phi - r1; phi
    is solved from the liquid volume (solid of revolution minus the two spherical caps). Gorge
    method: F = 2 pi gamma r2 - pi r2^2 dp, dp = gamma (1/r2 - 1/r1), i.e. F / (pi gamma) = r2 + r2^2 / r1.
    """

    def geometry(phi):
        r1 = (1.0 - math.cos(phi)) / math.cos(phi)
        r2 = math.tan(phi) - r1
        zc = 1.0 - math.cos(phi)

        def area(z):
            return math.pi * (r2 + r1 - math.sqrt(r1 * r1 - z * z)) ** 2

        solid = quad(area, -zc, zc, epsrel=1e-12)[0]
        caps = 2.0 * math.pi * zc**2 * (3.0 - zc) / 3.0
        return solid - caps, r2 + r2 * r2 / r1

    phi = brentq(lambda p: geometry(p)[0] - v_hat, 1e-3, 1.0, xtol=1e-14)
    return geometry(phi)[1]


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


@pytest.mark.parametrize("v_hat, theta", [(1e-4, 0.0), (1e-3, 0.0), (1e-2, 0.0), (1e-3, 0.3)])
def test_capillary_force_decays_monotonically_and_matches_fit(v_hat, theta):
    h_c = rupture_distance(R, v_hat, theta)
    hs = np.linspace(0.0, h_c, 2001)
    f = np.array([capillary_force(h, R, GAMMA, v_hat, theta) for h in hs])
    assert np.all(np.diff(f) < 0.0)
    assert np.all(f > 0.0)
    # Mikami's fit recomputed here (round-off only: rel 1e-12).
    ln_v = math.log(v_hat)
    a = -1.1 * v_hat**-0.53
    b = (-0.34 * ln_v - 0.96) * theta**2 - 0.019 * ln_v + 0.48
    c = 0.0042 * ln_v + 0.078
    expected = math.pi * R * GAMMA * (np.exp(a * hs / R + b) + c)
    np.testing.assert_allclose(f, expected, rtol=1e-12)
    # Overlap (h < 0) gets exactly the contact value.
    for h in (-1e-9, -1e-6, -0.05 * R):
        assert capillary_force(h, R, GAMMA, v_hat, theta) == f[0]


@pytest.mark.parametrize("v_hat, theta", [(1e-4, 0.0), (1e-3, 0.0), (1e-2, 0.0), (1e-3, 0.5), (0.05, 1.0)])
def test_rupture_distance(v_hat, theta):
    # eq 2-17 recomputed (round-off only); h_c/R = 0.99 * 1e-3^0.34 = 0.0945 at Vhat = 1e-3, theta = 0.
    expected = R * (0.62 * theta + 0.99) * v_hat**0.34
    assert rupture_distance(R, v_hat, theta) == pytest.approx(expected, rel=1e-12)
    assert rupture_distance(R, 1e-3, 0.0) / R == pytest.approx(0.09455, abs=1e-5)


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


def test_lubrication_normal_is_twice_reynolds():
    # As printed eq 2-18 is twice Reynolds' 6 pi mu (R/2)^2 v / h for two equal spheres (PHYSICS.md 5).
    mu, v_n, h = 1e-3, 0.1, 2e-5
    reynolds = 6.0 * math.pi * mu * (R / 2.0) ** 2 * v_n / h
    assert -lubrication_normal(h, R, mu, v_n, S_O) == pytest.approx(2.0 * reynolds, rel=1e-12)


def test_lubrication_tangential():
    mu, v_t = 1e-3, 0.2

    def printed(h):
        return (8.0 / 15.0 * math.log(R / (2.0 * h)) + 0.9588) * 6.0 * math.pi * mu * R * v_t

    for h in (S_O, 3e-6, 1e-5, 1e-4):
        assert lubrication_tangential(h, R, mu, v_t, S_O) == pytest.approx(-printed(h), rel=1e-12)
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
