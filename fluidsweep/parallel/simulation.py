"""One simulation on K MPI ranks: slabs of particles with ghosts, the same steps as a serial run.

`ParallelSimulation` is a `Stepper` (engine.simulation) composed of the serial stepper's `Setup`
and `schedule`, this rank's `ghosts.SlabParticles` and the gas on slabs of cell rows
(`gas_phase.SlabGasPhase`). The exchanges happen at fixed points of the velocity-Verlet step
(dem/integrate):

1. half kick and drift of the owned particles;
2. one reduction: the largest displacement since the list build, and any failure;
3. either a rebuild (displacement over skin / 2 anywhere), in which particles migrate to the slab
   they are in now with all their state and their pair history, the faces may move (rebalance),
   the ghost lists are rebuilt and the pair list is searched again; or the forward exchange: the
   owners' x, v, w written into their ghosts;
4. forces; a pair of an owned particle and a ghost is computed on both ranks, each keeping the
   force on its own particle (so no reverse exchange of forces is needed);
5. half kick of the owned particles; one reduction of the worst overlap.

The pair list is sorted by global pair key, so every particle's force is summed in the same order
as on one rank: a run on K ranks repeats the serial run bit for bit (tests/mpi/test_parallel.py).
The gas's cell rows are split over the ranks too (`gas_phase`, `gas_slabs`), with the serial
numbers.
"""

from __future__ import annotations

import numpy as np

from fluidsweep.dem import forces, integrate
from fluidsweep.dem.state import DemState
from fluidsweep.engine.simulation import (
    OVERLAP_LIMIT,
    Counts,
    RunFailed,
    attach_setup,
    failure_message,
    schedule,
)
from fluidsweep.parallel.gas_phase import SlabGasPhase
from fluidsweep.parallel.ghosts import OWNED_FIELDS, SlabParticles
from fluidsweep.parallel.slabs import decompose
from fluidsweep.scene import SCHEMA

DEFAULTS = {key: spec[1] for key, spec in SCHEMA["parallel"].items()}  # [parallel] is optional


class ParallelSimulation:
    """The `Stepper` of a simulation whose particles are split over the ranks of `comm` (more
    than one). Every rank passes the whole initial (or checkpointed) state."""

    def __init__(self, scene, state: DemState | None, gas_state, comm):
        self.comm = comm
        self.root = comm.root
        self.ranks = comm.size
        # the state is the same on every rank
        setup = attach_setup(self, scene, state, gas_state, lambda s, dt: SlabGasPhase(s, dt, comm))
        state = self.state
        self.hi = setup.box.hi
        self._local_counts = np.zeros(3)  # contacts (latest), bridges formed, ruptured here
        self._forces = {}  # compute_forces' machine code by (wet, gas on)
        options = {**DEFAULTS, **(scene.get("parallel") or {})}
        r_max = float(state.radius.max()) if state.n else scene["particles"]["radius"]
        ghost_range = 2.0 * r_max + setup.stepping.reach
        work = 1.0 + 0.5 * np.bincount(state.pairs.ravel(), minlength=state.n)
        slabs = decompose(state.x, work, self.hi, comm.size, ghost_range, options["slab_axis"],
                          options["balance"])
        mine = slabs.owner(state.x[:, slabs.axis]) == comm.rank
        self.slab = SlabParticles(state, mine, slabs, ghost_range, comm, setup.box, setup.stepping,
                                  setup.hist_width, options)
        if state.step == 0:
            self._prime()
        for bridge, drag in setup.variants(state.step, self.slab.loc["gas_drag"]):
            self._compute_forces(bridge, drag)
        schedule(self, 0)  # what is due now, as on one rank
        self.sync()

    def _prime(self) -> None:
        sl = self.slab
        worst, _, contacts, formed, _ = integrate.compute_forces(
            sl.particles, sl.lists, self.setup.box, self.setup.contact, self.bridge, None, self.dt, sl.n_own)
        self._local_counts[:] = contacts, formed, 0
        self.max_overlap = max(self.max_overlap, worst)

    # -- the Stage of `schedule` ---------------------------------------------------------------

    def advance(self, nsteps: int) -> None:
        """Advance by nsteps DEM steps on every rank (`schedule`); raise RunFailed on every rank if
        the state becomes unphysical on any."""
        schedule(self, nsteps)

    def add_liquid(self) -> None:
        """liquid.added_at = "gas": the wet kernel and the bridges of `Simulation.add_liquid`."""
        sl = self.slab
        self.bridge = self.setup.bridge
        a = sl.all
        self._local_counts[1] += forces.form_bridges(a["x"], a["radius"], sl.pairs, sl.hist,
                                                     self.liquid.min_separation, sl.n_own)

    def gas_start(self) -> None:
        self.slab.loc["gas_drag"] = self.gas.start_slabs(*self.slab.owned())

    def gas_step(self) -> None:
        sl = self.slab
        sl.loc["gas_drag"] = self.gas.step_slabs(*sl.owned(), sl.loc["gas_drag"][:, 0])

    def dem_steps(self, nsteps: int) -> None:
        s, comm, sl, setup = self.state, self.comm, self.slab, self.setup
        box, contact, bridge = setup.box, setup.contact, self.bridge
        active = self.gas is not None and self.gas.active
        compute_forces = self._compute_forces(bridge, sl.loc["gas_drag"] if active else None)
        half = 0.5 * self.dt
        trigger = (0.5 * setup.stepping.skin) ** 2
        for _ in range(nsteps):
            x, v, w, f, tq = sl.owned_views
            bad, moved2 = integrate.kick_drift(x, v, w, f, tq, sl.inv_mass, sl.inv_inertia, half, self.dt,
                                               box.lo, box.hi, sl.loc["x_build"])
            s.step += 1
            s.time = s.step * self.dt
            moved2, failed = comm.max_(np.array([moved2, float(bad >= 0)]))
            if failed:
                self._fail_collectively(bad, 0.0)
            if moved2 > trigger:
                sl.build()
                self.rebuilds += 1
                x, v, w, f, tq = sl.owned_views
            else:
                sl.refresh()
            worst, who, contacts, formed, ruptured = compute_forces(
                sl.particles, sl.lists, box, contact, bridge, sl.loc["gas_drag"] if active else None, self.dt,
                sl.n_own)
            integrate.kick(v, w, f, tq, sl.inv_mass, sl.inv_inertia, half)
            self._local_counts[0] = contacts
            self._local_counts[1] += formed
            self._local_counts[2] += ruptured
            self.max_overlap = max(self.max_overlap, worst)
            if comm.max_(np.array([worst]))[0] > OVERLAP_LIMIT:
                self._fail_collectively(who if worst > OVERLAP_LIMIT else -1, worst, overlap=True)

    def _compute_forces(self, bridge, drag):
        """`integrate.compute_forces`' machine code for this bridge record and drag state (OFF or
        not), compiled once: the types of the slab's arrays never change."""
        key = (bridge is not None, drag is not None)
        if key not in self._forces:
            sl, setup = self.slab, self.setup
            args = (sl.particles, sl.lists, setup.box, setup.contact, bridge, drag, self.dt, sl.n_own)
            self._forces[key] = integrate.entry_point(integrate.compute_forces, *args)
        return self._forces[key]

    def _fail_collectively(self, bad: int, worst: float, overlap: bool = False) -> None:
        """Every rank raises the same RunFailed, naming the lowest-id particle that failed."""
        a = self.slab.all
        report = None
        if bad >= 0:
            status = integrate.OVERLAP if overlap else (
                integrate.NOT_FINITE if not np.isfinite(a["x"][bad]).all() else integrate.LEFT_BOX)
            report = (int(a["ids"][bad]), status, a["x"][bad].tolist(), worst)
        reports = sorted(r for r in self.comm.allgather(report) if r is not None)
        pid, status, position, worst = reports[0]
        worst = max(r[3] for r in reports)
        self.max_overlap = max(self.max_overlap, worst)
        raise RunFailed(failure_message(self.setup, self.state, status, pid, position, worst))

    # -- the rest of the Stepper ---------------------------------------------------------------

    def decomposition(self) -> dict:
        sl = self.slab
        return {"slab_axis": "xy"[sl.slabs.axis], "slab_bounds_m": sl.slabs.bounds.tolist(),
                "slab_rebalances": sl.rebalances}

    def counts(self) -> Counts:
        """The counters as of the last `sync` (summed over the ranks); rebuilds are the same on all."""
        return Counts(self.contacts, self.max_overlap, self.rebuilds, self.bridges_formed,
                      self.bridges_ruptured)

    def colour_by_side(self) -> None:
        sl = self.slab
        sl.loc["color"][:] = (sl.all["x"][:sl.n_own, 0] >= 0.5 * self.hi[0]).astype(np.int8)

    def sync(self) -> None:
        """Gather the whole state, in id order with the pair list of a serial run, on rank 0; sum
        the counters and take the worst overlap over the ranks (on every rank)."""
        parts = self.comm.gather(self.slab.part())
        counts = self.comm.sum_(self._local_counts)
        self.contacts = int(counts[0])
        self.bridges_formed, self.bridges_ruptured = int(counts[1]), int(counts[2])
        self.max_overlap = float(self.comm.max_(np.array([self.max_overlap]))[0])
        if not self.root:
            return
        s, n_ids = self.state, self.setup.stepping.n_ids
        arrays = {name: np.concatenate([p[0][name] for p in parts]) for name in OWNED_FIELDS}
        order = np.argsort(arrays["ids"], kind="stable")
        for name, value in arrays.items():
            setattr(s, name, np.ascontiguousarray(value[order]))
        keys = np.concatenate([p[1] for p in parts])
        hist = np.concatenate([p[2] for p in parts])
        by_key = np.argsort(keys, kind="stable")
        keys, hist = keys[by_key], hist[by_key]
        s.pairs = np.stack((np.searchsorted(s.ids, keys // n_ids),
                            np.searchsorted(s.ids, keys % n_ids)), axis=1).astype(np.int32)
        s.hist = np.ascontiguousarray(hist)
