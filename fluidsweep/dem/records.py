"""The named records the compiled step takes: parameters of each effect and the particle arrays.

numba passes a NamedTuple as a tuple (its fields unpacked into registers and arguments), so a
record costs what its fields passed one by one cost. Each record has an OFF value, None: an effect
the scene does not call for is passed as None, which numba types as `none` and prunes at compile
time (`if bridge is not None:`), so a dry step is compiled without the bridge kernel and a step
without gas without the drag (DESIGN.md principle 1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ContactParams(NamedTuple):
    """The contact laws' constants (PHYSICS.md 2-4): E*, G*, the damping constants c_n and c_t of
    eta = c sqrt(m* k), the friction coefficient mu and the rolling friction coefficient mu_r
    (`physics.contact.rolling_torque`; 0: no rolling resistance)."""

    e_star: float
    g_star: float
    c_n: float
    c_t: float
    mu: float
    mu_r: float


class BridgeParams(NamedTuple):
    """The liquid bridge's constants (PHYSICS.md 5): gamma, mu_l, S_o, h_c / R (eq 2-17), the
    Mikami fit's A, B, C (eq 2-16) and the factor on the lubrication while the particles overlap."""

    surface_tension: float
    viscosity: float
    min_separation: float
    rupture_factor: float
    fit_a: float
    fit_b: float
    fit_c: float
    contact_lubrication: float


class Film(NamedTuple):
    """The conserved liquid (liquid.conserve, PHYSICS.md 5 and README "Conserved liquid"): each
    particle's free liquid volume (m^3; on a slab the owned particles', then the ghosts', which
    the step's refresh keeps current) and the step's draws and returns, summed per particle in
    pair order and added to the owned particles' liquid after the pair and wall loops, so that
    every bridge forming in a step draws on the liquid the particles had at its start; the liquid
    that settle created to keep an overdrawn particle's at 0, per owned particle
    (`forces.settle_film`). Its constants: the contact angle and the largest bridge volume over
    R^3 (liquid.bridge_volume)."""

    liquid: np.ndarray  # (n,)
    change: np.ndarray  # (n,) zero between steps
    deficit: np.ndarray  # (n_own,) m^3, summed over the run (DemState.liquid_deficit)
    contact_angle: float
    max_volume: float


class WallBridges(NamedTuple):
    """The bridges between the particles and the walls (liquid.wall_bridges): per owned particle
    and wall (row 6 i + k, as the wall springs) the flag, the volume V, the rupture distance h_c,
    the fit's A, B, C and Fhat(0) at V / (2 R)^3 (`physics.bridges.wall_bridge_radius`); the
    bridges formed and ruptured (counted in place); Vhat of a bridge (liquid.bridge_volume: with
    a conserved liquid the largest) and the contact angle."""

    state: np.ndarray  # (6 n_own, 7)
    counts: np.ndarray  # (2,) formed, ruptured
    bridge_volume: float
    contact_angle: float


class GasCoupling(NamedTuple):
    """What the drag state of a particle is computed with (eq 2-20): the cell sizes, the gas's
    density and viscosity and the drag law's index in `physics.drag.DRAG_LAWS`."""

    dx: float
    dy: float
    density: float
    viscosity: float
    law: int


class Particles(NamedTuple):
    """The per-particle arrays of the step, in local order. On a slab (parallel/) x, v, w, f, tq,
    radius, mass and ids include the ghosts after the owned particles; the others are owned only."""

    x: np.ndarray  # (n, 3) positions
    v: np.ndarray  # (n, 3) velocities
    w: np.ndarray  # (n, 3) angular velocities
    f: np.ndarray  # (n, 3) forces
    tq: np.ndarray  # (n, 3) torques
    radius: np.ndarray  # (n,)
    mass: np.ndarray  # (n,)
    ids: np.ndarray  # (n,) global ids
    inv_mass: np.ndarray  # (n_own,)
    inv_inertia: np.ndarray  # (n_own,)
    wall_hist: np.ndarray  # (6 n_own, 3) wall springs, row 6 i + k
    x_build: np.ndarray  # (n_own, 3) positions at the last list build


class Lists(NamedTuple):
    """The Verlet lists and their history: pairs (p, 2), hist (p, 3 or 4), wall_list (c, 2)."""

    pairs: np.ndarray
    hist: np.ndarray
    wall_list: np.ndarray


class Box(NamedTuple):
    """The box: corners lo and hi, gravity (3,) and which of the six walls take part (bool (6,))."""

    lo: np.ndarray
    hi: np.ndarray
    gravity: np.ndarray
    walls: np.ndarray


class Stepping(NamedTuple):
    """The step's constants: dt; the list's skin and reach (skin, plus h_c when wet); the neighbour
    search (`neighbors.SEARCHES` index); ids below n_ids; the overlap ratio that stops a run; the
    wall list's reach (skin, plus the wall bridges' largest h_c where they are on)."""

    dt: float
    skin: float
    reach: float
    search: int
    n_ids: int
    overlap_limit: float
    wall_reach: float


for _record in (ContactParams, BridgeParams, Film, WallBridges, GasCoupling, Particles):
    _record.OFF = None  # the effect (or, for Particles, the DEM) is not in the scene
