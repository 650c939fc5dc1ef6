"""Velocity-Verlet time stepping of the DEM (PHYSICS.md 8), with Verlet-list maintenance.

One step: half kick (v += dt/2 F/m, w += dt/2 T/I), drift (x += dt v), rebuild the pair list if a
particle has moved more than half the skin since the last build, forces at the new positions, half
kick. Forces use the half-step velocities (as LAMMPS/LIGGGHTS nve/sphere do).
"""

import numba
import numpy as np
from numba import njit

from fluidsweep.coupling.exchange import frozen_gas_forces
from fluidsweep.dem.forces import pair_forces, pair_forces_wet, settle_film, wall_candidates, wall_forces
from fluidsweep.dem.neighbors import build_pairs, carry_history
from fluidsweep.dem.records import Lists

# Run status codes returned by `advance`.
OK, NOT_FINITE, OVERLAP, LEFT_BOX = 0, 1, 2, 3


def entry_point(kernel, *args):
    """The machine code of a numba kernel for the types of `args`, compiled now if need be.

    Calling it skips numba's typing of the arguments on every call, which for NamedTuples runs in
    Python (some 15 us): for kernels called once a step with arguments of fixed types.
    """
    signature = tuple(numba.typeof(a) for a in args)
    if signature not in kernel.overloads:
        kernel.compile(signature)
    return kernel.overloads[signature].entry_point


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
def compute_forces(p, lists, box, contact, bridge, drag, film, walls, dt, n_own):
    """Gravity plus the contact forces on the particles `p` (a `records.Particles`) of the pairs
    and walls of `lists`; the liquid bridges' forces unless `bridge` is OFF (None); the gas's drag
    and pressure-gradient forces (eq 2-20) from `drag`, the owned particles' drag state of the last
    gas step (`exchange.drag_state`), unless it is OFF (None); with a conserved liquid (`film` a
    `records.Film`, else None) the bridges' liquid drawn and returned, settled into the owned
    particles after the pairs and walls (`forces.settle_film`); the walls' bridges unless `walls`
    (a `records.WallBridges`) is None. The tests are resolved at compile time. Particles from
    n_own on are ghosts (copies of another rank's): they take part in pairs, but no wall or gas
    force is computed for them.

    Returns (worst overlap ratio, its particle, contacts, bridges formed, bridges ruptured)."""
    x, v, w, f, tq, radius, mass = p.x, p.v, p.w, p.f, p.tq, p.radius, p.mass
    gravity = box.gravity
    for i in range(x.shape[0]):
        for k in range(3):
            f[i, k] = mass[i] * gravity[k]
            tq[i, k] = 0.0
    formed = ruptured = 0
    if bridge is not None:
        worst_p, who_p, n_p, formed, ruptured = pair_forces_wet(
            x, v, w, radius, mass, lists.pairs, lists.hist, f, tq, contact, bridge, film, dt, n_own)
    else:
        worst_p, who_p, n_p = pair_forces(x, v, w, radius, mass, lists.pairs, lists.hist, f, tq, contact, dt,
                                          n_own)
    worst_w, who_w, n_w = wall_forces(x, v, w, radius, mass, p.wall_hist, lists.wall_list, box.lo, box.hi, f,
                                      tq, contact, dt, walls, bridge, film)
    if film is not None:
        settle_film(film, n_own)
    if drag is not None:
        frozen_gas_forces(v[:n_own], radius[:n_own], drag[:n_own], f[:n_own])
    if worst_w > worst_p:
        worst_p, who_p = worst_w, who_w
    return worst_p, who_p, n_p + n_w, formed, ruptured


@njit(cache=True)
def advance(p, lists, box, stepping, contact, bridge, drag, film, walls, nsteps):
    """Run up to nsteps velocity-Verlet steps of the particles `p`; stops early at the first failure.

    The pair list holds the pairs closer than R_a + R_b + reach (reach = skin, plus the rupture
    distance in a wet scene) and is rebuilt when a particle has moved more than skin / 2.
    Returns (the lists, steps done, rebuilds, worst overlap ratio, contacts, bridges formed, bridges
    ruptured, status, particle).
    """
    x, v, w, f, tq, radius, ids = p.x, p.v, p.w, p.f, p.tq, p.radius, p.ids
    inv_mass, inv_inertia, x_build = p.inv_mass, p.inv_inertia, p.x_build
    lo, hi, dt, n_ids = box.lo, box.hi, stepping.dt, stepping.n_ids
    half = 0.5 * dt
    trigger = (0.5 * stepping.skin) ** 2
    rebuilds = 0
    worst_run = 0.0
    contacts = formed = ruptured = 0
    for step in range(nsteps):
        bad, moved2 = kick_drift(x, v, w, f, tq, inv_mass, inv_inertia, half, dt, lo, hi, x_build)
        if bad >= 0:
            status = NOT_FINITE if not np.isfinite(x[bad]).all() else LEFT_BOX
            return lists, step + 1, rebuilds, worst_run, contacts, formed, ruptured, status, bad
        if moved2 > trigger:
            pairs = build_pairs(stepping.search, x, radius, ids, n_ids, stepping.reach, lo, hi, x.shape[0])
            hist = carry_history(lists.pairs, lists.hist, pairs, ids, n_ids)
            lists = Lists(pairs, hist, wall_candidates(x, radius, box.walls, lo, hi, stepping.wall_reach))
            x_build[:] = x
            rebuilds += 1
        worst, who, contacts, new, broken = compute_forces(p, lists, box, contact, bridge, drag, film, walls,
                                                           dt, x.shape[0])
        formed += new
        ruptured += broken
        kick(v, w, f, tq, inv_mass, inv_inertia, half)
        if worst > worst_run:
            worst_run = worst
        if worst > stepping.overlap_limit:
            return lists, step + 1, rebuilds, worst_run, contacts, formed, ruptured, OVERLAP, who
    return lists, nsteps, rebuilds, worst_run, contacts, formed, ruptured, OK, -1


@njit(cache=True)
def kinetic_energy(v, w, mass, inertia):
    """Translational plus rotational kinetic energy, J."""
    e = 0.0
    for i in range(v.shape[0]):
        e += 0.5 * mass[i] * (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
        e += 0.5 * inertia[i] * (w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2)
    return e
