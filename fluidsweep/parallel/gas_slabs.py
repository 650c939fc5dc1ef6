"""The gas's step on slabs of cell rows (issue 5), one slab per MPI rank: SIMPLE or PISO, as
`SimpleControls.algorithm` says, by the one compiled step of `gas.solver` (`solver.run_kernel`,
issue 12 item 6) with this rank's rows as its decomposition (`SlabLayout.slab`: a `gas.halo.Slab`
with the native MPI handles of `parallel.native`).

Rank r of K owns the cell rows [row_bounds[r], row_bounds[r + 1]) of the ny rows (each slab at least
2 rows), their u_x rows and the y faces j of its rows (face j is the bottom face of row j; the top
rank also owns the outlet face ny). Its local arrays add halo layers where a neighbour exists: one
cell row (p, eps, eps_old, u_x) on each side, one y face below and two above (the faces of the
neighbour's first row and the one over it). Local row l is global row l + off, local face l global
face l + off; the kernels run on the local arrays and give the serial numbers on the owned rows,
because every stencil of an owned point reaches one row (face) at most into the halo. Inside the
compiled step (`gas.solver`, `gas.halo`, `gas.mg_slabs`), with MPI called from numba:

- at the start: the halo rows of eps and eps_old, then the halo faces of eps_f (y), refreshed; one
  gather of the input checks and of the per-row sums of eps - eps_old and |eps - eps_old| (the
  outlet flow and the flux scale, summed in row order: the serial bits);
- momentum: the red-black sweeps of `linear.rb_half_sweep`, one colour at a time, u_x and u_y
  together (they do not couple within the sweeps), with a halo refresh after every colour;
- the outlet correction uy[ny] on the top rank (its sums lie within its top row);
- per SIMPLE iteration or PISO correction one gather of max |eps_f u_y|, the per-row sums of
  |imbalance| (the mass residual), where needed the momentum residuals and scales per row, and for
  the banded p' solve the owned rows of b' and (SIMPLE every iteration, PISO once a step) of the p'
  face coefficients: every rank then solves the whole p' system (`linear.pressure_solve`: a global
  solve, so the answer cannot depend on K). With `SimpleControls.pressure_solver` = "multigrid"
  the system is not gathered: the ranks solve it split (`gas.mg_slabs`, the serial bits), each
  getting p' on its rows and the top row (and SIMPLE gathers one flag per rank: is p' finite);
- the corrections of u, and a halo refresh of u (and of PISO's du where another neighbour part
  follows);
- the pressure reference p -= mean(p[ny-1]): every rank carries a copy of the top row of p, updated
  with the same operations as the top rank's own row, so the shift has the same bits everywhere and
  needs no broadcast per correction.

Python makes no MPI call during a step: the report and its errors (`solver.run_kernel`) are the
serial step's, and the kernel's exchanges are tallied as "gas solve" bytes (`MpiComm.tally`).

Accuracy contract: p, u_x, u_y, the iteration counts and all residuals equal the serial step's bit
for bit on any number of ranks: every field-changing operation is the serial one on the same
operands, and every global sum is `linear.row_order_sum` over per-row partial sums gathered in row
order, the order the serial kernels sum in. On one rank (`SerialComm`) the slab is `halo.whole`.

The particles' deposition onto the slabs is `parallel.gas_phase`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fluidsweep.gas.grid import GasState, Grid
from fluidsweep.gas.halo import Slab, whole
from fluidsweep.gas.solver import (
    GasProperties,
    SimpleControls,
    StepReport,
    _field,
    advance,
    check_time_step,
    run_kernel,
)


@dataclass(frozen=True)
class SlabLayout:
    """Which global rows and faces rank `rank` of `size` owns and holds (see the module docstring)."""

    nx: int
    ny: int
    rank: int
    size: int
    bounds: tuple  # row_bounds, (size + 1,)

    @classmethod
    def of(cls, grid: Grid, row_bounds, rank: int, size: int) -> SlabLayout:
        bounds = tuple(int(b) for b in row_bounds)
        if len(bounds) != size + 1 or bounds[0] != 0 or bounds[-1] != grid.ny:
            raise ValueError(f"row_bounds must run from 0 to ny = {grid.ny} in {size + 1} entries, "
                             f"got {bounds}")
        if any(b1 - b0 < 2 for b0, b1 in zip(bounds[:-1], bounds[1:], strict=True)):
            raise ValueError(f"every slab needs at least 2 cell rows, got row_bounds {bounds}")
        return cls(grid.nx, grid.ny, rank, size, bounds)

    @property
    def a(self) -> int:  # first owned row
        return self.bounds[self.rank]

    @property
    def b(self) -> int:  # one past the last owned row
        return self.bounds[self.rank + 1]

    @property
    def bottom(self) -> bool:
        return self.rank == 0

    @property
    def top(self) -> bool:
        return self.rank == self.size - 1

    @property
    def lo(self) -> int:  # halo rows below
        return 0 if self.bottom else 1

    @property
    def n(self) -> int:  # owned rows
        return self.b - self.a

    @property
    def m(self) -> int:  # local rows (owned and halo); local y faces: m + 1
        return self.n + self.lo + (0 if self.top else 1)

    @property
    def off(self) -> int:  # global index of local row (face) 0
        return self.a - self.lo

    @property
    def rows(self) -> slice:  # owned rows in the local arrays
        return slice(self.lo, self.lo + self.n)

    @property
    def faces(self) -> slice:  # owned y faces in the local arrays
        return slice(self.lo, self.lo + self.n + self.top)

    def owned_rows(self, rank: int) -> int:
        return self.bounds[rank + 1] - self.bounds[rank]

    def owned_faces(self, rank: int) -> int:
        return self.owned_rows(rank) + (rank == self.size - 1)

    def own_cells(self, field: np.ndarray) -> np.ndarray:
        """The owned rows of a whole-grid cell field (ny, nx) or x-face field (ny, nx + 1)."""
        return np.ascontiguousarray(field[self.a:self.b])

    def own_y_faces(self, field: np.ndarray) -> np.ndarray:
        """The owned faces of a whole-grid y-face field (ny + 1, nx)."""
        return np.ascontiguousarray(field[self.a:self.b + self.top])

    def local_cells(self, field: np.ndarray) -> np.ndarray:
        """Owned and halo rows of a whole-grid cell or x-face field."""
        return np.array(field[self.off:self.off + self.m], dtype=float)

    def local_y_faces(self, field: np.ndarray) -> np.ndarray:
        """Owned and halo faces of a whole-grid y-face field."""
        return np.array(field[self.off:self.off + self.m + 1], dtype=float)

    def slab(self, comm) -> Slab:
        """This rank's rows as the gas kernels' decomposition (`gas.halo.Slab`): with comm's native
        MPI handles on K > 1 ranks, none (no MPI) on one."""
        if self.size == 1:
            return whole(self.ny)
        return Slab(self.off, self.lo, self.n, self.bottom, self.top, comm.left, comm.right,
                    np.array(self.bounds, dtype=np.int64), comm.native_handles())


def _top_row(comm, layout: SlabLayout, p: np.ndarray) -> np.ndarray:
    """The top rank's top row of p, on every rank."""
    row = np.array(p[-1], dtype=float) if layout.top else np.empty(layout.nx)
    return comm.bcast_array(row, root=comm.size - 1)


class GasSlab:
    """One rank's share of the gas: p, u_x, u_y, eps, eps_old on its owned and halo rows/faces, and
    `step`, the SIMPLE or PISO step of `solver.step` done collectively by all ranks."""

    def __init__(self, grid: Grid, comm, row_bounds, p, ux, uy, eps, eps_old, time=0.0, steps=0,
                 iterations=0, last_iterations=0):
        self.grid, self.comm = grid, comm
        self.layout = SlabLayout.of(grid, row_bounds, comm.rank, comm.size)
        L = self.layout
        shapes = {"p": (L.m, grid.nx), "ux": (L.m, grid.nx + 1), "uy": (L.m + 1, grid.nx),
                  "eps": (L.m, grid.nx), "eps_old": (L.m, grid.nx)}
        for name, a in zip(shapes, (p, ux, uy, eps, eps_old), strict=True):
            if np.shape(a) != shapes[name]:
                raise ValueError(f"local {name} has shape {np.shape(a)}, rank {L.rank} needs {shapes[name]}")
        self.p, self.ux, self.uy = (np.array(a, dtype=float) for a in (p, ux, uy))
        self.eps, self.eps_old = np.array(eps, dtype=float), np.array(eps_old, dtype=float)
        self.time, self.steps = time, steps
        self.iterations, self.last_iterations = iterations, last_iterations
        self._p_top = _top_row(comm, L, self.p)
        self._slab = L.slab(comm)

    @classmethod
    def from_state(cls, grid: Grid, state: GasState, comm, row_bounds) -> GasSlab:
        """This rank's slab of a whole-grid state (which every rank holds, e.g. `GasState.new`)."""
        L = SlabLayout.of(grid, row_bounds, comm.rank, comm.size)
        return cls(grid, comm, row_bounds, L.local_cells(state.p), L.local_cells(state.ux),
                   L.local_y_faces(state.uy), L.local_cells(state.eps), L.local_cells(state.eps_old),
                   state.time, state.steps, state.iterations, state.last_iterations)

    def gather(self) -> GasState | None:
        """The whole-grid state on rank 0 (None elsewhere), from the owned rows of every rank."""
        L = self.layout
        own = (self.p[L.rows], self.ux[L.rows], self.uy[L.faces], self.eps[L.rows], self.eps_old[L.rows])
        parts = self.comm.gather(own)
        if parts is None:
            return None
        p, ux, uy, eps, eps_old = (np.concatenate([part[k] for part in parts]) for k in range(5))
        return GasState(p, ux, uy, eps, eps_old, self.time, self.steps, self.iterations, self.last_iterations)

    def step(self, dt: float, props: GasProperties, eps, eps_old=None, K_x=None, K_y=None, Kvs_x=None,
             Kvs_y=None, controls: SimpleControls | None = None) -> StepReport:
        """`solver.step` on the slabs, called by every rank with its owned part of the inputs: eps and
        eps_old (default: the slab's eps) on the owned rows (n, nx), K_x and Kvs_x on the owned rows
        (n, nx + 1), K_y and Kvs_y on the owned y faces (n, or n + 1 on the top rank, by nx). SIMPLE
        or PISO as controls.algorithm says. Every rank returns the same report; errors are raised on
        every rank."""
        controls = controls or SimpleControls()
        grid, L = self.grid, self.layout
        nx, m, n, nf = grid.nx, L.m, L.n, L.n + L.top
        rows, faces = L.rows, L.faces
        eps_l = np.zeros((m, nx))
        eps_l[rows] = _field(eps, (n, nx), "eps")
        if eps_old is None:
            eps_old_l = self.eps.copy()
        else:
            eps_old_l = np.zeros((m, nx))
            eps_old_l[rows] = _field(eps_old, (n, nx), "eps_old")
        kx, kvx = np.zeros((m, nx + 1)), np.zeros((m, nx + 1))
        ky, kvy = np.zeros((m + 1, nx)), np.zeros((m + 1, nx))
        kx[rows], kvx[rows] = _field(K_x, (n, nx + 1), "K_x"), _field(Kvs_x, (n, nx + 1), "Kvs_x")
        ky[faces], kvy[faces] = _field(K_y, (nf, nx), "K_y"), _field(Kvs_y, (nf, nx), "Kvs_y")
        inv_dt = check_time_step(dt, controls)
        ux, uy, p, p_top = self.ux.copy(), self.uy.copy(), self.p.copy(), self._p_top.copy()
        fields = (ux, uy, p, p_top, self.ux, self.uy, eps_l, eps_old_l, kx, ky, kvx, kvy)
        report, _, received = run_kernel(grid, props, controls, inv_dt, fields, self._slab, self.steps + 1)
        if self.comm.size > 1:
            self.comm.tally("gas solve", received)
        advance(self, dt, report, controls, p=p, ux=ux, uy=uy, _p_top=p_top, eps=eps_l, eps_old=eps_old_l)
        return report
