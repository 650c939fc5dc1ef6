"""The gas of a run on K ranks, coupled to particles that live on the DEM slabs
(`simulation.ParallelSimulation`), with the serial numbers, in one of two ways ([parallel] gas):

- "replicated" (`ReplicatedGasPhase`, the default): every rank gathers every rank's particles and
  takes the serial gas step whole. Measured on two ranks (studies/scaling/bed_profile.py), it is
  the faster at the grids users run: 0.34 against 0.37 ms a DEM step on the 20000-sphere bed of
  `bench scaling` (33 x 200 cells), 0.016 against 0.023 on the thesis bed (10 x 170);
- "slabs" (`SlabGasPhase`): the cell rows split over the ranks (`gas_slabs.GasSlab`), for grids
  too large to repeat on every rank; its bytes per rank follow the rank's particles, not the grid.

A gas step on slabs, collectively:
1. every rank computes K_i (eq 2-20) of its own particles from the fields, as the serial step does;
2. it sends each particle (id, x, v, R, K_i: a row of floats) to every gas slab whose rows it
   deposits into (the counts by MPI_Alltoall, then point to point): a particle in cell row j
   reaches the cell centres and faces of rows j - 1 .. j + 1, so it goes to the ranks owning any of
   them (the halo of the deposition). Each gas rank sorts what it gets by id and deposits it with
   the serial kernels (`void_fraction`, `gas_coefficients`) onto its owned rows: every node sums
   the same particles in the same order as one rank, so the void fraction and the drag fields are
   the serial ones bit for bit (forwarding particles instead of reverse-summing partial halo sums,
   which would add the same terms in another order);
3. the slabs take the SIMPLE or PISO step (`GasSlab.step`: the serial step's numbers on any K);
4. every rank gets the rows of p, u_x, eps and the y faces of u_y that its own particles sample at
   their positions now (`sampled_rows`), and only those: the drag state is taken right after the
   step (`exchange.drag_state`) and frozen until the next one, so later positions do not matter.
   The owner of a row knows who needs it without being asked: every row a particle samples lies
   within one row of the rows it deposits into, so the particles a rank received in 2 name the
   rows it sends back, and the receiver, from its own particles, the same rows (so no counts
   travel). The fields the particles sample (`exchange.particle_fields`) are then
   computed on the window of rows that holds them, with the serial operands, so the drag state is
   the serial one bit for bit; rows nobody samples are NaN.
The bytes a rank receives follow its particles, not the grid (a slab of the bed plus a row on each
side). The whole-grid `state` that outputs and checkpoints write is gathered on rank 0 by `sync`.
"""

from __future__ import annotations

import numpy as np

from fluidsweep.coupling.exchange import gas_coefficients, particle_fields, void_fraction
from fluidsweep.coupling.gas_phase import GasPhase
from fluidsweep.errors import DecompositionError
from fluidsweep.gas.grid import GasState
from fluidsweep.parallel.gas_slabs import GasSlab, SlabLayout

MIN_ROWS = 2  # cell rows per gas slab, at least
PARTICLE_COLUMNS = 9  # a particle forwarded to the gas slabs: id, x (3), v (3), R, K_i


def particle_rows(ids, x, v, radius, k=None) -> np.ndarray:
    """Particles as float rows of PARTICLE_COLUMNS: id (exact below 2**53), x, v, R, K_i (0 without k)."""
    rows = np.empty((len(ids), PARTICLE_COLUMNS))
    rows[:, 0], rows[:, 1:4], rows[:, 4:7], rows[:, 7] = ids, x, v, radius
    rows[:, 8] = 0.0 if k is None else k
    return rows


def id_order(ids: np.ndarray) -> np.ndarray:
    """The order that sorts distinct non-negative integer ids (held as floats): a scatter into the
    id range, O(n + largest id), instead of a comparison sort."""
    at = ids.astype(np.int64)
    slot = np.full(int(at.max()) + 1 if len(at) else 0, -1, dtype=np.int64)
    slot[at] = np.arange(len(at))
    return slot[slot >= 0]


def row_bounds(ny: int, ranks: int) -> np.ndarray:
    """Cell rows split evenly over the ranks, at least MIN_ROWS each. (Rows following the DEM slab
    faces, so that most particles deposit on their own rank, measured 4 % slower on the 20000-sphere
    bed of `bench scaling`: the gas's slab work then sits mostly on the freeboard's rank.)"""
    if ny < MIN_ROWS * ranks:
        raise DecompositionError(
            f"the gas grid has {ny} cell rows, too few for {ranks} ranks of at least {MIN_ROWS} rows "
            f"each; use at most {ny // MIN_ROWS} ranks or more rows in gas.cells")
    return np.round(np.linspace(0, ny, ranks + 1)).astype(int)


def sampled_rows(rows: np.ndarray, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the cell rows (ny,) and y faces (ny + 1,) that `exchange.sample` reads for particles
    in cell rows `rows` (floor(y / dy), clipped): the centre rows j - 1 .. j + 1, which the x faces
    share, and the y faces j, j + 1 (`mapping._axis`); grad p on those faces takes p of the same
    cell rows (`exchange.particle_fields`, the boundary faces copying their neighbours)."""
    cells = np.zeros(ny + 2, dtype=bool)
    for d in range(3):
        cells[rows + d] = True
    faces = np.zeros(ny + 1, dtype=bool)
    faces[rows] = True
    faces[rows + 1] = True
    return cells[1:-1], faces


def spread_gas_phase(scene, dem_dt: float, comm, mode: str) -> GasPhase:
    """The gas of a run on the ranks of `comm` ([parallel] gas): "slabs" (`SlabGasPhase`) or
    "replicated" (`ReplicatedGasPhase`)."""
    return (SlabGasPhase if mode == "slabs" else ReplicatedGasPhase)(scene, dem_dt, comm)


class ReplicatedGasPhase(GasPhase):
    """[parallel] gas = "replicated": every rank takes the whole gas step, `GasPhase.advance` (the
    serial step itself, so its bits), on every rank's particles gathered in id order by one
    MPI_Allgatherv of float rows a gas step, and keeps its own particles' drag state. No message
    inside the gas step; the price is the whole grid's step and every particle's deposition on
    each rank, which is what a small grid (the thesis bed's 10 x 170 cells) costs least."""

    def __init__(self, scene, dem_dt: float, comm):
        super().__init__(scene, dem_dt)
        self.comm = comm

    def _everyone(self, ids, x, v, radius, k=None):
        """(x, v, R, K_i) of every rank's particles in id order."""
        comm = self.comm
        counts = np.zeros(comm.size)
        counts[comm.rank] = len(ids)
        counts = comm.sum_(counts).astype(int) * PARTICLE_COLUMNS
        rows = comm.allgatherv(particle_rows(ids, x, v, radius, k).ravel(), counts.tolist(),
                               kind="gas particles").reshape(-1, PARTICLE_COLUMNS)
        rows = rows[id_order(rows[:, 0])]
        return tuple(np.ascontiguousarray(rows[:, c]) for c in (slice(1, 4), slice(4, 7), 7, 8))

    def start_spread(self, ids, x, v, radius) -> np.ndarray:
        """GasPhase.start from every rank's own particles; returns their drag state (the rows of
        theirs in the whole: the drag state is taken particle by particle)."""
        self.start(*self._everyone(ids, x, v, radius)[:3])
        return self.drag_state(x, v, radius)

    def step_spread(self, ids, x, v, radius, k) -> np.ndarray:
        """GasPhase.step with the particles spread over the ranks (k: the drag coefficients of this
        rank's own particles); returns their new drag state."""
        self.advance(*self._everyone(ids, x, v, radius, k))
        return self.drag_state(x, v, radius)

    def sync(self) -> None:
        """Every rank holds the whole state: nothing to gather."""


class SlabGasPhase(GasPhase):
    """GasPhase whose steps are taken by all ranks of `comm` on slabs of cell rows."""

    def __init__(self, scene, dem_dt: float, comm):
        super().__init__(scene, dem_dt)
        self.comm = comm
        self.bounds = row_bounds(self.grid.ny, comm.size)
        self.layouts = [SlabLayout.of(self.grid, self.bounds, r, comm.size) for r in range(comm.size)]
        self.layout = self.layouts[comm.rank]
        self.slab: GasSlab | None = None
        self.synced = False  # a stepper calls `sync` before it reads `state`: gather only then
        self._stale = False  # the slabs stepped since `state` was gathered
        self._rows = None  # the particles' cell rows at the last deposition: own, and per sender

    @property
    def state(self) -> GasState | None:
        """The whole-grid gas state: its counters on every rank, its fields on rank 0 (None on the
        others) as of the last `sync` (of every gas step until a stepper has called `sync`)."""
        return self._state

    @state.setter
    def state(self, value: GasState | None) -> None:
        self._state = value

    def restore(self, state: GasState) -> None:
        super().restore(state)
        self.slab = GasSlab.from_state(self.grid, state, self.comm, self.bounds)

    def start_spread(self, ids, x, v, radius) -> np.ndarray:
        """The gas switched on (GasPhase.start) from every rank's own particles; returns their drag
        state."""
        self.state = GasState.new(self.grid, self._gather_rows(self._deposit(ids, x, v, radius)[0]),
                                  self.props.inlet_velocity)
        self.slab = GasSlab.from_state(self.grid, self.state, self.comm, self.bounds)
        self._refresh()
        return self.step_spread(ids, x, v, radius, self.drag_state(x, v, radius)[:, 0])

    def step_spread(self, ids, x, v, radius, k) -> np.ndarray:
        """GasPhase.step with the particles spread over the ranks (k: the drag coefficients of this
        rank's own particles); returns their new drag state."""
        eps, hits, kx, kvx, ky, kvy = self._deposit(ids, x, v, radius, k)
        self.floor_hits += int(self.comm.sum_(np.array([hits]))[0])
        self.last_report = self.slab.step(self.dt, self.props, eps, K_x=kx, K_y=ky, Kvs_x=kvx, Kvs_y=kvy,
                                          controls=self.controls)
        self.not_converged += not self.last_report.converged
        s = self.slab
        self.state = GasState(None, None, None, None, None, s.time, s.steps, s.iterations, s.last_iterations)
        self._stale = True
        if not self.synced:
            self._gather_state()
        self._sample_fields()
        return self.drag_state(x, v, radius)

    def sync(self) -> None:
        """Collectively: the whole-grid state on rank 0, for the outputs and checkpoints that read
        `state` next. Once a stepper calls this, rank 0 no longer gathers at every gas step."""
        self.synced = True
        if self._stale:
            self._gather_state()

    def _gather_state(self) -> None:
        whole = self.slab.gather()
        if whole is not None:
            self.state = whole
        self._stale = False

    def _cell_rows(self, x: np.ndarray) -> np.ndarray:
        return np.clip(np.floor(x[:, 1] / self.grid.dy).astype(np.int64), 0, self.grid.ny - 1)

    def _deposit(self, ids, x, v, radius, k=None):
        """Steps 1 and 2 of the module docstring: this rank's owned rows of eps (clipped at the
        floor), its clipped-cell count and, given the particles' drag coefficients k, the drag
        fields of `GasSlab.step`. Keeps the particles' cell rows for `_sample_fields`."""
        g, comm, me = self.grid, self.comm, self.comm.rank
        with_drag = k is not None
        row = self._cell_rows(x)
        packed = particle_rows(ids, x, v, radius, k)
        chosen = [(row >= self.bounds[r] - 1) & (row <= self.bounds[r + 1]) for r in range(comm.size)]
        counts = np.array([c.sum() for c in chosen], dtype=np.int64)
        coming = comm.alltoall_counts(counts, kind="gas particles")
        got = comm.exchange({r: packed[c].ravel() for r, c in enumerate(chosen) if r != me and counts[r]},
                            {r: int(n) * PARTICLE_COLUMNS for r, n in enumerate(coming) if r != me and n},
                            kind="gas particles")
        blocks = {r: b.reshape(-1, PARTICLE_COLUMNS) for r, b in got.items()}
        if counts[me]:
            blocks[me] = packed[chosen[me]]
        self._rows = (row, [self._cell_rows(blocks[r][:, 1:4]) if r in blocks else None
                            for r in range(comm.size)])
        here = np.concatenate([blocks[r] for r in sorted(blocks)]) if blocks else packed[:0]
        here = here[id_order(here[:, 0])]
        px, pv = np.ascontiguousarray(here[:, 1:4]), np.ascontiguousarray(here[:, 4:7])
        pr, pk = np.ascontiguousarray(here[:, 7]), np.ascontiguousarray(here[:, 8])
        L = self.layout
        whole, _ = void_fraction(px, pr, g.nx, g.ny, g.dx, g.dy, g.depth, -np.inf)  # clipped below
        eps = whole[L.a:L.b].copy()
        clipped = eps < self.floor
        eps[clipped] = self.floor
        if not with_drag:
            return eps, int(clipped.sum())
        kx, kvx, ky, kvy = gas_coefficients(px, pv, pk, g.nx, g.ny, g.dx, g.dy, g.depth)
        top = L.b + L.top
        return (eps, int(clipped.sum()), kx[L.a:L.b].copy(), kvx[L.a:L.b].copy(), ky[L.a:top].copy(),
                kvy[L.a:top].copy())

    def _sent(self, cells: np.ndarray, faces: np.ndarray, owner: int, dest: int):
        """The global cell rows and y faces, of the masks `cells`, `faces`, that rank `owner` owns and
        rank `dest` does not hold (owned or halo): what owner sends dest after a step."""
        o, d = self.layouts[owner], self.layouts[dest]
        rows = np.arange(o.a, o.b)
        rows = rows[cells[o.a:o.b] & ((rows < d.off) | (rows >= d.off + d.m))]
        fcs = np.arange(o.a, o.b + o.top)
        fcs = fcs[faces[o.a:o.b + o.top] & ((fcs < d.off) | (fcs > d.off + d.m))]
        return rows, fcs

    def _sample_fields(self) -> None:
        """Step 4 of the module docstring: the rows this rank's particles sample, from their owners,
        and the particle fields on them (NaN elsewhere)."""
        g, L, me, sl = self.grid, self.layout, self.comm.rank, self.slab
        own, received = self._rows
        outgoing = {}
        for dest, rows in enumerate(received):
            if dest == me or rows is None:
                continue
            cells, faces = self._sent(*sampled_rows(rows, g.ny), me, dest)
            if cells.size or faces.size:
                outgoing[dest] = np.concatenate([a[cells - L.off].ravel() for a in (sl.p, sl.ux, sl.eps)]
                                                + [sl.uy[faces - L.off].ravel()])
        need_cells, need_faces = sampled_rows(own, g.ny)
        wanted = {owner: self._sent(need_cells, need_faces, owner, me)
                  for owner in range(self.comm.size) if owner != me}
        sizes = {owner: len(cells) * (3 * g.nx + 1) + len(faces) * g.nx
                 for owner, (cells, faces) in wanted.items() if len(cells) or len(faces)}
        incoming = self.comm.exchange(outgoing, sizes, kind="gas fields")  # the same rows both ways
        p, ux, eps = (np.full((g.ny, w), np.nan) for w in (g.nx, g.nx + 1, g.nx))
        uy = np.full((g.ny + 1, g.nx), np.nan)
        for whole, local in ((p, sl.p), (ux, sl.ux), (eps, sl.eps), (uy, sl.uy)):
            whole[L.off:L.off + len(local)] = local
        for owner, message in incoming.items():
            cells, faces = wanted[owner]
            k = 0
            for whole in (p, ux, eps):
                size = len(cells) * whole.shape[1]
                whole[cells] = message[k:k + size].reshape(-1, whole.shape[1])
                k += size
            uy[faces] = message[k:].reshape(-1, g.nx)
        gpx, gpy = np.full_like(ux, np.nan), np.full_like(uy, np.nan)
        if need_cells.any():
            where = np.flatnonzero(need_cells)
            a, b = where[0], where[-1] + 1  # >= 2 rows: a particle samples two
            _, gpx[a:b], _, gpy[a:b + 1] = particle_fields(p[a:b], ux[a:b], uy[a:b + 1], g.dx, g.dy)
        self.fields = (eps, ux, gpx, uy, gpy)

    def _gather_rows(self, own: np.ndarray, faces: bool = False) -> np.ndarray:
        """A whole-grid field on every rank from every rank's owned rows (or y faces)."""
        L, width = self.layout, own.shape[1]
        counts = [(L.owned_faces(r) if faces else L.owned_rows(r)) * width for r in range(L.size)]
        return self.comm.allgatherv(own.ravel(), counts).reshape(-1, width)
