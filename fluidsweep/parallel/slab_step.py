"""The K-rank velocity-Verlet loop, compiled whole with its exchanges (MPI called from numba).

`slab_steps` runs one rank's share of up to n DEM steps (dem/integrate's step: half kick and
drift, forces, half kick) between list builds, with the per-step exchanges inside the compiled
loop (`native`): the forward ghost refresh (x, v, w of the ghosts, one MPI_Sendrecv with each
neighbour, `exchange`) and one MPI_Allreduce(MAX) of three numbers. Python is entered only for a
list build (migration and the new ghost lists), an output or a gas step.

One reduction a step instead of two: in the pass of the step's last half kick each rank computes
what the next step's drift will give (the same operations in the same order, so the same bits:
`look_ahead`), and the step's reduction carries the worst overlap of this step with the
largest displacement since the list build and the box check of the next drift. Every rank then
knows, before it drifts, whether that drift will call for a list build or fail. On entry (after a
gas step or an output) one extra reduction agrees on the first drift.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from fluidsweep.dem.integrate import LEFT_BOX, OK, OVERLAP, compute_forces, kick_drift
from fluidsweep.parallel.native import allreduce_max, sendrecv

BUILD = 4  # status: the drift just done needs a list build before the forces
MPI_FAILED = 5  # status: an MPI call returned an error code


class Halo(NamedTuple):
    """What the compiled loop needs to talk to its neighbours (rebuilt at each list build)."""

    mpi: np.ndarray  # native.load's handles
    left: int  # neighbour ranks (MPI_PROC_NULL at the ends)
    right: int
    even: bool  # this rank's number is even: it exchanges with the right neighbour first
    n_own: int  # owned particles are rows [0, n_own); ghosts from the left follow, then the right's
    n_from_left: int
    send_left: np.ndarray  # owned rows that are ghosts on the left neighbour
    send_right: np.ndarray
    to_left: np.ndarray  # (len(send_left), 9) packed x, v, w (10: and the conserved liquid)
    to_right: np.ndarray
    from_left: np.ndarray  # (n_from_left, 9)
    from_right: np.ndarray
    checks: np.ndarray  # (3,) this rank's: worst overlap, displacement^2 of the next drift, box
    agreed: np.ndarray  # (3,) their maximum over the ranks


@njit(cache=True)
def look_ahead(v, w, f, tq, inv_mass, inv_inertia, half_dt, dt, x, x_build, lo, hi, kick):
    """What the next step's `kick_drift` will give with the same forces, computed with its
    operations in its order (so with its bits): (the largest squared displacement since the list
    build, 1.0 if a centre will leave the box or not be finite, else 0.0). With `kick`, the step's
    last half kick (`integrate.kick`, the same operations) is done first, in the same pass."""
    worst = 0.0
    out = 0.0
    for i in range(v.shape[0]):
        a = half_dt * inv_mass[i]
        b = half_dt * inv_inertia[i]
        d2 = 0.0
        for k in range(3):
            vk = v[i, k]
            if kick:
                vk = vk + a * f[i, k]
                v[i, k] = vk
                w[i, k] += b * tq[i, k]
            xk = x[i, k] + dt * (vk + a * f[i, k])
            d = xk - x_build[i, k]
            d2 += d * d
            if not (lo[k] <= xk <= hi[k]):
                out = 1.0
        if d2 > worst:
            worst = d2
    return worst, out


@njit(cache=True)
def refresh(halo, x, v, w, film):
    """The forward exchange: the owners' x, v, w into their ghosts on both neighbours, and with a
    conserved liquid (`film` not None) their liquid as the last step left it, which the bridges
    forming in this step draw on (the buffers then have a tenth column)."""
    _pack(x, v, w, film, halo.send_left, halo.to_left)
    _pack(x, v, w, film, halo.send_right, halo.to_right)
    err = exchange(halo)
    _unpack(halo.from_left, halo.n_own, x, v, w, film)
    _unpack(halo.from_right, halo.n_own + halo.n_from_left, x, v, w, film)
    return err


@njit(cache=True)
def exchange(halo):
    """The refresh's messages: the packed rows to both neighbours and theirs back, one MPI_Sendrecv
    with each, the pairs of ranks (0, 1), (2, 3), ... first, then (1, 2), (3, 4), ...: one message
    latency on two ranks, two on more (a send right then a send left on every rank took two)."""
    if halo.even:  # pairwise, even ranks with the right first, so both directions travel at once
        err = sendrecv(halo.mpi, halo.to_right, halo.right, halo.from_right, halo.right)
        return err | sendrecv(halo.mpi, halo.to_left, halo.left, halo.from_left, halo.left)
    err = sendrecv(halo.mpi, halo.to_left, halo.left, halo.from_left, halo.left)
    return err | sendrecv(halo.mpi, halo.to_right, halo.right, halo.from_right, halo.right)


@njit(cache=True)
def slab_steps(p, lists, box, stepping, contact, bridge, drag, film, walls, halo, nsteps, after_build):
    """Up to nsteps DEM steps of this rank's particles `p` (owned rows first, then ghosts), every
    rank together; `after_build`: the last step's drift is done and its list built, its forces
    and last half kick are still to come (they come first, and it is not counted again).

    Returns (steps drifted, status, the failing owned row or -1, worst overlap ratio here,
    contacts, bridges formed, bridges ruptured, ghost refreshes, reductions); status OK (nsteps
    done), BUILD (the last drift needs a list build), LEFT_BOX (a centre left the box or is not
    finite on some rank), OVERLAP (an overlap above the limit on some rank) or MPI_FAILED."""
    x, v, w, f, tq = p.x, p.v, p.w, p.f, p.tq
    no = halo.n_own
    xo, vo, wo, fo, tqo = x[:no], v[:no], w[:no], f[:no], tq[:no]
    inv_mass, inv_inertia, x_build = p.inv_mass, p.inv_inertia, p.x_build
    lo, hi, dt = box.lo, box.hi, stepping.dt
    half = 0.5 * dt
    trigger = (0.5 * stepping.skin) ** 2
    checks, agreed = halo.checks, halo.agreed
    worst_run = 0.0
    contacts = formed = ruptured = refreshes = reductions = 0
    steps = 0
    pending = after_build
    if not pending:
        if nsteps == 0:
            return 0, OK, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
        checks[0] = 0.0
        checks[1], checks[2] = look_ahead(vo, wo, fo, tqo, inv_mass, inv_inertia, half, dt, xo, x_build,
                                          lo, hi, False)
        if allreduce_max(halo.mpi, checks, agreed) != 0:
            return steps, MPI_FAILED, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
        reductions += 1
    while True:
        if not pending:
            if steps == nsteps:
                return steps, OK, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
            bad, _ = kick_drift(xo, vo, wo, fo, tqo, inv_mass, inv_inertia, half, dt, lo, hi, x_build)
            steps += 1
            if agreed[2] > 0.0:
                return steps, LEFT_BOX, bad, worst_run, contacts, formed, ruptured, refreshes, reductions
            if agreed[1] > trigger:
                return steps, BUILD, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
            if refresh(halo, x, v, w, film) != 0:
                return steps, MPI_FAILED, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
            refreshes += 1
        pending = False
        worst, who, contacts, new, broken = compute_forces(p, lists, box, contact, bridge, drag, film, walls,
                                                           dt, no)
        formed += new
        ruptured += broken
        checks[0] = worst
        checks[1], checks[2] = look_ahead(vo, wo, fo, tqo, inv_mass, inv_inertia, half, dt, xo, x_build,
                                          lo, hi, True)
        if allreduce_max(halo.mpi, checks, agreed) != 0:
            return steps, MPI_FAILED, -1, worst_run, contacts, formed, ruptured, refreshes, reductions
        reductions += 1
        if worst > worst_run:
            worst_run = worst
        if agreed[0] > stepping.overlap_limit:
            who = who if worst > stepping.overlap_limit else -1
            return steps, OVERLAP, who, worst_run, contacts, formed, ruptured, refreshes, reductions


@njit(cache=True)
def _pack(x, v, w, film, rows, buf):
    """buf[m] = (x, v, w[, liquid]) of particle rows[m]: the ghosts a neighbour is sent each step."""
    for m in range(rows.shape[0]):
        i = rows[m]
        for k in range(3):
            buf[m, k] = x[i, k]
            buf[m, 3 + k] = v[i, k]
            buf[m, 6 + k] = w[i, k]
        if film is not None:
            buf[m, 9] = film.liquid[i]


@njit(cache=True)
def _unpack(buf, start, x, v, w, film):
    """The received ghosts into rows start, start + 1, ... of x, v, w (and the liquid)."""
    for m in range(buf.shape[0]):
        for k in range(3):
            x[start + m, k] = buf[m, k]
            v[start + m, k] = buf[m, 3 + k]
            w[start + m, k] = buf[m, 6 + k]
        if film is not None:
            film.liquid[start + m] = buf[m, 9]
