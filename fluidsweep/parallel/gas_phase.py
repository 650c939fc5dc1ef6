"""The gas of a run on K ranks: its cell rows split over the ranks (`gas_slabs.GasSlab`), coupled to
particles that live on the DEM slabs (`simulation.ParallelSimulation`), with the serial numbers.

A gas step, collectively:
1. every rank computes K_i (eq 2-20) of its own particles from the fields, as the serial step does;
2. it sends each particle (id, x, v, R, K_i) to every gas slab whose rows it deposits into: a
   particle in cell row j reaches the cell centres and faces of rows j - 1 .. j + 1, so it goes to
   the ranks owning any of them (the halo of the deposition). Each gas rank sorts what it gets by
   id and deposits it with the serial kernels (`void_fraction`, `gas_coefficients`) onto its owned
   rows: every node sums the same particles in the same order as one rank, so the void fraction
   and the drag fields are the serial ones bit for bit (forwarding particles instead of
   reverse-summing partial halo sums, which would add the same terms in another order);
3. the slabs take the SIMPLE or PISO step (`GasSlab.step`: the serial step's numbers on any K);
4. the owned rows of p, u and eps are gathered onto every rank, which refreshes the fields the
   particles sample between gas steps (eps, u, grad p: the whole grid, a few thousand cells).
The whole-grid `state` held on every rank after each step is what the outputs and checkpoints
write; the solve itself is split.
"""

from __future__ import annotations

import numpy as np

from fluidsweep.coupling.exchange import gas_coefficients, void_fraction
from fluidsweep.coupling.gas_phase import GasPhase
from fluidsweep.errors import DecompositionError
from fluidsweep.gas.grid import GasState
from fluidsweep.parallel.gas_slabs import GasSlab, SlabLayout

MIN_ROWS = 2  # cell rows per gas slab, at least


def row_bounds(ny: int, ranks: int) -> np.ndarray:
    """Cell rows split evenly over the ranks, at least MIN_ROWS each. (Rows following the DEM slab
    faces, so that most particles deposit on their own rank, measured 4 % slower on the 20000-sphere
    bed of `bench scaling`: the gas's slab work then sits mostly on the freeboard's rank.)"""
    if ny < MIN_ROWS * ranks:
        raise DecompositionError(
            f"the gas grid has {ny} cell rows, too few for {ranks} ranks of at least {MIN_ROWS} rows "
            f"each; use at most {ny // MIN_ROWS} ranks or more rows in gas.cells")
    return np.round(np.linspace(0, ny, ranks + 1)).astype(int)


class SlabGasPhase(GasPhase):
    """GasPhase whose steps are taken by all ranks of `comm` on slabs of cell rows."""

    def __init__(self, scene, dem_dt: float, comm):
        super().__init__(scene, dem_dt)
        self.comm = comm
        self.bounds = row_bounds(self.grid.ny, comm.size)
        self.layout = SlabLayout.of(self.grid, self.bounds, comm.rank, comm.size)
        self.slab: GasSlab | None = None

    def restore(self, state: GasState) -> None:
        super().restore(state)
        self.slab = GasSlab.from_state(self.grid, state, self.comm, self.bounds)

    def start_slabs(self, ids, x, v, radius) -> np.ndarray:
        """The gas switched on (GasPhase.start) from every rank's own particles; returns their drag
        state."""
        self.state = GasState.new(self.grid, self._gather_rows(self._deposit(ids, x, v, radius)[0]),
                                  self.props.inlet_velocity)
        self.slab = GasSlab.from_state(self.grid, self.state, self.comm, self.bounds)
        self._refresh()
        return self.step_slabs(ids, x, v, radius, self.drag_state(x, v, radius)[:, 0])

    def step_slabs(self, ids, x, v, radius, k) -> np.ndarray:
        """GasPhase.step with the particles spread over the ranks (k: the drag coefficients of this
        rank's own particles); returns their new drag state."""
        eps, hits, kx, kvx, ky, kvy = self._deposit(ids, x, v, radius, k)
        self.floor_hits += int(self.comm.sum_(np.array([hits]))[0])
        self.last_report = self.slab.step(self.dt, self.props, eps, K_x=kx, K_y=ky, Kvs_x=kvx, Kvs_y=kvy,
                                          controls=self.controls)
        self.not_converged += not self.last_report.converged
        s, L = self.slab, self.layout
        p, ux, eps_new, eps_old = (self._gather_rows(a[L.rows]) for a in (s.p, s.ux, s.eps, s.eps_old))
        uy = self._gather_rows(s.uy[L.faces], faces=True)
        self.state = GasState(p, ux, uy, eps_new, eps_old, s.time, s.steps, s.iterations, s.last_iterations)
        self._refresh()
        return self.drag_state(x, v, radius)

    def _deposit(self, ids, x, v, radius, k=None):
        """Steps 1 and 2 of the module docstring: this rank's owned rows of eps (clipped at the
        floor), its clipped-cell count and, given the particles' drag coefficients k, the drag
        fields of `GasSlab.step`."""
        g, comm = self.grid, self.comm
        with_drag = k is not None
        k = np.ascontiguousarray(k) if with_drag else np.zeros(len(ids))
        row = np.clip(np.floor(x[:, 1] / g.dy).astype(np.int64), 0, g.ny - 1)
        outgoing = []
        for r in range(comm.size):
            sel = (row >= self.bounds[r] - 1) & (row <= self.bounds[r + 1])
            outgoing.append((ids[sel], x[sel], v[sel], radius[sel], k[sel]))
        parts = comm.alltoall(outgoing, kind="gas particles")
        pid, px, pv, pr, pk = (np.concatenate([p[c] for p in parts]) for c in range(5))
        order = np.argsort(pid, kind="stable")
        px, pv, pr, pk = (np.ascontiguousarray(a[order]) for a in (px, pv, pr, pk))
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

    def _gather_rows(self, own: np.ndarray, faces: bool = False) -> np.ndarray:
        """A whole-grid field on every rank from every rank's owned rows (or y faces)."""
        L, width = self.layout, own.shape[1]
        counts = [(L.owned_faces(r) if faces else L.owned_rows(r)) * width for r in range(L.size)]
        return self.comm.allgatherv(own.ravel(), counts).reshape(-1, width)
