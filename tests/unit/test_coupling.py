"""Particle-gas mapping: conservation, continuity across faces, exact reciprocity (PHYSICS.md 6)."""

import math

import numpy as np
import pytest

from fluidsweep.coupling.exchange import (
    drag_state,
    gas_coefficients,
    particle_fields,
    particle_gas_forces,
    void_fraction,
)
from fluidsweep.coupling.mapping import gather, node_sets, weights

NX, NY, DX, DY, T = 6, 10, 3e-3, 3e-3, 1e-3
R = 5e-4
VP = 4 / 3 * math.pi * R**3
RHO, MU = 1.2, 1.8e-5


def cloud(n=300, seed=1):
    rng = np.random.default_rng(seed)
    x = np.c_[rng.uniform(R, NX * DX - R, n), rng.uniform(R, NY * DY - R, n), np.full(n, T / 2)]
    return x, np.full(n, R), rng.normal(scale=0.3, size=(n, 3))


def random_gas(seed=2):
    rng = np.random.default_rng(seed)
    ux = rng.normal(size=(NY, NX + 1))
    ux[:, [0, -1]] = 0.0
    uy = rng.normal(size=(NY + 1, NX))
    return rng.normal(scale=10.0, size=(NY, NX)), ux, uy


def test_void_fraction_conserves_solid_volume():
    x, r, _ = cloud()
    eps, hits = void_fraction(x, r, NX, NY, DX, DY, T, 0.0)
    assert hits == 0
    # every particle's whole volume lands in the box's cells (weights sum to 1), to round-off
    assert ((1 - eps).sum() * DX * DY * T) == pytest.approx(len(x) * VP, rel=1e-12)


def test_void_fraction_floor_is_applied_and_counted():
    x = np.tile([[DX / 2, DY / 2, T / 2]], (20, 1))  # 20 particles at one cell centre: eps < 0
    eps, hits = void_fraction(x, np.full(20, R), NX, NY, DX, DY, T, 0.3)
    assert hits == 1 and eps[0, 0] == 0.3 and eps.min() == 0.3


def test_void_fraction_does_not_jump_when_a_particle_crosses_a_face():
    # one particle moved in steps of dx/1000 across the face x = 2 dx: eps changes by at most the
    # bilinear slope times the step, (V_p / V_cell) / 1000 per step, never by a cell's share at once
    xs = np.linspace(1.6 * DX, 2.4 * DX, 801)
    step_bound = VP / (DX * DY * T) / 1000 * 1.001
    prev = None
    for xp in xs:
        eps, _ = void_fraction(np.array([[xp, 3.3 * DY, T / 2]]), np.array([R]), NX, NY, DX, DY, T, 0.0)
        if prev is not None:
            assert np.abs(eps - prev).max() <= step_bound
        prev = eps


def test_bilinear_gather_is_exact_for_linear_fields_inside_the_nodes():
    (x0, y0, mx, my), _, _ = node_sets(NX, NY, DX, DY)
    jj, ii = np.mgrid[0:my, 0:mx]
    field = 3.0 + 2.0 * (x0 + ii * DX) - 5.0 * (y0 + jj * DY)
    rng = np.random.default_rng(3)
    for xp, yp in zip(rng.uniform(x0, x0 + (mx - 1) * DX, 50), rng.uniform(y0, y0 + (my - 1) * DY, 50),
                      strict=True):
        i, j, wx, wy = weights(xp, yp, x0, y0, DX, DY, mx, my)
        assert gather(field, i, j, wx, wy) == pytest.approx(3.0 + 2.0 * xp - 5.0 * yp, rel=1e-12)


def test_drag_reaction_on_the_gas_is_exactly_minus_the_drag_on_the_particles():
    x, r, v = cloud()
    p, ux, uy = random_gas()
    eps, _ = void_fraction(x, r, NX, NY, DX, DY, T, 0.3)
    ux_in, gpx, uy_in, gpy = particle_fields(p, ux, uy, DX, DY)
    f = np.zeros_like(x)
    particle_gas_forces(x, v, r, eps, ux_in, 0 * gpx, uy_in, 0 * gpy, DX, DY, RHO, MU, 0, f)
    k = drag_state(x, v, r, eps, ux_in, gpx, uy_in, gpy, DX, DY, RHO, MU, 0)[:, 0]
    kx, kvx, ky, kvy = gas_coefficients(x, v, k, NX, NY, DX, DY, T)
    vol = DX * DY * T
    gas = np.array([-(kx * ux - kvx).sum() * vol, -(ky * uy - kvy).sum() * vol])
    scale = np.abs(f[:, :2]).sum()
    assert np.abs(gas + f[:, :2].sum(axis=0)).max() <= 1e-12 * scale


def test_pressure_gradient_force_is_minus_volume_times_gradient():
    # a linear pressure p = a x + b y is resolved exactly by the face differences: F_p = -V_p (a, b)
    x, r, v = cloud(40)
    cx = (np.arange(NX) + 0.5) * DX
    cy = (np.arange(NY) + 0.5) * DY
    p = 50.0 * cx[None, :] - 900.0 * cy[:, None]
    zero_u = (np.zeros((NY, NX + 1)), np.zeros((NY + 1, NX)))
    ux_in, gpx, uy_in, gpy = particle_fields(p, *zero_u, DX, DY)
    f = np.zeros_like(x)
    v0 = np.zeros_like(v)  # no slip: no drag
    particle_gas_forces(x, v0, r, np.ones((NY, NX)), ux_in, gpx, uy_in, gpy, DX, DY, RHO, MU, 0, f)
    assert f[:, 0] == pytest.approx(np.full(len(x), -VP * 50.0), rel=1e-10)
    assert f[:, 1] == pytest.approx(np.full(len(x), VP * 900.0), rel=1e-10)
