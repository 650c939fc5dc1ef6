"""The gas's step on slabs of cell rows (issue 5), one slab per MPI rank: SIMPLE or PISO, as
`SimpleControls.algorithm` says.

Rank r of K owns the cell rows [row_bounds[r], row_bounds[r + 1]) of the ny rows (each slab at least
2 rows), their u_x rows and the y faces j of its rows (face j is the bottom face of row j; the top
rank also owns the outlet face ny). Its local arrays add halo layers where a neighbour exists: one
cell row (p, eps, eps_old, u_x) on each side, one y face below and two above (the faces of the
neighbour's first row and the one over it). Local row l is global row l + off, local face l global
face l + off; the serial kernels of `fluidsweep.gas.solver` then run unchanged on the local arrays
and give the serial numbers on the owned rows, because every stencil of an owned point reaches one
row (face) at most into the halo. The step is `solver.step` with, in order:

- at the start (both algorithms, `GasSlab._begin`): the halo rows of eps and eps_old, then the halo
  faces of eps_f (y), refreshed; one gather of the input checks and of eps - eps_old, so that
  sum(eps - eps_old) and sum |eps - eps_old| (the outlet flow and the flux scale,
  `solver.global_balance`) are taken on the whole grid with the serial bits;
- momentum: the red-black sweeps of `linear.rb_gauss_seidel`, one colour at a time, u_x and u_y
  together (they do not couple within the sweeps), with a halo refresh after every colour, so that
  each colour sees exactly the values it sees on one rank (`GasSlab._sweeps`);
- the outlet correction uy[ny] on the top rank (its sums lie within its top row);
- the p' system: one allgather (`GasSlab._allgather_rows`) of the owned rows' p' face
  coefficients and b', max |eps_f u_y| and, where the step needs them, the momentum residuals and
  scales per owned row (every rank gets every rank's block, in row order): every rank then solves
  the whole p' system with `linear.PressureSolver` (a global solve, so the answer cannot depend on
  K) and updates its owned and halo p; u_x, u_y take the correction and their halos are refreshed.
  With `SimpleControls.pressure_solver` = "multigrid" the system is not gathered: the gather takes
  each owned row's sum of |imbalance| (the mass residual) instead of the imbalance and the
  coefficients, and the ranks solve it split (`gas.mg_slabs`, the serial `multigrid.mg_solve`'s
  bits: the serial step uses that solve too), each getting p' on its rows and the top row;
- the pressure reference p -= mean(p[ny-1]): every rank carries a copy of the top row of p, updated
  with the same operations as the top rank's own row, so the shift has the same bits everywhere and
  needs no broadcast per correction.

SIMPLE (`solver.simple_kernel`): per outer iteration the momentum residuals at the iterate, the
under-relaxed sweeps, the outlet, one gather (p' coefficients, b', residual rows) and the correction
with alpha_p, until the residuals are below tol.

PISO (`solver.piso_kernel`): the predictor is the sweeps above with a_P and b (no relaxation) at the
old fields and p; d and the p' coefficients are gathered once, with the first b'. Each correction
c = 0 .. correctors - 1: for c > 0 the neighbour part sum a_nb du_nb / a_P of the previous correction
du (`solver.neighbour_part_x`, `_y` on the owned rows, which reach one row into the halos of du) is
added to u, whose halos are then refreshed; the outlet; the imbalance gathered; the p' solve (one
factor for the step); u += u' and du = neighbour part + u', with the halos of u and, where another
neighbour part follows, of du refreshed; p += p'. After the last correction one gather takes the
final imbalance and the momentum residual rows of the final fields in the predictor's equations.

Accuracy contract: p, u_x, u_y, the iteration counts and all residuals equal the serial step's
(`solver.simple_kernel`, `solver.piso_kernel`) bit for bit on any number of ranks: every
field-changing operation is the serial one on the same operands, and every global sum is
`linear.row_order_sum` over whole-grid arrays or over per-row partial sums gathered in row order,
the order the serial kernels sum in. On one rank (`SerialComm`) everything is the serial step's.

The particles' deposition onto the slabs is `parallel.gas_phase`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fluidsweep.gas.grid import GasState, Grid, x_face_average, y_face_average
from fluidsweep.gas.halo import Slab, whole
from fluidsweep.gas.linear import PressureSolver, rb_half_sweep, residual_rows, row_order_sum
from fluidsweep.gas.mg_slabs import SlabMultigrid
from fluidsweep.gas.multigrid import row_sums
from fluidsweep.gas.solver import (
    GasDiverged,
    GasNotConverged,
    GasProperties,
    SimpleControls,
    StepReport,
    _field,
    add_pressure_force,
    advance,
    check_time_step,
    correction_factors,
    global_balance,
    mass_fluxes,
    mass_imbalance,
    neighbour_part_x,
    neighbour_part_y,
    outlet_velocity,
    run_kernel,
    ux_coefficients,
    uy_coefficients,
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


def _allgather_blocks(comm, send: np.ndarray, counts: list) -> list:
    """Every rank's float block (counts[r] values from rank r), in rank order, on every rank."""
    if comm.size == 1:
        return [send]
    recv = comm.allgatherv(send, counts, kind="gas solve")
    return np.split(recv, np.cumsum(counts)[:-1])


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
        self._bounds = row_bounds
        self._slab = L.slab(comm)
        self._multigrid = None  # the split p' solve (`mg_slabs`), made at its first use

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

    def exchange(self, rows=(), faces=()) -> None:
        """Halo refresh: the halo rows of the cell / x-face fields `rows` and the halo faces of the
        y-face fields `faces` get the neighbours' owned values (one message each way)."""
        if self.comm.size == 1:
            return
        L = self.layout
        first, last = L.lo, L.lo + L.n - 1
        to_left = np.concatenate([a[first].ravel() for a in rows]
                                 + [a[first:first + 2].ravel() for a in faces])
        to_right = np.concatenate([a[last].ravel() for a in rows] + [a[last].ravel() for a in faces])
        from_left, from_right = np.empty(to_right.size), np.empty(to_left.size)
        self.comm.shift(to_left, to_right, from_left, from_right, kind="gas solve")
        if not L.bottom:
            k = 0
            for a in (*rows, *faces):
                a[0] = from_left[k:k + a.shape[1]]
                k += a.shape[1]
        if not L.top:
            k = 0
            for a in rows:
                a[-1] = from_right[k:k + a.shape[1]]
                k += a.shape[1]
            for a in faces:
                a[-2:] = from_right[k:k + 2 * a.shape[1]].reshape(2, -1)
                k += 2 * a.shape[1]

    def step(self, dt: float, props: GasProperties, eps, eps_old=None, K_x=None, K_y=None, Kvs_x=None,
             Kvs_y=None, controls: SimpleControls | None = None) -> StepReport:
        """`solver.step` on the slabs, called by every rank with its owned part of the inputs: eps and
        eps_old (default: the slab's eps) on the owned rows (n, nx), K_x and Kvs_x on the owned rows
        (n, nx + 1), K_y and Kvs_y on the owned y faces (n, or n + 1 on the top rank, by nx). SIMPLE
        or PISO as controls.algorithm says. Every rank returns the same report; errors are raised on
        every rank."""
        controls = controls or SimpleControls()
        if controls.pressure_solver == "banded" or self.comm.size == 1:
            return self._compiled_step(dt, props, eps, eps_old, K_x, K_y, Kvs_x, Kvs_y, controls)
        s = self._begin(dt, props, eps, eps_old, K_x, K_y, Kvs_x, Kvs_y)
        take = self._piso if controls.algorithm == "piso" else self._simple
        converged, history = take(s, controls)
        return self._finish(s, dt, controls, converged, history)

    def _compiled_step(self, dt, props, eps, eps_old, K_x, K_y, Kvs_x, Kvs_y, controls) -> StepReport:
        """`solver.run_kernel` on this rank's local arrays: the inputs' owned rows placed in them (the
        kernel refreshes their halos), the new fields and counters kept."""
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

    def _begin(self, dt, props, eps, eps_old, K_x, K_y, Kvs_x, Kvs_y) -> _Step:
        """The start of either step: the inputs checked and given their halos, one gather of the
        checks and of eps - eps_old, the face void fractions and the boundary values."""
        grid, L = self.grid, self.layout
        nx, m, n, nf = grid.nx, L.m, L.n, L.n + L.top
        rows, faces = L.rows, L.faces
        eps_l = np.empty((m, nx))
        eps_l[rows] = _field(eps, (n, nx), "eps")
        if eps_old is None:
            eps_old_l = self.eps.copy()  # its halo rows are current
            self.exchange(rows=(eps_l,))
        else:
            eps_old_l = np.empty((m, nx))
            eps_old_l[rows] = _field(eps_old, (n, nx), "eps_old")
            self.exchange(rows=(eps_l, eps_old_l))
        kx, kvx = np.zeros((m, nx + 1)), np.zeros((m, nx + 1))
        ky, kvy = np.zeros((m + 1, nx)), np.zeros((m + 1, nx))
        kx[rows], kvx[rows] = _field(K_x, (n, nx + 1), "K_x"), _field(Kvs_x, (n, nx + 1), "Kvs_x")
        ky[faces], kvy[faces] = _field(K_y, (nf, nx), "K_y"), _field(Kvs_y, (nf, nx), "Kvs_y")
        if not dt > 0:
            raise ValueError(f"gas time step must be positive, got {dt}")
        own_eps, own_old = eps_l[rows], eps_old_l[rows]
        bad_eps = not (np.all(own_eps > 0) and np.all(own_eps <= 1) and np.all(own_old > 0)
                       and np.all(own_old <= 1))
        bad_k = bool(np.any(kx < 0) or np.any(ky < 0))
        # One gather: the input checks and eps - eps_old of the whole grid (serial sums, serial bits).
        heads, (d_eps,) = self._allgather_rows([bad_eps, bad_k], cells=(own_eps - own_old,))
        if heads[:, 0].any():
            raise ValueError("void fractions must lie in (0, 1]")
        if heads[:, 1].any():
            raise ValueError("drag coefficients K must be >= 0")

        inv_dt = 0.0 if math.isinf(dt) else 1.0 / dt
        ex, ey = x_face_average(eps_l), y_face_average(eps_l)
        self.exchange(faces=(ey,))  # eps_f on the halo face below needs eps two rows down
        ux, uy = self.ux.copy(), self.uy.copy()
        ux[:, 0] = ux[:, -1] = 0.0
        if L.bottom:
            uy[0] = props.inlet_velocity / ey[0]
        outflow, flux_ref = global_balance(d_eps, props.density, inv_dt, props.inlet_velocity,
                                           grid.cell_volume, grid.width * grid.depth)
        return _Step(props, inv_dt, eps_l, eps_old_l, ex, ey, x_face_average(eps_old_l),
                     y_face_average(eps_old_l), kx, ky, kvx, kvy, ux, uy, self.p.copy(), self._p_top.copy(),
                     outflow, ey[-1] * (grid.dx * grid.depth), flux_ref)

    def _simple(self, s: _Step, controls: SimpleControls):
        """The SIMPLE iterations (`solver.simple_kernel`): (converged, residual history)."""
        L, rows, faces = self.layout, self.layout.rows, self.layout.faces
        alpha_u = controls.alpha_u
        history = []
        pressure = self._pressure(controls)  # as in solver.step: the same systems give the same bits
        for it in range(1, controls.max_iter + 1):
            cx, cy, bx, by = self._momentum_equations(s)
            rows_x, rows_y = self._residual_rows(s, cx, cy, bx, by)
            apx, apy = cx[4] / alpha_u, cy[4] / alpha_u
            self._sweeps(s, cx, cy, apx, apy, bx + (1 - alpha_u) * apx * s.ux,
                         by + (1 - alpha_u) * apy * s.uy, controls.momentum_sweeps)
            if L.top:
                outlet_velocity(s.uy, s.out_area, s.outflow)

            d_x, d_y, c_x, c_y = self._correction_factors(s, apx, apy)
            imbalance, vmax = self._imbalance(s)
            split = pressure is self._multigrid
            cells, fcs = (self._imbalance_rows(imbalance, split), rows_x[:, rows].T), (rows_y[:, faces].T,)
            heads, whole = self._allgather_rows([vmax], cells=cells + (() if split else (c_x,)),
                                                faces=fcs + (() if split else (c_y,)))
            if split:
                (imb, res_x, res_y), system = whole, ()
            else:
                imb, res_x, c_x_all, res_y, c_y_all = whole
                system = (c_x_all, c_y_all)
            r_mass = self._mass_residual(s, imb, heads)
            r_x, r_y = _momentum_residuals(res_x, res_y)
            history.append((r_mass, r_x, r_y))
            if split:
                pressure.setup(c_x, c_y)
            p_corr, p_top = self._solve(pressure, system, imbalance, imb)
            if not (all(map(math.isfinite, (r_mass, r_x, r_y))) and np.all(np.isfinite(p_corr))):
                raise GasDiverged(f"gas fields not finite at SIMPLE iteration {it} of step {self.steps + 1}")
            dux, duy = self._velocity_corrections(d_x, d_y, p_corr)
            s.ux[:, 1:-1] += dux
            s.uy[1:-1] += duy
            self.exchange(rows=(s.ux,), faces=(s.uy,))
            self._correct_pressure(s, p_corr, p_top, controls.alpha_p)
            if max(r_mass, r_x, r_y) < controls.tol:
                return True, history
        return False, history

    def _piso(self, s: _Step, controls: SimpleControls):
        """The PISO step (`solver.piso_kernel`): (converged, residual history). Beyond SIMPLE's
        exchanges, the corrections du get their halos after each correction that the neighbour part
        follows, and u after each neighbour part."""
        L, rows, faces = self.layout, self.layout.rows, self.layout.faces
        correctors = controls.correctors
        cx, cy, bx, by = self._momentum_equations(s)
        self._sweeps(s, cx, cy, cx[4], cy[4], bx, by, controls.momentum_sweeps)  # the predictor
        d_x, d_y, c_x, c_y = self._correction_factors(s, cx[4], cy[4])
        du_x, nb_x = np.zeros_like(s.ux), np.zeros_like(s.ux)
        du_y, nb_y = np.zeros_like(s.uy), np.zeros_like(s.uy)
        xj0, xj1, yj0, yj1 = self._unknown_rows()
        history = np.zeros((correctors + 1, 3))
        pressure = self._pressure(controls)
        split = pressure is self._multigrid
        if split:  # one hierarchy for the step's corrections
            pressure.setup(c_x, c_y)
        for c in range(correctors + 1):
            if 0 < c < correctors:  # the neighbour part of the previous correction du (Jacobi)
                neighbour_part_x(nb_x, du_x, *cx[:5], xj0, xj1)
                neighbour_part_y(nb_y, du_y, *cy[:5], yj0, yj1)
                s.ux += nb_x
                s.uy += nb_y
                self.exchange(rows=(s.ux,), faces=(s.uy,))
            if c < correctors and L.top:
                outlet_velocity(s.uy, s.out_area, s.outflow)
            imbalance, vmax = self._imbalance(s)
            cells, fcs = (self._imbalance_rows(imbalance, split),), ()
            if c == 0 and not split:  # the p' matrix: d does not change within the step
                cells, fcs = (cells[0], c_x), (c_y,)
            elif c == correctors:  # the splitting error: final fields in the predictor's equations
                rows_x, rows_y = self._residual_rows(s, cx, cy, *self._pressure_force(s, cx, cy))
                cells, fcs = (cells[0], rows_x[:, rows].T), (rows_y[:, faces].T,)
            heads, whole = self._allgather_rows([vmax], cells=cells, faces=fcs)
            history[c, 0] = self._mass_residual(s, whole[0], heads)
            if not math.isfinite(history[c, 0]):
                raise GasDiverged(f"gas fields not finite at PISO correction {c} of step {self.steps + 1}")
            if c == correctors:
                history[c, 1:] = _momentum_residuals(whole[1], whole[2])
                break
            if c == 0 and not split:
                c_x, c_y = whole[1], whole[2]
            p_corr, p_top = self._solve(pressure, (c_x, c_y), imbalance, whole[0])
            dux, duy = self._velocity_corrections(d_x, d_y, p_corr)
            s.ux[:, 1:-1] += dux
            du_x[:, 1:-1] = nb_x[:, 1:-1] + dux
            s.uy[1:-1] += duy
            du_y[1:-1] = nb_y[1:-1] + duy
            more = c + 1 < correctors
            self.exchange(rows=(s.ux, du_x) if more else (s.ux,), faces=(s.uy, du_y) if more else (s.uy,))
            self._correct_pressure(s, p_corr, p_top, 1.0)
        return bool(history[correctors, 0] < 1e-9), [tuple(map(float, h)) for h in history]

    def _finish(self, s: _Step, dt: float, controls: SimpleControls, converged: bool, history: list):
        """The end of either step: the finite check on every rank, the report, the new state."""
        finite = np.all(np.isfinite(s.p)) and np.all(np.isfinite(s.ux)) and np.all(np.isfinite(s.uy))
        if self.comm.max_(np.array([0.0 if finite else 1.0]))[0] > 0:
            raise GasDiverged(f"gas fields not finite after step {self.steps + 1}")
        it = len(history) if controls.algorithm == "simple" else controls.correctors
        report = StepReport(converged, it, *history[-1], controls.tol, history)
        self.p, self.ux, self.uy, self._p_top = s.p, s.ux, s.uy, s.p_top
        self.eps, self.eps_old = s.eps, s.eps_old
        self.time += 0.0 if math.isinf(dt) else dt
        self.steps += 1
        self.iterations += it
        self.last_iterations = it
        if not converged and controls.raise_on_failure:
            raise GasNotConverged(report.message)
        return report

    def _unknown_rows(self):
        """The unknowns' rows in the local frame: u_x on the owned rows, u_y on the owned interior
        faces (xj0, xj1, yj0, yj1)."""
        L = self.layout
        return L.lo, L.lo + L.n, L.lo + L.bottom, L.lo + L.n

    def _momentum_equations(self, s: _Step):
        """The coefficients of u_x and u_y at the current fields (the tuples of `ux_coefficients`,
        `uy_coefficients`) and their sources with the pressure force of the current p."""
        g, rho = self.grid, s.props.density
        fx, fy = mass_fluxes(s.ux, s.uy, s.ex, s.ey, rho, g.dy * g.depth, g.dx * g.depth)
        cx = ux_coefficients(self.ux, fx, fy, s.eps, s.ex_old, s.kx, s.kvx, s.props.viscosity,
                             rho * s.inv_dt, g.dx, g.dy, g.depth)
        cy = uy_coefficients(self.uy, fx, fy, s.eps, s.ey, s.ey_old, s.ky, s.kvy, s.props.viscosity,
                             rho * s.inv_dt, rho * s.props.gravity, g.dx, g.dy, g.depth)
        return (cx, cy, *self._pressure_force(s, cx, cy))

    def _pressure_force(self, s: _Step, cx, cy):
        """The sources b of cx, cy with the pressure force of the current p added (new arrays)."""
        g = self.grid
        bx, by = cx[5].copy(), cy[5].copy()
        add_pressure_force(bx, by, s.p, s.ex, s.ey, g.dy * g.depth, g.dx * g.depth)
        return bx, by

    def _residual_rows(self, s: _Step, cx, cy, bx, by):
        """Momentum residuals and scales per local row of u_x (2, m) and y face (2, m + 1)."""
        xj0, xj1, yj0, yj1 = self._unknown_rows()
        rows_x, rows_y = np.zeros((2, self.layout.m)), np.zeros((2, self.layout.m + 1))
        residual_rows(s.ux, *cx[:5], bx, xj0, xj1, 1, self.grid.nx, rows_x[0], rows_x[1])
        residual_rows(s.uy, *cy[:5], by, yj0, yj1, 0, self.grid.nx, rows_y[0], rows_y[1])
        return rows_x, rows_y

    def _sweeps(self, s: _Step, cx, cy, apx, apy, bx, by, sweeps: int) -> None:
        """The red-black sweeps of `linear.rb_gauss_seidel` with diagonals apx, apy and sources bx, by,
        u_x and u_y together, one colour at a time, with a halo refresh after every colour."""
        xj0, xj1, yj0, yj1 = self._unknown_rows()
        nx, off = self.grid.nx, self.layout.off
        for _ in range(sweeps):
            for colour in range(2):
                rb_half_sweep(s.ux, *cx[:4], apx, bx, xj0, xj1, 1, nx, (colour + off) & 1)
                rb_half_sweep(s.uy, *cy[:4], apy, by, yj0, yj1, 0, nx, (colour + off) & 1)
                self.exchange(rows=(s.ux,), faces=(s.uy,))

    def _correction_factors(self, s: _Step, apx, apy):
        """d_x, d_y of the velocity correction (local) and the p' face coefficients rho eps_f A d of
        the owned rows and faces."""
        g, L = self.grid, self.layout
        ax, ay = g.dy * g.depth, g.dx * g.depth
        d_x, d_y = np.zeros((L.m, g.nx + 1)), np.zeros((L.m + 1, g.nx))
        correction_factors(d_x, d_y, s.ex, s.ey, apx, apy, ax, ay)
        rho = s.props.density
        return d_x, d_y, rho * s.ex[L.rows] * ax * d_x[L.rows], rho * s.ey[L.faces] * ay * d_y[L.faces]

    def _imbalance(self, s: _Step):
        """The mass imbalance per local cell and max |eps_f u_y| over the owned faces."""
        g = self.grid
        fx, fy = mass_fluxes(s.ux, s.uy, s.ex, s.ey, s.props.density, g.dy * g.depth, g.dx * g.depth)
        imbalance = mass_imbalance(fx, fy, s.eps, s.eps_old, s.props.density * s.inv_dt, g.cell_volume)
        faces = self.layout.faces
        return imbalance, np.max(np.abs(s.ey[faces] * s.uy[faces]))

    def _pressure(self, controls: SimpleControls):
        """The p' solver of a step: `linear.PressureSolver` of the gathered system (banded), or the
        split multigrid (`mg_slabs.SlabMultigrid`, kept between steps)."""
        if controls.pressure_solver == "banded":
            return PressureSolver()
        if self._multigrid is None:
            self._multigrid = SlabMultigrid(self.comm, self._bounds, self.grid.ny, self.grid.nx)
        return self._multigrid

    def _imbalance_rows(self, imbalance: np.ndarray, split: bool) -> np.ndarray:
        """What the gather takes of the imbalance: its owned rows (the banded solve needs them all),
        or only each owned row's sum of |imbalance| (n, 1), which the mass residual needs."""
        L = self.layout
        if not split:
            return imbalance[L.rows]
        sums = np.zeros(L.m)
        row_sums(np.abs(imbalance), sums, L.lo, L.lo + L.n)
        return sums[L.rows, None]

    def _solve(self, pressure, system, imbalance: np.ndarray, imb: np.ndarray):
        """p' on the local rows and its top row (every rank's copy) from the gathered system (banded:
        the whole c_x, c_y and imbalance imb) or the split one (multigrid: the local imbalance)."""
        L = self.layout
        if pressure is self._multigrid:
            p_corr, top, _, _ = pressure.solve(-imbalance[L.rows])
            return p_corr, top
        p_corr = pressure.solve(*system, -imb)
        return p_corr[L.off:L.off + L.m], p_corr[-1]

    def _mass_residual(self, s: _Step, imb: np.ndarray, heads: np.ndarray) -> float:
        """The normalised mass residual of the whole-grid imbalance (or its rows' sums of |imbalance|);
        heads[:, 0] every rank's max |eps_f u_y|."""
        g = self.grid
        flux_scale = max(s.flux_ref, s.props.density * float(heads[:, 0].max()) * g.width * g.depth)
        return row_order_sum(np.abs(imb)) / flux_scale

    def _velocity_corrections(self, d_x, d_y, pc):
        """u' = d (p'_P - p'_N) on the interior x faces and y faces of the local frame (p' on its rows)."""
        return d_x[:, 1:-1] * (pc[:, :-1] - pc[:, 1:]), d_y[1:-1] * (pc[:-1] - pc[1:])

    def _correct_pressure(self, s: _Step, p_corr, p_top, alpha: float) -> None:
        """p += alpha p' (p' on the local rows, p_top its top row) and the reference
        p -= mean(p[ny - 1]), from the copy of the top row every rank keeps (the same bits
        everywhere)."""
        s.p += alpha * p_corr
        s.p_top += alpha * p_top
        shift = row_order_sum(s.p_top) / self.grid.nx
        s.p -= shift
        s.p_top -= shift

    def _allgather_rows(self, head, cells=(), faces=()):
        """One allgather of a few floats `head` and the owned parts of per-row fields: `cells` with
        the owned rows along axis 0, `faces` with the owned y faces. Returns every rank's head
        (K, len(head)) and the whole-grid arrays, rows in order (cells first, then faces)."""
        L = self.layout
        parts = (*cells, *faces)
        widths = [a.shape[1] for a in parts]
        send = np.concatenate([np.asarray(head, dtype=float)] + [np.ravel(a) for a in parts])

        def sizes(r):
            return [(L.owned_rows(r) if k < len(cells) else L.owned_faces(r)) * w
                    for k, w in enumerate(widths)]

        blocks = _allgather_blocks(self.comm, send, [len(head) + sum(sizes(r)) for r in range(L.size)])
        heads = np.array([blk[:len(head)] for blk in blocks])
        split = [np.split(blk[len(head):], np.cumsum(sizes(r))[:-1]) for r, blk in enumerate(blocks)]
        whole = [np.concatenate([split[r][k].reshape(-1, w) for r in range(L.size)])
                 for k, w in enumerate(widths)]
        return heads, whole


@dataclass
class _Step:
    """What one gas step works on, set up by `GasSlab._begin`: the local fields with their halos
    (ux, uy, p and the top row of p are updated in place) and the step's constants."""

    props: GasProperties
    inv_dt: float
    eps: np.ndarray
    eps_old: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    ex_old: np.ndarray
    ey_old: np.ndarray
    kx: np.ndarray
    ky: np.ndarray
    kvx: np.ndarray
    kvy: np.ndarray
    ux: np.ndarray
    uy: np.ndarray
    p: np.ndarray
    p_top: np.ndarray
    outflow: float
    out_area: np.ndarray
    flux_ref: float


def _momentum_residuals(res_x: np.ndarray, res_y: np.ndarray):
    """The normalised u_x and u_y residuals from the gathered per-row residuals and scales, (ny, 2)
    and (ny + 1, 2), summed in row order as `solver.simple_kernel` does."""
    col = [np.ascontiguousarray(a[:, k]) for a in (res_x, res_y) for k in (0, 1)]
    scale = max(row_order_sum(col[1]) + row_order_sum(col[3]), 1e-300)
    return row_order_sum(col[0]) / scale, row_order_sum(col[2]) / scale
