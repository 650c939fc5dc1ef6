"""Void fraction, the gas forces on particles and their reaction on the gas (PHYSICS.md 6).

Grid: nx x ny cells of dx x dy and depth T (the box's thickness); fields as in `fluidsweep.gas`:
eps and p at centres (ny, nx), u_x on x faces (ny, nx + 1), u_y on y faces (ny + 1, nx). Particles
couple to the centres (eps) and to all faces (u, grad p) through the bilinear weights of
`fluidsweep.coupling.mapping`: on a boundary face they see its fixed velocity and the pressure
gradient of the face next to it, and their reaction there goes to the boundary (the solver leaves
boundary entries out), so that the first interior face takes the drag of its own control volume
only.

After each gas step (`drag_state`) each particle gets K from the drag law at its interpolated eps and
slip (eq 2-20), and the gas velocity u and pressure gradient grad p at its position; every DEM step
until the next gas step (`frozen_gas_forces`) it feels F = K (u - v) - V_p grad p at its current
velocity v (grad p: the force that goes with the eps grad p form of eq 2-28, "model A"). Per gas step
(`gas_coefficients`): the semi-implicit reaction on the gas, -K_f (u_f - vbar_f) on face f with
K_f = sum_i w_if K_i / (dx dy T) and K_f vbar_f = sum_i w_if K_i v_i / (dx dy T), whose total over
all faces is exactly minus the total drag on the particles at the same velocities.
"""

import math

import numpy as np
from numba import njit

from fluidsweep.coupling.mapping import _axis, gather, node_sets, scatter, weights
from fluidsweep.physics.drag import particle_drag_coefficient


@njit(cache=True)
def void_fraction(x, radius, nx, ny, dx, dy, depth, floor):
    """eps = 1 - sum_i w_i V_i / (dx dy T) at the cell centres, clipped below at `floor`.

    Returns (eps (ny, nx), number of cells clipped)."""
    solid = np.zeros((ny, nx))
    (x0, y0, mx, my), _, _ = node_sets(nx, ny, dx, dy)
    for p in range(x.shape[0]):
        i, j, wx, wy = weights(x[p, 0], x[p, 1], x0, y0, dx, dy, mx, my)
        scatter(solid, i, j, wx, wy, 4.0 / 3.0 * math.pi * radius[p] ** 3)
    eps = np.empty((ny, nx))
    cell = dx * dy * depth
    hits = 0
    for j in range(ny):
        for i in range(nx):
            e = 1.0 - solid[j, i] / cell
            if e < floor:
                e = floor
                hits += 1
            eps[j, i] = e
    return eps, hits


@njit(cache=True)
def particle_fields(p, ux, uy, dx, dy):
    """The fields particles sample, on all faces: u_x and dp/dx on the x faces (ny, nx+1), u_y and
    dp/dy on the y faces (ny+1, nx); boundary faces carry their boundary velocity and the pressure
    gradient of the adjacent interior face."""
    ny, nx = p.shape
    gpx = np.empty((ny, nx + 1))
    for j in range(ny):
        for i in range(1, nx):
            gpx[j, i] = (p[j, i] - p[j, i - 1]) / dx
        gpx[j, 0] = gpx[j, 1]
        gpx[j, nx] = gpx[j, nx - 1]
    gpy = np.empty((ny + 1, nx))
    for j in range(1, ny):
        for i in range(nx):
            gpy[j, i] = (p[j, i] - p[j - 1, i]) / dy
    gpy[0] = gpy[1]
    gpy[ny] = gpy[ny - 1]
    return np.ascontiguousarray(ux), gpx, np.ascontiguousarray(uy), gpy


@njit(cache=True, inline="always")
def sample(xp, yp, eps, ux_in, gpx, uy_in, gpy, dx, dy):
    """(eps, u_x, dp/dx, u_y, dp/dy) at the point (xp, yp): bilinear on each field's node set.

    The three node sets (`mapping.node_sets`) share their axes: the x faces have the centres' y
    axis and the y faces the centres' x axis, so four axis lookups serve all five fields."""
    ny, nx = eps.shape
    ic, wxc = _axis(xp, 0.5 * dx, dx, nx)  # centre columns
    jc, wyc = _axis(yp, 0.5 * dy, dy, ny)  # centre rows
    i_f, wxf = _axis(xp, 0.0, dx, nx + 1)  # x-face columns
    j_f, wyf = _axis(yp, 0.0, dy, ny + 1)  # y-face rows
    return (gather(eps, ic, jc, wxc, wyc), gather(ux_in, i_f, jc, wxf, wyc), gather(gpx, i_f, jc, wxf, wyc),
            gather(uy_in, ic, j_f, wxc, wyf), gather(gpy, ic, j_f, wxc, wyf))


@njit(cache=True)
def drag_state(x, v, radius, eps, ux_in, gpx, uy_in, gpy, dx, dy, rho_g, mu_g, law):
    """Per particle (K, u_x, dp/dx, u_y, dp/dy): the drag coefficient K of eq 2-20 at its
    interpolated eps and slip now, and the gas velocity and pressure gradient at its position, from
    the fields of the last gas step (see `particle_fields`). The gas has no velocity along z, so the
    slip there is -v_z. Taken right after each gas step, it is what `frozen_gas_forces` applies until
    the next one; its K is also what the gas's reaction is deposited with (Newton's third law)."""
    n = x.shape[0]
    out = np.empty((n, 5))
    for p in range(n):
        e, u, dpx, w, dpy = sample(x[p, 0], x[p, 1], eps, ux_in, gpx, uy_in, gpy, dx, dy)
        sx = u - v[p, 0]
        sy = w - v[p, 1]
        slip = math.sqrt(sx * sx + sy * sy + v[p, 2] * v[p, 2])
        out[p, 0] = particle_drag_coefficient(e, slip, radius[p], rho_g, mu_g, law)
        out[p, 1] = u
        out[p, 2] = dpx
        out[p, 3] = w
        out[p, 4] = dpy
    return out


@njit(cache=True)
def frozen_gas_forces(v, radius, drag, f):
    """Add the drag K (u - v) at the particle's current velocity and the pressure-gradient force
    -V_p grad p to f (eq 2-20, PHYSICS.md 6), with K, u and grad p of `drag_state` (the last gas
    step): between gas steps the gas is frozen, and so is where and how strongly it grips a
    particle, which moves a few hundredths of a cell in a gas step at the auto coupling interval."""
    if drag.shape[0] != v.shape[0]:
        raise ValueError("the drag state does not match the particles")
    for p in range(v.shape[0]):
        k = drag[p, 0]
        vol = 4.0 / 3.0 * math.pi * radius[p] ** 3
        f[p, 0] += k * (drag[p, 1] - v[p, 0]) - vol * drag[p, 2]
        f[p, 1] += k * (drag[p, 3] - v[p, 1]) - vol * drag[p, 4]
        f[p, 2] -= k * v[p, 2]


def particle_gas_forces(x, v, radius, eps, ux_in, gpx, uy_in, gpy, dx, dy, rho_g, mu_g, law, f):
    """Add the gas forces on particles at (x, v) from the fields to f: `frozen_gas_forces` of the
    `drag_state` taken here and now."""
    frozen_gas_forces(v, radius, drag_state(x, v, radius, eps, ux_in, gpx, uy_in, gpy, dx, dy, rho_g, mu_g,
                                            law), f)


@njit(cache=True)
def gas_coefficients(x, v, k, nx, ny, dx, dy, depth):
    """The semi-implicit drag on the gas per unit volume: (K_x, KV_x) on the x faces (ny, nx + 1) and
    (K_y, KV_y) on the y faces (ny + 1, nx); the gas momentum source on interior face f is
    -(K_f u_f - KV_f), the boundary faces' entries are the boundaries' share (the solver ignores them)."""
    kx = np.zeros((ny, nx + 1))
    kvx = np.zeros((ny, nx + 1))
    ky = np.zeros((ny + 1, nx))
    kvy = np.zeros((ny + 1, nx))
    _, (fx0, fy0, fnx, fny), (gx0, gy0, gnx, gny) = node_sets(nx, ny, dx, dy)
    inv = 1.0 / (dx * dy * depth)
    for p in range(x.shape[0]):
        kp = k[p] * inv
        i, j, wx, wy = weights(x[p, 0], x[p, 1], fx0, fy0, dx, dy, fnx, fny)
        scatter(kx, i, j, wx, wy, kp)
        scatter(kvx, i, j, wx, wy, kp * v[p, 0])
        i, j, wx, wy = weights(x[p, 0], x[p, 1], gx0, gy0, dx, dy, gnx, gny)
        scatter(ky, i, j, wx, wy, kp)
        scatter(kvy, i, j, wx, wy, kp * v[p, 1])
    return kx, kvx, ky, kvy
