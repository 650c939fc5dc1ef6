"""One simulation on K MPI ranks: slabs of particles with ghosts, the same steps as a serial run.

`ParallelSimulation` is a `Stepper` (engine.simulation) composed of the serial stepper's `Setup`
and `schedule`, this rank's `ghosts.SlabParticles` and the gas (`gas_phase`: whole on every rank,
or on slabs of cell rows). The DEM steps between list builds run compiled with their exchanges
(`slab_step.slab_steps`, MPI called from numba); each step:

1. half kick and drift of the owned particles (whether that drift calls for a list build or fails
   is already agreed, by the previous step's reduction);
2. either a rebuild (displacement over skin / 2 anywhere: back in Python), in which particles
   migrate to the slab they are in now with all their state and their pair history, the faces may
   move (rebalance), the ghost lists are rebuilt and the pair list is searched again; or the
   forward exchange: the owners' x, v, w written into their ghosts;
3. forces; a pair of an owned particle and a ghost is computed on both ranks, each keeping the
   force on its own particle (so no reverse exchange of forces is needed);
4. half kick of the owned particles, and one reduction: the worst overlap, and the next drift's
   largest displacement since the list build and box check.

The pair list is sorted by global pair key, so every particle's force is summed in the same order
as on one rank: a run on K ranks repeats the serial run bit for bit (tests/mpi/test_parallel.py).
The gas is stepped whole on every rank or on slabs of its cell rows ([parallel] gas,
`gas_phase`), with the serial numbers either way.
"""

from __future__ import annotations

import numpy as np

from fluidsweep.dem import forces, integrate
from fluidsweep.dem.state import DemState
from fluidsweep.engine.simulation import (
    Counts,
    RunFailed,
    attach_setup,
    failure_message,
    schedule,
)
from fluidsweep.parallel import slab_step
from fluidsweep.parallel.gas_phase import spread_gas_phase
from fluidsweep.parallel.ghosts import OWNED_FIELDS, SlabParticles
from fluidsweep.parallel.slabs import decompose, particle_work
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
        options = {**DEFAULTS, **(scene.get("parallel") or {})}
        setup = attach_setup(self, scene, state, gas_state,
                             lambda s, dt: spread_gas_phase(s, dt, comm, options["gas"]))
        state = self.state
        self.hi = setup.box.hi
        self._local_counts = np.zeros(3)  # contacts (latest), bridges formed, ruptured here
        self._local_walls = np.zeros(2)  # wall bridges formed, ruptured here
        self._loops = {}  # slab_steps' machine code by (wet, gas on)
        self.step_reductions = 0  # the step loop's reductions (one a step, one an entry)
        r_max = float(state.radius.max()) if state.n else scene["particles"]["radius"]
        ghost_range = 2.0 * r_max + setup.stepping.reach
        work = particle_work(state.n, state.pairs, state.hist)
        slabs = decompose(state.x, work, self.hi, comm.size, ghost_range, options["slab_axis"],
                          options["balance"])
        mine = slabs.owner(state.x[:, slabs.axis]) == comm.rank
        self.slab = SlabParticles(state, mine, slabs, ghost_range, comm, setup.box, setup.stepping,
                                  setup.hist_width, options, setup.conserve)
        if state.step == 0:
            self._prime()
        for bridge, drag in setup.variants(state.step, self.slab.loc["gas_drag"]):
            self._compiled(bridge, drag)
        schedule(self, 0)  # what is due now, as on one rank
        self.sync()

    def _film(self, bridge):
        """The conserved liquid's record over the slab's arrays (new at each build), or OFF."""
        sl = self.slab
        return self.setup.film(bridge, sl.all.get("liquid"), sl.change, sl.loc["liquid_deficit"])

    def _walls(self, bridge):
        """The wall bridges' record over the owned particles' state (new at each build), or OFF."""
        return self.setup.walls(bridge, self.slab.loc["wall_bridge"], self._local_walls)

    def _prime(self) -> None:
        sl = self.slab
        worst, _, contacts, formed, _ = integrate.compute_forces(
            sl.particles, sl.lists, self.setup.box, self.setup.contact, self.bridge, None,
            self._film(self.bridge), self._walls(self.bridge), self.dt, sl.n_own)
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
                                                     self.liquid.min_separation, sl.n_own,
                                                     self._film(self.bridge))

    def gas_start(self) -> None:
        self.slab.loc["gas_drag"] = self.gas.start_spread(*self.slab.owned())

    def gas_step(self) -> None:
        sl = self.slab
        sl.loc["gas_drag"] = self.gas.step_spread(*sl.owned(), sl.loc["gas_drag"][:, 0])

    def dem_steps(self, nsteps: int) -> None:
        """nsteps DEM steps, run by the compiled `slab_step.slab_steps` between list builds."""
        s, sl, setup = self.state, self.slab, self.setup
        active = self.gas is not None and self.gas.active
        steps_loop = self._compiled(self.bridge, sl.loc["gas_drag"] if active else None)
        done, after_build = 0, False
        while done < nsteps or after_build:
            halo, drag = sl.halo, sl.loc["gas_drag"] if active else None  # both new at a build
            steps, status, who, worst, contacts, formed, ruptured, refreshes, reductions = steps_loop(
                sl.particles, sl.lists, setup.box, setup.stepping, setup.contact, self.bridge, drag,
                self._film(self.bridge), self._walls(self.bridge), halo, nsteps - done, after_build)
            done += steps
            s.step += steps
            s.time = s.step * self.dt
            self._local_counts[0] = contacts
            self._local_counts[1] += formed
            self._local_counts[2] += ruptured
            self.max_overlap = max(self.max_overlap, worst)
            self.comm.tally("ghost refresh", refreshes * 8 * (halo.from_left.size + halo.from_right.size))
            self.comm.tally("reductions", reductions * 8 * halo.agreed.size)
            self.step_reductions += reductions
            after_build = status == slab_step.BUILD
            if after_build:
                sl.build()
                self.rebuilds += 1
            elif status == integrate.LEFT_BOX:
                self._fail_collectively(who, 0.0)
            elif status == integrate.OVERLAP:
                self._fail_collectively(who, halo.agreed[0], overlap=True)
            elif status == slab_step.MPI_FAILED:
                raise RuntimeError(f"an MPI call of the step loop failed on rank {self.comm.rank}")

    def _compiled(self, bridge, drag):
        """`slab_step.slab_steps`' machine code for this bridge record and drag state (OFF or
        not), compiled once: the types of the slab's arrays never change."""
        key = (bridge is not None, drag is not None)
        if key not in self._loops:
            sl, setup = self.slab, self.setup
            args = (sl.particles, sl.lists, setup.box, setup.stepping, setup.contact, bridge, drag,
                    self._film(bridge), self._walls(bridge), sl.halo, 0, False)
            self._loops[key] = integrate.entry_point(slab_step.slab_steps, *args)
        return self._loops[key]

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
                      self.bridges_ruptured, *self.wall_counts.astype(int).tolist())

    def colour_by_side(self) -> None:
        sl = self.slab
        sl.loc["color"][:] = (sl.all["x"][:sl.n_own, 0] >= 0.5 * self.hi[0]).astype(np.int8)

    def sync(self) -> None:
        """Gather the whole state, in id order with the pair list of a serial run, on rank 0; sum
        the counters and take the worst overlap over the ranks (on every rank)."""
        if self.gas is not None and self.gas.active:
            self.gas.sync()  # the whole grid on rank 0, for the outputs
        parts = self.comm.gather(self.slab.part())
        counts = self.comm.sum_(self._local_counts)
        if self.setup.wall_bridges:
            self.wall_counts = self.comm.sum_(self._local_walls)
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
