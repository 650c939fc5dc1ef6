"""The gas's SIMPLE step on slabs of cell rows (issue 5), one slab per MPI rank.

Rank r of K owns the cell rows [row_bounds[r], row_bounds[r + 1]) of the ny rows (each slab at least
2 rows), their u_x rows and the y faces j of its rows (face j is the bottom face of row j; the top
rank also owns the outlet face ny). Its local arrays add halo layers where a neighbour exists: one
cell row (p, eps, eps_old, u_x) on each side, one y face below and two above (the faces of the
neighbour's first row and the one over it). Local row l is global row l + off, local face l global
face l + off; the serial kernels of `fluidsweep.gas.solver` then run unchanged on the local arrays
and give the serial numbers on the owned rows, because every stencil of an owned point reaches one
row (face) at most into the halo. The step is `solver.step` with, in order:

- at the start: the halo rows of eps and eps_old, then the halo faces of eps_f (y), refreshed;
  sum(eps - eps_old) and sum |eps - eps_old| (the outlet flow and the flux scale) taken on the
  gathered whole grid, so they have the serial bits;
- momentum: the red-black sweeps of `linear.rb_gauss_seidel`, one colour at a time, u_x and u_y
  together (they do not couple within the sweeps), with a halo refresh after every colour, so that
  each colour sees exactly the values it sees on one rank;
- the outlet correction uy[ny] on the top rank (its sums lie within its top row);
- one gather per SIMPLE iteration of the p' face coefficients and b' of the owned rows, the
  momentum residuals and scales per owned row and max |eps_f u_y| (every rank gets every rank's
  block): every rank then solves the whole p' system with `linear.PressureSolver` (a global solve,
  so the answer cannot depend on K) and updates its owned and halo p; u_x, u_y take the correction
  and their halos are refreshed;
- the pressure reference p -= mean(p[ny-1]): every rank carries a copy of the top row of p, updated
  with the same operations as the top rank's own row, so the shift has the same bits everywhere and
  needs no broadcast per iteration.

Accuracy contract: p, u_x, u_y, the iteration counts and all residuals equal the serial step's
(`solver.simple_kernel`) bit for bit on any number of ranks: every field-changing operation is the
serial one on the same operands, and every global sum is `linear.row_order_sum` over whole-grid
arrays or over per-row partial sums gathered in row order, the order the serial kernel sums in. On
one rank (`SerialComm`) everything is the serial step's.

The particles' deposition onto the slabs is `parallel.gas_phase`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fluidsweep.gas.grid import GasState, Grid, x_face_average, y_face_average
from fluidsweep.gas.linear import PressureSolver, rb_half_sweep, residual_rows, row_order_sum
from fluidsweep.gas.solver import (
    GasDiverged,
    GasNotConverged,
    GasProperties,
    SimpleControls,
    StepReport,
    _field,
    mass_fluxes,
    mass_imbalance,
    outlet_velocity,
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
    `step`, the SIMPLE step of `solver.step` done collectively by all ranks."""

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
        (n, nx + 1), K_y and Kvs_y on the owned y faces (n, or n + 1 on the top rank, by nx). Every
        rank returns the same report; errors are raised on every rank."""
        controls = controls or SimpleControls()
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
        send = np.concatenate(([bad_eps, bad_k], (own_eps - own_old).ravel()))
        blocks = _allgather_blocks(self.comm, send, [2 + L.owned_rows(r) * nx for r in range(L.size)])
        if any(blk[0] for blk in blocks):
            raise ValueError("void fractions must lie in (0, 1]")
        if any(blk[1] for blk in blocks):
            raise ValueError("drag coefficients K must be >= 0")
        d_eps = np.concatenate([blk[2:] for blk in blocks]).reshape(grid.ny, nx)

        rho, mu = props.density, props.viscosity
        inv_dt = 0.0 if math.isinf(dt) else 1.0 / dt
        dx, dy, depth, vol = grid.dx, grid.dy, grid.depth, grid.cell_volume
        ax, ay = dy * depth, dx * depth
        ex, ey = x_face_average(eps_l), y_face_average(eps_l)
        ex_old, ey_old = x_face_average(eps_old_l), y_face_average(eps_old_l)
        self.exchange(faces=(ey,))  # eps_f on the halo face below needs eps two rows down
        ux_old, uy_old = self.ux, self.uy

        ux, uy, p, p_top = self.ux.copy(), self.uy.copy(), self.p.copy(), self._p_top.copy()
        ux[:, 0] = ux[:, -1] = 0.0
        if L.bottom:
            uy[0] = props.inlet_velocity / ey[0]
        inflow = props.inlet_velocity * grid.width * depth
        outflow = inflow - row_order_sum(d_eps) * vol * inv_dt
        out_area = ey[-1] * ay
        flux_ref = rho * max(abs(inflow), row_order_sum(np.abs(d_eps)) * vol * inv_dt, 1e-300)

        # Unknown rows in the local frame: u_x on the owned rows, u_y on the owned interior faces.
        xj0, xj1 = L.lo, L.lo + n
        yj0, yj1 = L.lo + L.bottom, L.lo + n
        counts = [1 + L.owned_rows(r) * (2 * nx + 3) + L.owned_faces(r) * (nx + 2) for r in range(L.size)]
        rows_x, rows_y = np.zeros((2, m)), np.zeros((2, m + 1))
        alpha_u, alpha_p = controls.alpha_u, controls.alpha_p
        history = []
        converged = False
        pressure = PressureSolver()  # as in solver.step: the same systems give the same bits
        for it in range(1, controls.max_iter + 1):
            fx, fy = mass_fluxes(ux, uy, ex, ey, rho, ax, ay)
            cx = ux_coefficients(ux_old, fx, fy, eps_l, ex_old, kx, kvx, mu, rho * inv_dt, dx, dy, depth)
            cy = uy_coefficients(uy_old, fx, fy, eps_l, ey, ey_old, ky, kvy, mu, rho * inv_dt,
                                 rho * props.gravity, dx, dy, depth)
            bx = cx[5].copy()
            bx[:, 1:-1] += ex[:, 1:-1] * (p[:, :-1] - p[:, 1:]) * ax
            by = cy[5].copy()
            by[1:-1] += ey[1:-1] * (p[:-1] - p[1:]) * ay
            residual_rows(ux, *cx[:5], bx, xj0, xj1, 1, nx, rows_x[0], rows_x[1])
            residual_rows(uy, *cy[:5], by, yj0, yj1, 0, nx, rows_y[0], rows_y[1])

            apx, apy = cx[4] / alpha_u, cy[4] / alpha_u
            bx_relaxed = bx + (1 - alpha_u) * apx * ux
            by_relaxed = by + (1 - alpha_u) * apy * uy
            for _ in range(controls.momentum_sweeps):
                for colour in range(2):
                    rb_half_sweep(ux, *cx[:4], apx, bx_relaxed, xj0, xj1, 1, nx, (colour + L.off) & 1)
                    rb_half_sweep(uy, *cy[:4], apy, by_relaxed, yj0, yj1, 0, nx, (colour + L.off) & 1)
                    self.exchange(rows=(ux,), faces=(uy,))
            if L.top:
                outlet_velocity(uy, out_area, outflow)

            d_x = np.zeros((m, nx + 1))
            d_x[:, 1:-1] = ex[:, 1:-1] * ax / apx[:, 1:-1]
            d_y = np.zeros((m + 1, nx))
            d_y[1:-1] = ey[1:-1] * ay / apy[1:-1]
            fx, fy = mass_fluxes(ux, uy, ex, ey, rho, ax, ay)
            imbalance = mass_imbalance(fx, fy, eps_l, eps_old_l, rho * inv_dt, vol)
            send = np.concatenate(([np.max(np.abs(ey[faces] * uy[faces]))], rows_x[:, rows].ravel(),
                                   rows_y[:, faces].ravel(), (rho * ex[rows] * ax * d_x[rows]).ravel(),
                                   imbalance[rows].ravel(), (rho * ey[faces] * ay * d_y[faces]).ravel()))
            c_x, imb, c_y, res_rows_x, res_rows_y, vmax = self._whole_system(
                _allgather_blocks(self.comm, send, counts))
            res_x, scale_x = row_order_sum(res_rows_x[0]), row_order_sum(res_rows_x[1])
            res_y, scale_y = row_order_sum(res_rows_y[0]), row_order_sum(res_rows_y[1])
            scale = max(scale_x + scale_y, 1e-300)
            flux_scale = max(flux_ref, rho * vmax * grid.width * depth)
            r_mass = row_order_sum(np.abs(imb)) / flux_scale
            r_x, r_y = res_x / scale, res_y / scale
            history.append((r_mass, r_x, r_y))
            p_corr = pressure.solve(c_x, c_y, -imb)
            if not (all(map(math.isfinite, (r_mass, r_x, r_y))) and np.all(np.isfinite(p_corr))):
                raise GasDiverged(f"gas fields not finite at SIMPLE iteration {it} of step {self.steps + 1}")
            pc = p_corr[L.off:L.off + m]
            ux[:, 1:-1] += d_x[:, 1:-1] * (pc[:, :-1] - pc[:, 1:])
            uy[1:-1] += d_y[1:-1] * (pc[:-1] - pc[1:])
            self.exchange(rows=(ux,), faces=(uy,))
            p += alpha_p * pc
            p_top += alpha_p * p_corr[-1]
            shift = row_order_sum(p_top) / nx
            p -= shift
            p_top -= shift
            if max(r_mass, r_x, r_y) < controls.tol:
                converged = True
                break

        finite = np.all(np.isfinite(p)) and np.all(np.isfinite(ux)) and np.all(np.isfinite(uy))
        if self.comm.max_(np.array([0.0 if finite else 1.0]))[0] > 0:
            raise GasDiverged(f"gas fields not finite after step {self.steps + 1}")
        report = StepReport(converged, it, r_mass, r_x, r_y, controls.tol, history)
        self.p, self.ux, self.uy, self._p_top = p, ux, uy, p_top
        self.eps, self.eps_old = eps_l, eps_old_l
        self.time += 0.0 if math.isinf(dt) else dt
        self.steps += 1
        self.iterations += it
        self.last_iterations = it
        if not converged and controls.raise_on_failure:
            raise GasNotConverged(report.message)
        return report

    def _whole_system(self, blocks: list):
        """The per-iteration gather unpacked into whole-grid arrays, rows in order: the p'
        coefficients c_x, c_y and mass imbalance, the momentum residuals and scales per row of u_x
        (2, ny) and of u_y faces (2, ny + 1), and the global max |eps_f u_y|."""
        L, nx = self.layout, self.grid.nx
        c_x, imb, c_y, res_x, res_y = [], [], [], [], []
        vmax = 0.0
        for r, blk in enumerate(blocks):
            nr, nf = L.owned_rows(r), L.owned_faces(r)
            vmax = max(vmax, blk[0])
            parts = np.split(blk[1:], np.cumsum([2 * nr, 2 * nf, nr * (nx + 1), nr * nx]))
            res_x.append(parts[0].reshape(2, nr))
            res_y.append(parts[1].reshape(2, nf))
            c_x.append(parts[2].reshape(nr, nx + 1))
            imb.append(parts[3].reshape(nr, nx))
            c_y.append(parts[4].reshape(nf, nx))
        return (np.concatenate(c_x), np.concatenate(imb), np.concatenate(c_y),
                np.concatenate(res_x, axis=1), np.concatenate(res_y, axis=1), float(vmax))
