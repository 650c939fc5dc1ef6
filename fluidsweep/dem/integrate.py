"""Velocity-Verlet time stepping of the DEM (PHYSICS.md 8), with Verlet-list maintenance.

One step: half kick (v += dt/2 F/m, w += dt/2 T/I), drift (x += dt v), rebuild the pair list if a
particle has moved more than half the skin since the last build, forces at the new positions, half
kick. Forces use the half-step velocities (as LAMMPS/LIGGGHTS nve/sphere do).
"""

import numpy as np
from numba import njit

from fluidsweep.coupling.exchange import frozen_gas_forces
from fluidsweep.dem.forces import pair_forces, pair_forces_wet, wall_candidates, wall_forces
from fluidsweep.dem.neighbors import build_pairs, carry_history

# Run status codes returned by `advance`.
OK, NOT_FINITE, OVERLAP, LEFT_BOX = 0, 1, 2, 3


@njit(cache=True)
def kick(v, w, f, tq, inv_mass, inv_inertia, half_dt):
    for i in range(v.shape[0]):
        a = half_dt * inv_mass[i]
        b = half_dt * inv_inertia[i]
        for k in range(3):
            v[i, k] += a * f[i, k]
            w[i, k] += b * tq[i, k]


@njit(cache=True)
def kick_drift(x, v, w, f, tq, inv_mass, inv_inertia, half_dt, dt, lo, hi, x_build):
    """Half kick then drift, in one pass: v += dt/2 F/m, w += dt/2 T/I, x += dt v.

    Returns (the first particle whose centre left the box or is not finite, else -1; the largest
    squared displacement since the last list build).
    """
    bad = -1
    worst = 0.0
    for i in range(x.shape[0]):
        a = half_dt * inv_mass[i]
        b = half_dt * inv_inertia[i]
        d2 = 0.0
        for k in range(3):
            v[i, k] += a * f[i, k]
            w[i, k] += b * tq[i, k]
            x[i, k] += dt * v[i, k]
            d = x[i, k] - x_build[i, k]
            d2 += d * d
        if d2 > worst:
            worst = d2
        for k in range(3):
            if not (lo[k] <= x[i, k] <= hi[k]) and bad < 0:
                bad = i
    return bad, worst


@njit(cache=True)
def compute_forces(x, v, w, f, tq, radius, mass, wall_hist, pairs, hist, wall_list, lo, hi, gravity, cp, bp,
                   gas, gp, dt, n_own):
    """Gravity plus contact forces, bridge forces when bp (the bridge parameters) is not empty, and
    the gas's drag and pressure-gradient forces when gp (dx, dy, rho_g, mu_g, drag law) is not empty,
    from `gas`, the owned particles' drag state of the last gas step (`exchange.drag_state`).
    Particles from n_own on are ghosts (copies of another rank's): they take part in pairs, but no
    wall or gas force is computed for them.

    Returns (worst overlap ratio, its particle, contacts, bridges formed, bridges ruptured)."""
    for i in range(x.shape[0]):
        for k in range(3):
            f[i, k] = mass[i] * gravity[k]
            tq[i, k] = 0.0
    formed = ruptured = 0
    if bp.shape[0]:
        worst_p, who_p, n_p, formed, ruptured = pair_forces_wet(
            x, v, w, radius, mass, pairs, hist, f, tq, cp, bp, dt, n_own)
    else:
        worst_p, who_p, n_p = pair_forces(x, v, w, radius, mass, pairs, hist, f, tq, cp, dt, n_own)
    worst_w, who_w, n_w = wall_forces(x, v, w, radius, mass, wall_hist, wall_list, lo, hi, f, tq, cp, dt)
    if gp.shape[0]:
        frozen_gas_forces(v[:n_own], radius[:n_own], gas[:n_own], f[:n_own])
    if worst_w > worst_p:
        worst_p, who_p = worst_w, who_w
    return worst_p, who_p, n_p + n_w, formed, ruptured


@njit(cache=True)
def advance(
    x,
    v,
    w,
    f,
    tq,
    radius,
    mass,
    inv_mass,
    inv_inertia,
    ids,
    n_ids,
    wall_hist,
    pairs,
    hist,
    wall_list,
    x_build,
    walls,
    lo,
    hi,
    gravity,
    cp,
    bp,
    gas,
    gp,
    dt,
    skin,
    reach,
    code,
    nsteps,
    overlap_limit,
):
    """Run up to nsteps velocity-Verlet steps; stops early at the first failure.

    The pair list holds the pairs closer than R_a + R_b + reach (reach = skin, plus the rupture
    distance in a wet scene) and is rebuilt when a particle has moved more than skin / 2.
    Returns (pairs, hist, wall_list, steps done, rebuilds, worst overlap ratio, contacts, bridges
    formed, bridges ruptured, status, particle).
    """
    half = 0.5 * dt
    trigger = (0.5 * skin) ** 2
    rebuilds = 0
    worst_run = 0.0
    contacts = formed = ruptured = 0
    for step in range(nsteps):
        bad, moved2 = kick_drift(x, v, w, f, tq, inv_mass, inv_inertia, half, dt, lo, hi, x_build)
        if bad >= 0:
            status = NOT_FINITE if not np.isfinite(x[bad]).all() else LEFT_BOX
            return (pairs, hist, wall_list, step + 1, rebuilds, worst_run, contacts, formed, ruptured,
                    status, bad)
        if moved2 > trigger:
            new_pairs = build_pairs(code, x, radius, ids, n_ids, reach, lo, hi, x.shape[0])
            hist = carry_history(pairs, hist, new_pairs, ids, n_ids)
            pairs = new_pairs
            wall_list = wall_candidates(x, radius, walls, lo, hi, skin)
            x_build[:] = x
            rebuilds += 1
        worst, who, contacts, new, broken = compute_forces(
            x, v, w, f, tq, radius, mass, wall_hist, pairs, hist, wall_list, lo, hi, gravity, cp, bp, gas, gp,
            dt, x.shape[0])
        formed += new
        ruptured += broken
        kick(v, w, f, tq, inv_mass, inv_inertia, half)
        if worst > worst_run:
            worst_run = worst
        if worst > overlap_limit:
            return (pairs, hist, wall_list, step + 1, rebuilds, worst_run, contacts, formed, ruptured,
                    OVERLAP, who)
    return (pairs, hist, wall_list, nsteps, rebuilds, worst_run, contacts, formed, ruptured, OK, -1)


@njit(cache=True)
def kinetic_energy(v, w, mass, inertia):
    """Translational plus rotational kinetic energy, J."""
    e = 0.0
    for i in range(v.shape[0]):
        e += 0.5 * mass[i] * (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
        e += 0.5 * inertia[i] * (w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2)
    return e
