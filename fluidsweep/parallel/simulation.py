"""One simulation on K MPI ranks: slabs of particles with ghosts, the same steps as a serial run.

Rank r owns the particles of slab r (`slabs.Slabs`). Its local arrays hold the owned particles
first, then ghosts: copies of the neighbours' particles within the ghost range g = 2 R_max + reach
(reach = skin + bridge rupture distance) of its faces. The exchanges happen at fixed points of
the velocity-Verlet step (engine/integrate):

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
as on one rank: a run on K ranks repeats the serial run bit for bit (tests/test_parallel.py).
The gas's cell rows are split over the ranks too (`gas_phase`, `gas_slabs`), with the serial
numbers.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fluidsweep.coupling.gas_phase import GasPhase
from fluidsweep.dem import forces, integrate
from fluidsweep.dem.neighbors import build_pairs, carry_table, history_table, pair_keys
from fluidsweep.dem.state import DemState
from fluidsweep.engine import OVERLAP_LIMIT, RunFailed, Simulation, initial_state
from fluidsweep.parallel.slabs import bins, decompose, place_faces, slab_work, work_histogram
from fluidsweep.scene import SCHEMA

# Per-particle arrays that travel with a particle when it migrates; ghosts carry GHOST_FIELDS.
OWNED_FIELDS = ("ids", "x", "v", "w", "radius", "mass", "color", "wall_hist", "x_build", "f", "tq",
                "gas_drag")
GHOST_FIELDS = ("ids", "x", "v", "w", "radius", "mass")
DEFAULTS = {key: spec[1] for key, spec in SCHEMA["parallel"].items()}  # [parallel] is optional


class ParallelSimulation(Simulation):
    """A Simulation whose particles are split over the ranks of `comm` (more than one)."""

    def __init__(self, scene, state: DemState | None, gas_state, comm):
        self.comm = comm
        self.root = comm.root
        self.ranks = comm.size
        state = state if state is not None else initial_state(scene)  # the same on every rank
        self._configure(scene, state, gas_state)
        self.options = {**DEFAULTS, **(scene.get("parallel") or {})}
        r_max = float(state.radius.max()) if state.n else scene["particles"]["radius"]
        self.ghost_range = 2.0 * r_max + self.reach
        work = 1.0 + 0.5 * np.bincount(state.pairs.ravel(), minlength=state.n)
        self.slabs = decompose(state.x, work, self.hi, comm.size, self.ghost_range,
                               self.options["slab_axis"], self.options["balance"])
        self.rebalances = 0
        self._local_counts = np.zeros(3)  # contacts (latest), bridges formed, ruptured here
        mine = self.slabs.owner(state.x[:, self.slabs.axis]) == comm.rank
        self.n_own = int(mine.sum())
        self.loc = {name: getattr(state, name)[mine].copy() for name in OWNED_FIELDS}
        keys, table = history_table(state.pairs, state.hist, state.ids, self.n_ids)
        if table.shape[1] != self.hist_width:  # a new state: no list, no history yet
            table = np.zeros((0, self.hist_width))
        self._build(keys, table, migrate=False)
        if state.step == 0:
            self._prime()
        self.sync()

    # -- the lists -------------------------------------------------------------------------------

    def _build(self, keys=None, table=None, migrate=True) -> None:
        """Migrate, maybe rebalance, exchange ghosts and search the pair list again (step 3)."""
        self._sync_owned()
        if keys is None:
            keys, table = history_table(self.pairs, self.hist, self.all["ids"], self.n_ids)
        if migrate:
            self._rebalance_if_needed()
            keys, table = self._migrate(keys, table)
        L, no = self.loc, self.n_own
        axis, comm = self.slabs.axis, self.comm
        coord = L["x"][:no, axis]
        lo_face, hi_face = self.slabs.bounds[comm.rank], self.slabs.bounds[comm.rank + 1]
        first, last = comm.rank == 0, comm.rank == comm.size - 1
        self.send_left = np.empty(0, np.int64) if first else np.nonzero(coord < lo_face + self.ghost_range)[0]
        self.send_right = (np.empty(0, np.int64) if last
                           else np.nonzero(coord >= hi_face - self.ghost_range)[0])
        from_left, from_right = comm.sendrecv_neighbours(self._ghost_data(self.send_left),
                                                         self._ghost_data(self.send_right))
        ghosts = [g for g in (from_left, from_right) if g is not None]
        self.n_from_left = len(from_left["ids"]) if from_left is not None else 0
        self.n_from_right = len(from_right["ids"]) if from_right is not None else 0
        self.all = {name: np.ascontiguousarray(np.concatenate([L[name][:no]] + [g[name] for g in ghosts]))
                    for name in GHOST_FIELDS}
        n_all = len(self.all["ids"])
        self.f = np.zeros((n_all, 3))
        self.tq = np.zeros((n_all, 3))
        self.f[:no] = L["f"][:no]
        self.tq[:no] = L["tq"][:no]
        self.pairs = build_pairs(self.search_code, self.all["x"], self.all["radius"], self.all["ids"],
                                 self.n_ids, self.reach, self.lo, self.hi, no)
        self.hist = carry_table(keys, table, self.pairs, self.all["ids"], self.n_ids)
        self.wall_list = forces.wall_candidates(self.all["x"][:no], self.all["radius"][:no], self.walls,
                                                self.lo, self.hi, self.skin)
        L["x_build"] = self.all["x"][:no].copy()
        self.inv_mass = 1.0 / L["mass"]
        self.inv_inertia = 1.0 / (0.4 * L["mass"] * L["radius"] ** 2)
        self.wall_hist = np.ascontiguousarray(L["wall_hist"]).reshape(-1, 3)
        self.receive = (np.empty((self.n_from_left, 9)), np.empty((self.n_from_right, 9)))
        self.send = (np.empty((len(self.send_left), 9)), np.empty((len(self.send_right), 9)))
        a = self.all
        self.owned_views = (a["x"][:no], a["v"][:no], a["w"][:no], self.f[:no], self.tq[:no])

    def _ghost_data(self, rows):
        return {name: self.loc[name][rows] for name in GHOST_FIELDS}

    def _sync_owned(self) -> None:
        """Copy the step arrays of the owned particles back into `loc` (their home between builds)."""
        if not hasattr(self, "all"):
            return
        no = self.n_own
        for name in ("x", "v", "w"):
            self.loc[name] = self.all[name][:no].copy()
        self.loc["f"] = self.f[:no].copy()
        self.loc["tq"] = self.tq[:no].copy()
        self.loc["wall_hist"] = self.wall_hist.reshape(-1, 6, 3).copy()

    def _migrate(self, keys, table):
        """Send each owned particle that left the slab, with the history of all its pairs, to the
        rank that owns its position now; returns the merged history table."""
        L, comm = self.loc, self.comm
        dest = self.slabs.owner(L["x"][:, self.slabs.axis])
        stay = dest == comm.rank
        outgoing = [None] * comm.size
        first_id, second_id = keys // self.n_ids, keys % self.n_ids
        for r in np.unique(dest[~stay]):
            sel = dest == r
            moving = L["ids"][sel]
            rows = np.isin(first_id, moving) | np.isin(second_id, moving)
            outgoing[r] = ({name: L[name][sel] for name in OWNED_FIELDS}, keys[rows], table[rows])
        incoming = [m for m in comm.alltoall(outgoing) if m is not None]
        self.loc = {name: np.concatenate([L[name][stay]] + [m[0][name] for m in incoming])
                    for name in OWNED_FIELDS}
        self.n_own = len(self.loc["ids"])
        if incoming:
            keys = np.concatenate([keys] + [m[1] for m in incoming])
            table = np.concatenate([table] + [m[2] for m in incoming])
            keys, first = np.unique(keys, return_index=True)  # a pair two ranks held: same bits
            table = table[first]
        return keys, np.ascontiguousarray(table)

    def _rebalance_if_needed(self) -> None:
        """Move the faces when the busiest slab's work exceeds the threshold times the mean."""
        if self.options["balance"] == "even":
            return
        no = self.n_own
        work = 1.0 + 0.5 * np.bincount(self.pairs.ravel(), minlength=len(self.all["ids"]))[:no]
        per_rank = np.zeros(self.comm.size)
        per_rank[self.comm.rank] = work.sum()
        per_rank = self.comm.sum_(per_rank)
        current = self.slabs.imbalance(per_rank)
        if current <= self.options["rebalance_threshold"]:
            return
        axis = self.slabs.axis
        edges = bins(self.hi[axis], self.ghost_range)
        coord = self.all["x"][:no, axis]
        hist = self.comm.sum_(work_histogram(coord, work, edges))
        bounds = place_faces(hist, edges, self.comm.size, self.ghost_range)
        predicted = self.slabs.imbalance(self.comm.sum_(slab_work(coord, work, bounds)))
        if predicted < current:
            self.slabs = type(self.slabs)(axis, bounds)
            self.rebalances += 1

    # -- the step --------------------------------------------------------------------------------

    def _prime(self) -> None:
        no = self.n_own
        a = self.all
        worst, _, contacts, formed, _ = integrate.compute_forces(
            a["x"], a["v"], a["w"], self.f, self.tq, a["radius"], a["mass"], self.wall_hist, self.pairs,
            self.hist, self.wall_list, self.lo, self.hi, self.gravity, self.cp, self.bp,
            GasPhase.NO_DRAG, np.zeros(0), self.dt, no)
        self._local_counts[:] = contacts, formed, 0
        self.max_overlap = max(self.max_overlap, worst)

    def _form_bridges(self, tolerance: float) -> None:
        a = self.all
        self._local_counts[1] += forces.form_bridges(a["x"], a["radius"], self.pairs, self.hist,
                                                     tolerance, self.n_own)

    def _refresh_ghosts(self) -> None:
        """The forward exchange: the owners' x, v, w into their ghosts on the neighbours."""
        a = self.all
        to_left, to_right = self.send
        from_left, from_right = self.receive
        _pack(a["x"], a["v"], a["w"], self.send_left, to_left)
        _pack(a["x"], a["v"], a["w"], self.send_right, to_right)
        self.comm.shift(to_left, to_right, from_left, from_right)
        _unpack(from_left, self.n_own, a["x"], a["v"], a["w"])
        _unpack(from_right, self.n_own + self.n_from_left, a["x"], a["v"], a["w"])

    def _dem_steps(self, nsteps: int) -> None:
        s, comm = self.state, self.comm
        active = self.gas is not None and self.gas.active
        gp = self.gp if active else np.zeros(0)
        half = 0.5 * self.dt
        trigger = (0.5 * self.skin) ** 2
        for _ in range(nsteps):
            x, v, w, f, tq = self.owned_views
            bad, moved2 = integrate.kick_drift(x, v, w, f, tq, self.inv_mass, self.inv_inertia, half,
                                               self.dt, self.lo, self.hi, self.loc["x_build"])
            s.step += 1
            s.time = s.step * self.dt
            moved2, failed = comm.max_(np.array([moved2, float(bad >= 0)]))
            if failed:
                self._fail_collectively(bad, 0.0)
            if moved2 > trigger:
                self._build()
                self.rebuilds += 1
                x, v, w, f, tq = self.owned_views
            else:
                self._refresh_ghosts()
            a = self.all
            worst, who, contacts, formed, ruptured = integrate.compute_forces(
                a["x"], a["v"], a["w"], self.f, self.tq, a["radius"], a["mass"], self.wall_hist,
                self.pairs, self.hist, self.wall_list, self.lo, self.hi, self.gravity, self.cp, self.bp,
                self.loc["gas_drag"] if active else GasPhase.NO_DRAG, gp, self.dt, self.n_own)
            integrate.kick(v, w, f, tq, self.inv_mass, self.inv_inertia, half)
            self._local_counts[0] = contacts
            self._local_counts[1] += formed
            self._local_counts[2] += ruptured
            self.max_overlap = max(self.max_overlap, worst)
            if comm.max_(np.array([worst]))[0] > OVERLAP_LIMIT:
                self._fail_collectively(who if worst > OVERLAP_LIMIT else -1, worst, overlap=True)

    def _fail_collectively(self, bad: int, worst: float, overlap: bool = False) -> None:
        """Every rank raises the same RunFailed, naming the lowest-id particle that failed."""
        a = self.all
        report = None
        if bad >= 0:
            status = integrate.OVERLAP if overlap else (
                integrate.NOT_FINITE if not np.isfinite(a["x"][bad]).all() else integrate.LEFT_BOX)
            report = (int(a["ids"][bad]), status, a["x"][bad].tolist(), worst)
        reports = sorted(r for r in self.comm.allgather(report) if r is not None)
        pid, status, position, worst = reports[0]
        worst = max(r[3] for r in reports)
        self.max_overlap = max(self.max_overlap, worst)
        raise RunFailed(self._failure(status, pid, position, worst))

    # -- whole-run views -------------------------------------------------------------------------

    def _make_gas(self, scene):
        from fluidsweep.parallel.gas_phase import SlabGasPhase

        return SlabGasPhase(scene, self.dt, self.comm)

    def _owned(self):
        no, a = self.n_own, self.all
        return a["ids"][:no], a["x"][:no], a["v"][:no], a["radius"][:no]

    def _gas_start(self) -> None:
        self.loc["gas_drag"] = self.gas.start_slabs(*self._owned())

    def _gas_step(self) -> None:
        self.loc["gas_drag"] = self.gas.step_slabs(*self._owned(), self.loc["gas_drag"][:, 0])

    def decomposition(self) -> dict:
        return {"slab_axis": "xy"[self.slabs.axis], "slab_bounds_m": self.slabs.bounds.tolist(),
                "slab_rebalances": self.rebalances}

    def colour_by_side(self) -> None:
        no = self.n_own
        self.loc["color"][:] = (self.all["x"][:no, 0] >= 0.5 * self.hi[0]).astype(np.int8)

    def sync(self) -> None:
        """Gather the whole state, in id order with the pair list of a serial run, on rank 0; sum
        the counters and take the worst overlap over the ranks (on every rank)."""
        self._sync_owned()
        no = self.n_own
        mine = self.pairs[:, 0] < no  # each pair once: on the owner of its lower-id particle
        part = ({name: self.loc[name] for name in OWNED_FIELDS},
                pair_keys(self.pairs[mine], self.all["ids"], self.n_ids), self.hist[mine])
        parts = self.comm.gather(part)
        counts = self.comm.sum_(self._local_counts)
        self.contacts = int(counts[0])
        self.bridges_formed, self.bridges_ruptured = int(counts[1]), int(counts[2])
        self.max_overlap = float(self.comm.max_(np.array([self.max_overlap]))[0])
        if not self.root:
            return
        s = self.state
        arrays = {name: np.concatenate([p[0][name] for p in parts]) for name in OWNED_FIELDS}
        order = np.argsort(arrays["ids"], kind="stable")
        for name, value in arrays.items():
            setattr(s, name, np.ascontiguousarray(value[order]))
        keys = np.concatenate([p[1] for p in parts])
        hist = np.concatenate([p[2] for p in parts])
        by_key = np.argsort(keys, kind="stable")
        keys, hist = keys[by_key], hist[by_key]
        s.pairs = np.stack((np.searchsorted(s.ids, keys // self.n_ids),
                            np.searchsorted(s.ids, keys % self.n_ids)), axis=1).astype(np.int32)
        s.hist = np.ascontiguousarray(hist)



@njit(cache=True)
def _pack(x, v, w, rows, buf):
    """buf[m] = (x, v, w) of particle rows[m]: the ghosts a neighbour is sent each step."""
    for m in range(rows.shape[0]):
        i = rows[m]
        for k in range(3):
            buf[m, k] = x[i, k]
            buf[m, 3 + k] = v[i, k]
            buf[m, 6 + k] = w[i, k]


@njit(cache=True)
def _unpack(buf, start, x, v, w):
    """The received ghosts into rows start, start + 1, ... of x, v, w."""
    for m in range(buf.shape[0]):
        for k in range(3):
            x[start + m, k] = buf[m, k]
            v[start + m, k] = buf[m, 3 + k]
            w[start + m, k] = buf[m, 6 + k]
