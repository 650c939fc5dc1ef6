"""One rank's particles on its slab: the owned ones, their ghosts on the neighbours, migration.

Rank r owns the particles of slab r (`slabs.Slabs`). Its step arrays (`all`) hold the owned
particles first, then ghosts: copies of the neighbours' particles within the ghost range
g = 2 R_max + reach (reach = skin + bridge rupture distance) of its faces. Between list builds the
owned particles' whole state lives in `loc`. A build (`build`) migrates each particle that left the
slab to its new owner with all its state and its pair history, may move the faces (rebalance),
exchanges the ghosts and searches the pair list again, and sets up the `slab_step.Halo` by which
the compiled step loop writes the owners' x, v, w into their ghosts between builds (and, with a
conserved liquid, their liquid: the ghosts then carry it too).

The builds' messages are flat float64 arrays (`pack`: one row a particle, its fields side by
side; ids and colours are exact as floats below 2**53), sent through MPI's buffer interface after
their sizes (no pickles): the ghosts to the two neighbours, the migrants with the history rows of
their pairs (each key's int64 bits carried as a float64) to their new owners.
"""

from __future__ import annotations

import math

import numpy as np

from fluidsweep.dem import forces
from fluidsweep.dem.neighbors import build_pairs, carry_table, history_table, pair_keys
from fluidsweep.dem.records import Box, Lists, Particles, Stepping
from fluidsweep.parallel.slab_step import Halo
from fluidsweep.parallel.slabs import Slabs, bins, particle_work, place_faces, slab_work, work_histogram

# Per-particle arrays that travel with a particle when it migrates; ghosts carry GHOST_FIELDS.
OWNED_FIELDS = ("ids", "x", "v", "w", "radius", "mass", "color", "wall_hist", "x_build", "f", "tq",
                "gas_drag", "liquid", "liquid_deficit", "wall_bridge")
GHOST_FIELDS = ("ids", "x", "v", "w", "radius", "mass")
FILM_FIELDS = GHOST_FIELDS + ("liquid",)  # the ghosts' fields with a conserved liquid


def row_width(arrays: dict, names) -> int:
    """Columns of a packed row of the fields `names` (each field's values per particle)."""
    return sum(math.prod(arrays[name].shape[1:]) for name in names)


def pack(arrays: dict, names, rows: np.ndarray) -> np.ndarray:
    """The fields `names` of particles `rows` as one float64 block, a row a particle."""
    block = np.empty((len(rows), row_width(arrays, names)))
    col = 0
    for name in names:
        width = math.prod(arrays[name].shape[1:])
        block[:, col:col + width] = arrays[name][rows].reshape(len(rows), width)
        col += width
    return block


def unpack(block: np.ndarray, names, like: dict) -> dict:
    """The fields of a `pack`ed block, with the dtypes and shapes of the arrays in `like`."""
    out, col = {}, 0
    for name in names:
        shape = like[name].shape[1:]
        width = math.prod(shape)
        out[name] = block[:, col:col + width].astype(like[name].dtype).reshape((len(block),) + shape)
        col += width
    return out


class SlabParticles:
    """The particles of this rank's slab and the lists over them (owned and ghost particles)."""

    def __init__(self, state, mine: np.ndarray, slabs: Slabs, ghost_range: float, comm, box: Box,
                 stepping: Stepping, hist_width: int, options: dict, conserve: bool = False):
        self.comm, self.slabs, self.ghost_range = comm, slabs, ghost_range
        self.box, self.stepping, self.options = box, stepping, options
        self.ghost_fields = FILM_FIELDS if conserve else GHOST_FIELDS
        # what the steps change and the step's ghost refresh sends: x, v, w (and the liquid)
        self.stepped = ("x", "v", "w", "liquid") if conserve else ("x", "v", "w")
        self.width = 3 * 3 + conserve
        self.rebalances = 0
        self.work = 0.0  # this rank's `particle_work` on the lists of the last build
        self.work_by_rank = None  # every rank's, as the last migration's counts brought them
        self.n_own = int(mine.sum())
        self.loc = {name: getattr(state, name)[mine].copy() for name in OWNED_FIELDS}
        self.all = None
        keys, table = history_table(state.pairs, state.hist, state.ids, stepping.n_ids)
        if table.shape[1] != hist_width:  # a new state: no list, no history yet
            table = np.zeros((0, hist_width))
        self.build(keys, table, migrate=False)

    def build(self, keys=None, table=None, migrate=True) -> None:
        """Migrate, maybe rebalance, exchange ghosts and search the pair list again."""
        self.sync_owned()
        st, box = self.stepping, self.box
        if keys is None:
            keys, table = history_table(self.pairs, self.hist, self.all["ids"], st.n_ids)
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
        from_left, from_right = comm.neighbour_blocks(pack(L, self.ghost_fields, self.send_left),
                                                      pack(L, self.ghost_fields, self.send_right))
        self.n_from_left, self.n_from_right = len(from_left), len(from_right)
        ghosts = [unpack(g, self.ghost_fields, L) for g in (from_left, from_right)]
        self.all = {name: np.concatenate([L[name][:no]] + [g[name] for g in ghosts])
                    for name in self.ghost_fields}
        a = self.all
        n_all = len(a["ids"])
        self.f = np.zeros((n_all, 3))
        self.tq = np.zeros((n_all, 3))
        self.f[:no] = L["f"][:no]
        self.tq[:no] = L["tq"][:no]
        self.pairs = build_pairs(st.search, a["x"], a["radius"], a["ids"], st.n_ids, st.reach, box.lo, box.hi,
                                 no)
        self.hist = carry_table(keys, table, self.pairs, a["ids"], st.n_ids)
        self.wall_list = forces.wall_candidates(a["x"][:no], a["radius"][:no], box.walls, box.lo, box.hi,
                                                st.wall_reach)
        self.work = float(particle_work(no, self.pairs, self.hist).sum())
        L["x_build"] = a["x"][:no].copy()
        self.inv_mass = 1.0 / L["mass"]
        self.inv_inertia = 1.0 / (0.4 * L["mass"] * L["radius"] ** 2)
        self.wall_hist = np.ascontiguousarray(L["wall_hist"]).reshape(-1, 3)
        L["wall_bridge"] = np.ascontiguousarray(L["wall_bridge"])  # the steps write it (WallBridges)
        width = self.width
        self.halo = Halo(comm.native_handles(), comm.left, comm.right, comm.rank % 2 == 0, no,
                         self.n_from_left, self.send_left, self.send_right,
                         np.empty((len(self.send_left), width)), np.empty((len(self.send_right), width)),
                         np.empty((self.n_from_left, width)),
                         np.empty((self.n_from_right, width)), np.zeros(3), np.zeros(3))
        self.change = np.zeros(n_all)  # the conserved liquid's scratch (records.Film)
        self.owned_views = (a["x"][:no], a["v"][:no], a["w"][:no], self.f[:no], self.tq[:no])
        self.particles = Particles(a["x"], a["v"], a["w"], self.f, self.tq, a["radius"], a["mass"], a["ids"],
                                   self.inv_mass, self.inv_inertia, self.wall_hist, L["x_build"])
        self.lists = Lists(self.pairs, self.hist, self.wall_list)

    def sync_owned(self) -> None:
        """Copy the step arrays of the owned particles back into `loc` (their home between builds)."""
        if self.all is None:
            return
        no = self.n_own
        for name in self.stepped:
            self.loc[name] = self.all[name][:no].copy()
        self.loc["f"] = self.f[:no].copy()
        self.loc["tq"] = self.tq[:no].copy()
        self.loc["wall_hist"] = self.wall_hist.reshape(-1, 6, 3).copy()

    def _migrate(self, keys, table):
        """Send each owned particle that left the slab, with the history of all its pairs, to the
        rank that owns its position now; returns the merged history table.

        The counts (particles, history rows) go to every rank first (`alltoall_counts`), and with
        them this rank's work at the last build (its float64 bits), which the next build's
        rebalance check reads; each message is then the particles' packed rows, the keys' bits and
        the history rows."""
        L, comm, n_ids = self.loc, self.comm, self.stepping.n_ids
        dest = self.slabs.owner(L["x"][:, self.slabs.axis])
        leaving = np.nonzero(dest != comm.rank)[0]
        counts = np.zeros((comm.size, 3), dtype=np.int64)
        counts[:, 2] = np.float64(self.work).view(np.int64)
        send = {}
        first_id, second_id = keys // n_ids, keys % n_ids
        for r in np.unique(dest[leaving]):
            sel = leaving[dest[leaving] == r]
            moving = L["ids"][sel]
            rows = np.nonzero(np.isin(first_id, moving) | np.isin(second_id, moving))[0]
            counts[r, :2] = len(sel), len(rows)
            send[int(r)] = np.concatenate((pack(L, OWNED_FIELDS, sel).ravel(), keys[rows].view(np.float64),
                                           table[rows].ravel()))
        arriving = comm.alltoall_counts(counts)
        self.work_by_rank = arriving[:, 2].copy().view(np.float64)
        arriving = arriving[:, :2]
        width, hist_width = row_width(L, OWNED_FIELDS), table.shape[1]
        sizes = {r: int(n * width + h * (1 + hist_width)) for r, (n, h) in enumerate(arriving) if n}
        if not sizes and not len(leaving):  # nothing moves here
            return keys, table
        got = comm.exchange(send, sizes)
        parts, new_keys, new_rows = [], [keys], [table]
        for r in sorted(got):
            n, h = arriving[r]
            message = got[r]
            parts.append(unpack(message[:n * width].reshape(n, width), OWNED_FIELDS, L))
            new_keys.append(message[n * width:n * width + h].view(np.int64))
            new_rows.append(message[n * width + h:].reshape(h, hist_width))
        stay = np.ones(len(dest), dtype=bool)
        stay[leaving] = False
        self.loc = {name: np.concatenate([L[name][stay]] + [part[name] for part in parts])
                    for name in OWNED_FIELDS}
        self.n_own = len(self.loc["ids"])
        if parts:
            keys = np.concatenate(new_keys)
            table = np.concatenate(new_rows)
            keys, first = np.unique(keys, return_index=True)  # a pair two ranks held: same bits
            table = table[first]
        return keys, np.ascontiguousarray(table)

    def _rebalance_if_needed(self) -> None:
        """Move the faces when the busiest slab's work exceeds the threshold times the mean.

        The check reads every rank's work as the last migration brought it (a build old, no message
        of its own); only a move gathers the work histogram."""
        if self.options["balance"] == "even" or self.work_by_rank is None:
            return
        current = self.slabs.imbalance(self.work_by_rank)
        if current <= self.options["rebalance_threshold"]:
            return
        no, axis = self.n_own, self.slabs.axis
        work = particle_work(no, self.pairs, self.hist)
        edges = bins(self.box.hi[axis], self.ghost_range)
        coord = self.all["x"][:no, axis]
        current = self.slabs.imbalance(self.comm.sum_(slab_work(coord, work, self.slabs.bounds)))
        hist = self.comm.sum_(work_histogram(coord, work, edges))
        bounds = place_faces(hist, edges, self.comm.size, self.ghost_range)
        predicted = self.slabs.imbalance(self.comm.sum_(slab_work(coord, work, bounds)))
        if predicted < current:
            self.slabs = type(self.slabs)(axis, bounds)
            self.rebalances += 1

    def owned(self):
        """(ids, x, v, radius) of the owned particles."""
        no, a = self.n_own, self.all
        return a["ids"][:no], a["x"][:no], a["v"][:no], a["radius"][:no]

    def part(self):
        """This rank's share of the whole state: the owned particles' arrays, and the keys and
        history of the pairs whose first particle it owns (each pair once)."""
        self.sync_owned()
        mine = self.pairs[:, 0] < self.n_own
        return ({name: self.loc[name] for name in OWNED_FIELDS},
                pair_keys(self.pairs[mine], self.all["ids"], self.stepping.n_ids), self.hist[mine])

