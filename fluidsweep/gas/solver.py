"""One implicit time step of the volume-averaged gas (PHYSICS.md 7; thesis eqs 2-27, 2-28, 3-9 to 3-36).

Equations (rho and mu constant, gravity g along -y; Kuipers/Hoomans "model A"):

    d(eps)/dt + div(eps u) = 0                                                     (2-27)
    d(eps rho u)/dt + div(eps rho u u) = -eps grad p - K (u - v_s) + div(eps mu grad u) + eps rho g   (2-28)

u is the interstitial gas velocity, K >= 0 the drag coefficient per unit volume (N s/m^4; beta of
eqs 2-21/2-22 when the coupling supplies it) and v_s the solids velocity. The viscous term is the
Laplacian form div(eps mu grad u) (the thesis' -div(eps tau_g) without the transpose and dilatation
parts of tau_g; both vanish for eps = 1 and div u = 0).

Discretisation (finite volumes on the staggered grid of `grid.py`, cell volume V = dx dy T):
- Continuity per cell: rho (eps - eps_old) V/dt + sum of outward face mass fluxes F = 0, with
  F = rho eps_f u A, eps_f the mean of the two cells beside the face.
- Momentum per velocity control volume (centred on its face, spanning two half cells), eq 3-9:
  convection by first-order upwind in conservative form with the face mass fluxes (a velocity CV's
  face flux is the mean of the two cell-face fluxes it straddles, so a velocity CV's mass balance is
  the mean of its two cells'), central diffusion with eps at the CV face (the cell value, or the mean
  of the four cells at a corner), backward Euler. The diagonal is written as Patankar's
  a_P = sum a_nb + rho eps_old V/dt + K V (eq 3-16), which equals the conservative form's diagonal
  wherever the CV's mass balance holds, i.e. at convergence, and stays positive during iterations.
  Pressure force -eps_f (p_N - p_P) A; drag -K V u on the diagonal and K v_s V in the source
  (semi-implicit, PHYSICS.md 7); gravity -eps_f rho g V on u_y.
- SIMPLE (eqs 3-17 to 3-36) with momentum under-relaxation alpha_u (d = eps_f A alpha_u / a_P) and
  pressure under-relaxation alpha_p (p += alpha_p p'); velocities take the full correction, so after
  every iteration each cell's mass balance holds to the precision of the p' solve (a direct solve,
  then CG to 1e-10 of b' preconditioned with its factor: `linear.pressure_solve`).
- Stopping rule: stop after the iteration in which all three normalised residuals are below `tol`
  (or at `max_iter`, reported as not converged). Mass: sum over cells of |mass imbalance of u*|
  divided by the largest of the inflow, the summed |rate of change of gas mass| of the cells and
  rho max|eps_f u_y| W T. u_x and u_y: sum |a_P u - sum a_nb u_nb - b| at the iterate the
  iteration starts from, divided by the momentum scale sum |a_P u| + |b| over both components.

Decomposition (issue 12 item 6): both kernels run on the local arrays of a `halo.Slab`, cell rows
with their halo rows, and make their messages themselves (halo refreshes, gathers of per-row sums
and of the p' system: `halo`); `step` passes one slab covering the grid and no MPI handles, the
K-rank step (`parallel.gas_slabs`) its rank's rows. Boundary conditions, relaxation, the stopping
rule and the report (`run_kernel`) are therefore written once.

Boundaries (thesis Fig 2.5): side walls no-slip (u_x = 0 on x = 0, W; u_y = 0 on the wall, a half
cell from the nearest u_y, in the wall shear); inlet y = 0: eps u_y = U, u_x = 0; outlet y = H: zero
gradient (u_y on the outlet face = u_y one face below, shifted uniformly so that the outflow equals
the inflow minus the rate of change of the gas volume; no shear on u_x). Pressure reference: the
mean pressure of the top cell row is 0 (the thesis fixes it at the inlet instead; only differences
enter the physics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from fluidsweep.errors import GasDiverged, GasNotConverged
from fluidsweep.gas.grid import GasState, Grid, x_face_average, y_face_average
from fluidsweep.gas.halo import (
    MESSAGES,
    RECEIVED,
    SOLVE_NS,
    any_rank,
    gather_rows,
    now_ns,
    refresh,
    unknown_rows,
    whole,
)
from fluidsweep.gas.linear import pressure_solve, rb_half_sweep, residual_rows, row_order_sum
from fluidsweep.gas.mg_slabs import slab_setup, slab_solve
from fluidsweep.gas.multigrid import MAX_ITER as MG_MAX_ITER
from fluidsweep.gas.multigrid import RTOL as MG_RTOL

PRESSURE_SOLVERS = ("banded", "multigrid")  # SimpleControls.pressure_solver; its index goes to the kernels


@dataclass(frozen=True)
class GasProperties:
    density: float  # rho_g, kg/m^3
    viscosity: float  # mu_g, Pa s
    inlet_velocity: float  # U, superficial (eps u_y at the inlet), m/s
    gravity: float = 9.81  # g along -y, m/s^2


@dataclass(frozen=True)
class SimpleControls:
    """How a gas step is solved. The dataclass default is SIMPLE (the solver's own tests); a scene's
    default is PISO (`numerics.gas_algorithm`)."""

    alpha_u: float = 0.7  # momentum under-relaxation
    alpha_p: float = 0.3  # pressure under-relaxation
    tol: float = 1e-6  # normalised residuals (mass, u_x, u_y) to stop at
    max_iter: int = 200
    momentum_sweeps: int = 4  # red-black Gauss-Seidel sweeps per component per SIMPLE iteration
    raise_on_failure: bool = False
    algorithm: str = "simple"  # "simple" (outer iterations) or "piso" (one predictor, correctors)
    correctors: int = 2  # PISO pressure corrections per gas step
    # the p' solve: "banded" (Cholesky, then CG with its factor: `linear.pressure_solve`) or
    # "multigrid" (CG with a V-cycle to 1e-10: `multigrid.mg_solve`'s bits, split over the slabs by
    # `mg_slabs`)
    pressure_solver: str = "banded"

    def __post_init__(self):
        if not (0 < self.alpha_u <= 1 and 0 < self.alpha_p <= 1):
            raise ValueError("under-relaxation factors must lie in (0, 1]")
        if self.tol <= 0 or self.max_iter < 1 or self.momentum_sweeps < 1 or self.correctors < 1:
            raise ValueError("tol must be positive, max_iter, momentum_sweeps and correctors at least 1")
        if self.algorithm not in ("simple", "piso"):
            raise ValueError(f'gas algorithm must be "simple" or "piso", got {self.algorithm!r}')
        if self.pressure_solver not in PRESSURE_SOLVERS:
            raise ValueError(f"the p' solver must be one of {PRESSURE_SOLVERS}, got {self.pressure_solver!r}")


@dataclass
class StepReport:
    converged: bool
    iterations: int
    mass_residual: float
    ux_residual: float
    uy_residual: float
    tol: float
    history: list = field(default_factory=list, repr=False)  # (mass, ux, uy) per iteration
    solve_seconds: float = field(default=0.0, repr=False)  # in the p' solves (set-up included), this rank

    @property
    def message(self) -> str:
        verdict = "converged" if self.converged else "did NOT converge"
        return (f"SIMPLE {verdict} in {self.iterations} iterations: normalised residuals mass "
                f"{self.mass_residual:.2e}, u_x {self.ux_residual:.2e}, u_y {self.uy_residual:.2e} "
                f"(tolerance {self.tol:.1e})")


@njit(cache=True, error_model="numpy")
def mass_fluxes(ux, uy, ex, ey, rho, ax, ay):
    """Face mass fluxes F = rho eps_f u A (kg/s) on the x faces and the y faces."""
    return rho * ex * ux * ax, rho * ey * uy * ay


@njit(cache=True, error_model="numpy")
def ux_coefficients(ux_old, fx, fy, eps, ex_old, kx, kvx, mu, rho_dt, dx, dy, depth):
    """Coefficients of eq 3-9 for u_x on the interior x faces (columns 1..nx-1), without pressure.

    Returns (a_e, a_w, a_n, a_s, a_p, b), each (ny, nx+1). rho_dt is rho/dt (0 for a steady solve).
    """
    ny, nx1 = fx.shape
    nx = nx1 - 1
    ax, ay, vol = dy * depth, dx * depth, dx * dy * depth
    a_e = np.zeros((ny, nx1))
    a_w = np.zeros((ny, nx1))
    a_n = np.zeros((ny, nx1))
    a_s = np.zeros((ny, nx1))
    a_p = np.ones((ny, nx1))
    b = np.zeros((ny, nx1))
    for j in range(ny):
        for i in range(1, nx):
            f_e = 0.5 * (fx[j, i] + fx[j, i + 1])
            f_w = 0.5 * (fx[j, i - 1] + fx[j, i])
            f_n = 0.5 * (fy[j + 1, i - 1] + fy[j + 1, i])
            f_s = 0.5 * (fy[j, i - 1] + fy[j, i])
            a_e[j, i] = mu * eps[j, i] * ax / dx + max(-f_e, 0.0)
            a_w[j, i] = mu * eps[j, i - 1] * ax / dx + max(f_w, 0.0)
            wall = 0.0  # coefficients of boundary values u_x = 0 (they enter a_P only)
            if j + 1 < ny:
                e_n = 0.25 * (eps[j, i - 1] + eps[j, i] + eps[j + 1, i - 1] + eps[j + 1, i])
                a_n[j, i] = mu * e_n * ay / dy + max(-f_n, 0.0)
            # else: outlet, zero gradient: neither shear nor an upwind neighbour value
            if j > 0:
                e_s = 0.25 * (eps[j - 1, i - 1] + eps[j - 1, i] + eps[j, i - 1] + eps[j, i])
                a_s[j, i] = mu * e_s * ay / dy + max(f_s, 0.0)
            else:  # inlet: u_x = 0 half a cell below
                wall += mu * 0.5 * (eps[0, i - 1] + eps[0, i]) * ay / (0.5 * dy) + max(f_s, 0.0)
            a_t = rho_dt * ex_old[j, i] * vol
            a_p[j, i] = a_e[j, i] + a_w[j, i] + a_n[j, i] + a_s[j, i] + wall + a_t + kx[j, i] * vol
            b[j, i] = a_t * ux_old[j, i] + kvx[j, i] * vol
    return a_e, a_w, a_n, a_s, a_p, b


@njit(cache=True, error_model="numpy")
def uy_coefficients(uy_old, fx, fy, eps, ey, ey_old, ky, kvy, mu, rho_dt, g_rho, dx, dy, depth):
    """Coefficients of eq 3-9 for u_y on the interior y faces (rows 1..ny-1), without pressure.

    Returns (a_e, a_w, a_n, a_s, a_p, b), each (ny+1, nx); g_rho is rho g (gravity along -y).
    """
    ny1, nx = fy.shape
    ny = ny1 - 1
    ax, ay, vol = dy * depth, dx * depth, dx * dy * depth
    a_e = np.zeros((ny1, nx))
    a_w = np.zeros((ny1, nx))
    a_n = np.zeros((ny1, nx))
    a_s = np.zeros((ny1, nx))
    a_p = np.ones((ny1, nx))
    b = np.zeros((ny1, nx))
    for j in range(1, ny):
        for i in range(nx):
            f_n = 0.5 * (fy[j, i] + fy[j + 1, i])
            f_s = 0.5 * (fy[j - 1, i] + fy[j, i])
            f_e = 0.5 * (fx[j - 1, i + 1] + fx[j, i + 1])
            f_w = 0.5 * (fx[j - 1, i] + fx[j, i])
            a_n[j, i] = mu * eps[j, i] * ay / dy + max(-f_n, 0.0)
            a_s[j, i] = mu * eps[j - 1, i] * ay / dy + max(f_s, 0.0)
            wall = 0.0  # no-slip walls half a cell away (the wall face fluxes are zero)
            if i + 1 < nx:
                e_e = 0.25 * (eps[j - 1, i] + eps[j, i] + eps[j - 1, i + 1] + eps[j, i + 1])
                a_e[j, i] = mu * e_e * ax / dx + max(-f_e, 0.0)
            else:
                wall += mu * 0.5 * (eps[j - 1, i] + eps[j, i]) * ax / (0.5 * dx)
            if i > 0:
                e_w = 0.25 * (eps[j - 1, i - 1] + eps[j, i - 1] + eps[j - 1, i] + eps[j, i])
                a_w[j, i] = mu * e_w * ax / dx + max(f_w, 0.0)
            else:
                wall += mu * 0.5 * (eps[j - 1, i] + eps[j, i]) * ax / (0.5 * dx)
            a_t = rho_dt * ey_old[j, i] * vol
            a_p[j, i] = a_e[j, i] + a_w[j, i] + a_n[j, i] + a_s[j, i] + wall + a_t + ky[j, i] * vol
            b[j, i] = a_t * uy_old[j, i] + kvy[j, i] * vol - ey[j, i] * g_rho * vol
    return a_e, a_w, a_n, a_s, a_p, b


@njit(cache=True, error_model="numpy")
def mass_imbalance(fx, fy, eps, eps_old, rho_dt, vol):
    """Per cell: rho (eps - eps_old) V/dt + net outward mass flux (kg/s), the negative of b' (eq 3-36)."""
    ny, nx = eps.shape
    r = np.empty((ny, nx))
    for j in range(ny):
        for i in range(nx):
            r[j, i] = (rho_dt * (eps[j, i] - eps_old[j, i]) * vol
                       + fx[j, i + 1] - fx[j, i] + fy[j + 1, i] - fy[j, i])
    return r


def _field(a, shape, name):
    """a as a float array of the given shape (zeros when None)."""
    if a is None:
        return np.zeros(shape)
    a = np.asarray(a, dtype=float)
    if a.shape != shape:
        raise ValueError(f"{name} has shape {a.shape}, the grid needs {shape}")
    return a


@njit(cache=True, error_model="numpy")
def outlet_velocity(uy, out_area, outflow):
    """Zero-gradient outlet (module docstring): uy[-1] = uy[-2] shifted uniformly so that the
    outflow through the top faces (area out_area each) is `outflow` (m^3/s)."""
    nx = uy.shape[1]
    top = uy.shape[0] - 1
    flow = 0.0
    area = 0.0
    for i in range(nx):
        flow += out_area[i] * uy[top - 1, i]
        area += out_area[i]
    shift = (outflow - flow) / area
    for i in range(nx):
        uy[top, i] = uy[top - 1, i] + shift


@njit(cache=True, error_model="numpy")
def add_pressure_force(bx, by, p, ex, ey, ax, ay):
    """The pressure force -eps_f (p_N - p_P) A of eq 2-28 added to the momentum sources."""
    ny, nx = p.shape
    for j in range(ny):
        for i in range(1, nx):
            bx[j, i] += ex[j, i] * (p[j, i - 1] - p[j, i]) * ax
    for j in range(1, ny):
        for i in range(nx):
            by[j, i] += ey[j, i] * (p[j - 1, i] - p[j, i]) * ay


@njit(cache=True, error_model="numpy")
def correction_factors(d_x, d_y, ex, ey, apx, apy, ax, ay):
    """d = eps_f A / a_P of the velocity correction u' = d (p'_P - p'_N) (eqs 3-26 to 3-29) on the
    interior faces."""
    ny, nx = ex.shape[0], ey.shape[1]
    for j in range(ny):
        for i in range(1, nx):
            d_x[j, i] = ex[j, i] * ax / apx[j, i]
    for j in range(1, ny):
        for i in range(nx):
            d_y[j, i] = ey[j, i] * ay / apy[j, i]


# What a kernel returns besides its iteration count; `step_report` turns it into the report or an error.
CONVERGED, NOT_CONVERGED, DIVERGED, BAD_VOID_FRACTION, BAD_DRAG, MPI_FAILED = range(6)


@njit(cache=True, error_model="numpy")
def step_setup(ux, uy, eps, eps_old, kx, ky, rho, inv_dt, inlet, ay, vol, section, slab, stats):
    """What both algorithms start a gas step from, on the local arrays of `slab` (`halo`): the halos
    of eps and eps_old refreshed; one gather of the input checks and of the owned rows' sums of
    eps - eps_old and |eps - eps_old|, from which the outlet's volume flow (inflow minus d(gas
    volume)/dt: the global mass balance, m^3/s) and the flux scale of the mass residual (module
    docstring) are summed in row order; eps on the x and y faces at the new and old time levels
    (the y faces' halos refreshed: the halo face below needs eps two rows down); walls u_x = 0 and
    inlet eps_f u_y = U set in ux, uy.

    Returns (status: NOT_CONVERGED to go on, else BAD_VOID_FRACTION, BAD_DRAG or MPI_FAILED on
    every rank; ex, ey, ex_old, ey_old, outflow, the outlet faces' areas eps_f A, flux scale).
    section = W T.
    """
    m, nx = eps.shape
    none = np.empty((0, nx))
    err = refresh(slab, eps, eps_old, none, none, stats)
    j0, n, nf = slab.lo, slab.n, slab.n + int(slab.top)
    bad_eps = bad_k = 0.0
    sums = np.empty((n, 2))
    for j in range(j0, j0 + n):
        s = s_abs = 0.0
        for i in range(nx):
            e, e_old = eps[j, i], eps_old[j, i]
            if not (e > 0.0 and e <= 1.0 and e_old > 0.0 and e_old <= 1.0):
                bad_eps = 1.0
            d = e - e_old
            s += d
            s_abs += abs(d)
        sums[j - j0, 0] = s
        sums[j - j0, 1] = s_abs
        for i in range(nx + 1):
            if kx[j, i] < 0.0:
                bad_k = 1.0
    for j in range(j0, j0 + nf):
        for i in range(nx):
            if ky[j, i] < 0.0:
                bad_k = 1.0
    heads, whole, _, e = gather_rows(slab, np.array([bad_eps, bad_k]), sums, np.empty((nf, 0)), stats)
    err |= e
    ex, ey = x_face_average(eps), y_face_average(eps)
    ex_old, ey_old = x_face_average(eps_old), y_face_average(eps_old)
    err |= refresh(slab, none, none, ey, none, stats)
    for j in range(m):
        ux[j, 0] = 0.0
        ux[j, nx] = 0.0
    if slab.bottom:
        for i in range(nx):
            uy[0, i] = inlet / ey[0, i]
    inflow = inlet * section
    outflow = inflow - row_order_sum(whole[:, 0].copy()) * vol * inv_dt
    flux_ref = rho * max(abs(inflow), row_order_sum(whole[:, 1].copy()) * vol * inv_dt, 1e-300)
    status = NOT_CONVERGED
    if err != 0:
        status = MPI_FAILED
    elif np.any(heads[:, 0] > 0.0):
        status = BAD_VOID_FRACTION
    elif np.any(heads[:, 1] > 0.0):
        status = BAD_DRAG
    return status, ex, ey, ex_old, ey_old, outflow, ey[m] * ay, flux_ref


@njit(cache=True, error_model="numpy")
def momentum_sweeps(slab, ux, uy, cx, cy, apx, apy, bx, by, sweeps, stats):
    """`linear.rb_gauss_seidel` of u_x (the coefficient tuple cx of `ux_coefficients`) and u_y (cy)
    with diagonals apx, apy and sources bx, by on the slab's unknowns: each colour of u_x and of u_y
    (they do not couple within the sweeps), then a halo refresh, so that each colour sees the values
    it sees on one rank. Returns MPI's error code."""
    xj0, xj1, yj0, yj1 = unknown_rows(slab)
    nx = uy.shape[1]
    none = np.empty((0, nx))
    err = 0
    for _ in range(sweeps):
        for colour in range(2):
            c = (colour + slab.off) & 1  # the colour of global row parity, as on one rank
            rb_half_sweep(ux, cx[0], cx[1], cx[2], cx[3], apx, bx, xj0, xj1, 1, nx, c)
            rb_half_sweep(uy, cy[0], cy[1], cy[2], cy[3], apy, by, yj0, yj1, 0, nx, c)
            err |= refresh(slab, ux, none, uy, none, stats)
    return err


@njit(cache=True, error_model="numpy")
def gather_step(slab, head, res_x, res_y, imbalance, c_x, c_y, with_imbalance, with_matrix, stats):
    """The gather of a SIMPLE iteration or a PISO correction: every rank's `head` (max |eps_f u_y|,
    a flag) and, per owned row, the momentum residual rows res_x (q, m) (residuals and scales:
    q = 2, or none: q = 0), the sum of |imbalance|, the imbalance itself (`with_imbalance`) and c_x
    (`with_matrix`); per owned y face res_y (q, m + 1) and c_y (`with_matrix`).

    Returns (heads (K, len(head)); per row of the grid the q residual columns and the sum of
    |imbalance| (ny, q + 1); per face the q residual columns (ny + 1, q); the whole imbalance, c_x
    and c_y (0 columns where not gathered; on one slab the arrays given, not copies); MPI's error
    code).
    """
    j0, n, nf = slab.lo, slab.n, slab.n + int(slab.top)
    nx = imbalance.shape[1]
    q = res_x.shape[0]
    one = slab.bounds.shape[0] == 2  # one slab covering the grid: its arrays are the whole grid's
    wi = nx if with_imbalance and not one else 0
    wx = nx + 1 if with_matrix and not one else 0
    wy = nx if with_matrix and not one else 0
    cells = np.empty((n, q + 1 + wi + wx))
    faces = np.empty((nf, q + wy))
    for j in range(n):
        for k in range(q):
            cells[j, k] = res_x[k, j0 + j]
        s = 0.0
        for i in range(nx):
            s += abs(imbalance[j0 + j, i])
        cells[j, q] = s
        for i in range(wi):
            cells[j, q + 1 + i] = imbalance[j0 + j, i]
        for i in range(wx):
            cells[j, q + 1 + wi + i] = c_x[j0 + j, i]
    for j in range(nf):
        for k in range(q):
            faces[j, k] = res_y[k, j0 + j]
        for i in range(wy):
            faces[j, q + i] = c_y[j0 + j, i]
    heads, cells, faces, err = gather_rows(slab, head, cells, faces, stats)
    rows = np.ascontiguousarray(cells[:, :q + 1])
    face_rows = np.ascontiguousarray(faces[:, :q])
    imb = imbalance if one and with_imbalance else np.ascontiguousarray(cells[:, q + 1:q + 1 + wi])
    cx = c_x if one and with_matrix else np.ascontiguousarray(cells[:, q + 1 + wi:])
    cy = c_y if one and with_matrix else np.ascontiguousarray(faces[:, q:])
    return heads, rows, face_rows, imb, cx, cy, err


@njit(cache=True, error_model="numpy")
def momentum_residuals(rows, face_rows):
    """The normalised u_x and u_y residuals from the gathered per-row residuals and scales (columns
    0 and 1 of rows (ny, .) and face_rows (ny + 1, .)), summed in row order."""
    scale = max(row_order_sum(rows[:, 1].copy()) + row_order_sum(face_rows[:, 1].copy()), 1e-300)
    return row_order_sum(rows[:, 0].copy()) / scale, row_order_sum(face_rows[:, 0].copy()) / scale


@njit(cache=True, error_model="numpy")
def banded_correction(slab, c_x_all, c_y_all, imb_all, factor, m):
    """p' by the banded solve of the gathered system c_x_all, c_y_all, b' = -imb_all
    (`linear.pressure_solve`, the factor kept), the same on every rank: (p' on the m local rows, its
    top row, whether it is not finite, the factor)."""
    ny = slab.bounds[-1]
    p_all, factor, _, _ = pressure_solve(c_x_all, c_y_all, -imb_all, factor)
    p_corr = np.ascontiguousarray(p_all[slab.off:slab.off + m])
    return p_corr, p_all[ny - 1].copy(), not np.all(np.isfinite(p_all)), factor


@njit(cache=True, error_model="numpy")
def multigrid_correction(slab, h, imbalance, stats):
    """p' by the split multigrid (`mg_slabs.slab_solve`, hierarchy h) for b' = -imbalance on the local
    rows: (p' on the local rows, its top row, whether it is not finite on some rank, MPI's error
    code)."""
    p_corr, top, _, _, err = slab_solve(h, -imbalance, MG_RTOL, MG_MAX_ITER, 1, 1, 0.0, stats)
    bad, e = any_rank(slab, not np.all(np.isfinite(p_corr)), stats)
    return p_corr, top, bad, err | e


@njit(cache=True, error_model="numpy")
def correct(ux, uy, p, p_top, d_x, d_y, p_corr, p_corr_top, alpha, du_x, du_y, nb_x, nb_y):
    """The corrections of one p' solve on the local arrays: u += u', u' = d (p'_P - p'_N) on every
    local interior face (the halos are refreshed after); with PISO's du arrays (0 rows otherwise)
    du = nb + u'; p += alpha p' and the reference p -= mean(p[ny - 1]) from the copy p_top of the
    top row that every rank keeps (p_corr_top: that row of p'), so the same bits everywhere."""
    m, nx = p.shape
    piso = du_x.shape[0] > 0
    for j in range(m):
        for i in range(1, nx):
            dp = d_x[j, i] * (p_corr[j, i - 1] - p_corr[j, i])
            ux[j, i] += dp
            if piso:
                du_x[j, i] = nb_x[j, i] + dp
    for j in range(1, m):
        for i in range(nx):
            dp = d_y[j, i] * (p_corr[j - 1, i] - p_corr[j, i])
            uy[j, i] += dp
            if piso:
                du_y[j, i] = nb_y[j, i] + dp
    p += alpha * p_corr
    p_top += alpha * p_corr_top
    shift = row_order_sum(p_top) / nx
    p -= shift
    p_top -= shift


@njit(cache=True, error_model="numpy")
def simple_kernel(ux, uy, p, p_top, ux_old, uy_old, eps, eps_old, kx, ky, kvx, kvy, rho, mu, inv_dt, g_rho,
                  inlet, dx, dy, depth, width, alpha_u, alpha_p, tol, max_iter, sweeps, history, solver, slab,
                  stats):
    """The SIMPLE iterations of one gas step (module docstring), compiled whole, on the local arrays
    of `slab` (`halo.Slab`; a serial step passes `halo.whole`): ux, uy, p and p_top (the top row of
    p, on every rank) are the first guesses and are overwritten with the result; history
    (max_iter, 3) gets the normalised residuals (mass, u_x, u_y) of each iteration; stats (3,) adds
    up the MPI calls, the doubles they brought and the nanoseconds of the p' solves (`halo`).

    Per iteration: the momentum residuals at the iterate, the under-relaxed sweeps (a halo refresh
    after every colour), the outlet (its sums lie in the top slab's top row), one gather (per-row
    residuals and sums of |imbalance|, max |eps_f u_y| and, for the banded solve, the p' system),
    the p' solve of the whole system on every rank (a global solve: its answer cannot depend on the
    decomposition), the corrections and a halo refresh. Every global sum is `linear.row_order_sum`
    over gathered per-row sums, so every decomposition gives these bits.

    Returns (iterations, status): CONVERGED, NOT_CONVERGED (the cap), DIVERGED (a residual or p'
    not finite), BAD_VOID_FRACTION, BAD_DRAG or MPI_FAILED, the same on every rank.
    """
    m, nx = eps.shape
    ax, ay, vol = dy * depth, dx * depth, dx * dy * depth
    status, ex, ey, ex_old, ey_old, outflow, out_area, flux_ref = step_setup(
        ux, uy, eps, eps_old, kx, ky, rho, inv_dt, inlet, ay, vol, width * depth, slab, stats)
    if status != NOT_CONVERGED:
        return 0, status
    xj0, xj1, yj0, yj1 = unknown_rows(slab)
    faces = slice(slab.lo, slab.lo + slab.n + int(slab.top))
    system = solver == 0  # the banded solve gathers the p' system; the multigrid solves it in place
    none = np.empty((0, nx))
    rows_x = np.zeros((2, m))
    rows_y = np.zeros((2, m + 1))
    factor = np.zeros((0, nx + 1))
    d_x = np.zeros((m, nx + 1))
    d_y = np.zeros((m + 1, nx))
    it = 0
    for it in range(1, max_iter + 1):
        fx, fy = mass_fluxes(ux, uy, ex, ey, rho, ax, ay)
        cx = ux_coefficients(ux_old, fx, fy, eps, ex_old, kx, kvx, mu, rho * inv_dt, dx, dy, depth)
        cy = uy_coefficients(uy_old, fx, fy, eps, ey, ey_old, ky, kvy, mu, rho * inv_dt, g_rho, dx, dy, depth)
        bx, by = cx[5], cy[5]
        add_pressure_force(bx, by, p, ex, ey, ax, ay)
        residual_rows(ux, cx[0], cx[1], cx[2], cx[3], cx[4], bx, xj0, xj1, 1, nx, rows_x[0], rows_x[1])
        residual_rows(uy, cy[0], cy[1], cy[2], cy[3], cy[4], by, yj0, yj1, 0, nx, rows_y[0], rows_y[1])

        # Momentum, under-relaxed: (a_P/alpha) u = sum a_nb u_nb + b + (1 - alpha) (a_P/alpha) u_prev.
        apx, apy = cx[4] / alpha_u, cy[4] / alpha_u
        err = momentum_sweeps(slab, ux, uy, cx, cy, apx, apy, bx + (1 - alpha_u) * apx * ux,
                              by + (1 - alpha_u) * apy * uy, sweeps, stats)
        if slab.top:
            outlet_velocity(uy, out_area, outflow)

        # Pressure correction (eqs 3-26 to 3-36): u' = d (p'_P - p'_N), d = eps_f A / (a_P/alpha).
        correction_factors(d_x, d_y, ex, ey, apx, apy, ax, ay)
        fx, fy = mass_fluxes(ux, uy, ex, ey, rho, ax, ay)
        imbalance = mass_imbalance(fx, fy, eps, eps_old, rho * inv_dt, vol)
        c_x, c_y = rho * ex * ax * d_x, rho * ey * ay * d_y
        vmax = np.max(np.abs(ey[faces] * uy[faces]))
        heads, rows, face_rows, imb, c_x_all, c_y_all, e = gather_step(
            slab, np.array([vmax]), rows_x, rows_y, imbalance, c_x, c_y, system, system, stats)
        if err | e:
            return it, MPI_FAILED
        flux_scale = max(flux_ref, rho * np.max(heads[:, 0]) * width * depth)
        r_mass = row_order_sum(rows[:, 2].copy()) / flux_scale
        r_x, r_y = momentum_residuals(rows, face_rows)
        history[it - 1, 0] = r_mass
        history[it - 1, 1] = r_x
        history[it - 1, 2] = r_y
        t0 = now_ns()
        if system:
            p_corr, p_corr_top, bad, factor = banded_correction(slab, c_x_all, c_y_all, imb, factor, m)
        else:
            h, e = slab_setup(slab, c_x, c_y, stats)
            p_corr, p_corr_top, bad, e2 = multigrid_correction(slab, h, imbalance, stats)
            if e | e2:
                return it, MPI_FAILED
        stats[SOLVE_NS] += now_ns() - t0
        if not (np.isfinite(r_mass) and np.isfinite(r_x) and np.isfinite(r_y)) or bad:
            return it, DIVERGED
        correct(ux, uy, p, p_top, d_x, d_y, p_corr, p_corr_top, alpha_p, none, none, none, none)
        if refresh(slab, ux, none, uy, none, stats) != 0:
            return it, MPI_FAILED
        if max(r_mass, r_x, r_y) < tol:
            return it, CONVERGED
    return it, NOT_CONVERGED


@njit(cache=True, error_model="numpy")
def neighbour_part_x(nb, du, a_e, a_w, a_n, a_s, a_p, j0, j1):
    """PISO's neighbour part sum a_nb du_nb / a_P of a u_x correction du on the rows j0..j1-1 (the
    interior x faces of each); a neighbour row outside the array is a boundary (no coefficient)."""
    m, nx = du.shape[0], du.shape[1] - 1
    for j in range(j0, j1):
        for i in range(1, nx):
            acc = a_w[j, i] * du[j, i - 1] + a_e[j, i] * du[j, i + 1]
            if j > 0:
                acc += a_s[j, i] * du[j - 1, i]
            if j + 1 < m:
                acc += a_n[j, i] * du[j + 1, i]
            nb[j, i] = acc / a_p[j, i]


@njit(cache=True, error_model="numpy")
def neighbour_part_y(nb, du, a_e, a_w, a_n, a_s, a_p, j0, j1):
    """`neighbour_part_x` for a u_y correction du on the y faces j0..j1-1 (interior faces only)."""
    nx = du.shape[1]
    for j in range(j0, j1):
        for i in range(nx):
            acc = a_s[j, i] * du[j - 1, i] + a_n[j, i] * du[j + 1, i]
            if i > 0:
                acc += a_w[j, i] * du[j, i - 1]
            if i + 1 < nx:
                acc += a_e[j, i] * du[j, i + 1]
            nb[j, i] = acc / a_p[j, i]


@njit(cache=True, error_model="numpy")
def piso_kernel(ux, uy, p, p_top, ux_old, uy_old, eps, eps_old, kx, ky, kvx, kvy, rho, mu, inv_dt, g_rho,
                inlet, dx, dy, depth, width, correctors, sweeps, history, solver, slab, stats):
    """One gas step by PISO (Issa 1986), compiled whole, on the local arrays of `slab` (as
    `simple_kernel`): a momentum predictor with the coefficients of the old velocities and the old
    pressure (no under-relaxation), then `correctors` pressure corrections. The first is SIMPLE's
    (u' = d grad p', d = eps_f A / a_P); each later one first adds the neighbour part that the first
    one dropped, sum a_nb du_nb / a_P with du the previous correction, then corrects the mass
    balance again. All corrections share one p' matrix (d does not change), so one factorisation
    serves the step, and its coefficients are gathered with the first imbalance only.

    Halo refreshes: after every colour of the predictor, after each neighbour part (u), after each
    correction (u, and du where another neighbour part follows). One gather per correction, and one
    after the last with the final imbalance, the momentum residual rows of the final fields in the
    predictor's equations (the splitting error) and a flag of non-finite fields.

    ux, uy, p, p_top are overwritten with the result; history (correctors + 1, 3) gets the
    normalised mass residual before each correction and after the last, and in its last row the
    splitting error. Returns (correctors, status): CONVERGED (the final mass residual is below 1e-9,
    the p' solve's precision, which fails only when the p' solve does), NOT_CONVERGED, DIVERGED (a
    residual or a field not finite), BAD_VOID_FRACTION, BAD_DRAG or MPI_FAILED.
    """
    m, nx = eps.shape
    ax, ay, vol = dy * depth, dx * depth, dx * dy * depth
    status, ex, ey, ex_old, ey_old, outflow, out_area, flux_ref = step_setup(
        ux, uy, eps, eps_old, kx, ky, rho, inv_dt, inlet, ay, vol, width * depth, slab, stats)
    if status != NOT_CONVERGED:
        return 0, status
    xj0, xj1, yj0, yj1 = unknown_rows(slab)
    faces = slice(slab.lo, slab.lo + slab.n + int(slab.top))
    none = np.empty((0, nx))

    fx, fy = mass_fluxes(ux, uy, ex, ey, rho, ax, ay)
    cx = ux_coefficients(ux_old, fx, fy, eps, ex_old, kx, kvx, mu, rho * inv_dt, dx, dy, depth)
    cy = uy_coefficients(uy_old, fx, fy, eps, ey, ey_old, ky, kvy, mu, rho * inv_dt, g_rho, dx, dy, depth)
    bx, by = cx[5].copy(), cy[5].copy()
    add_pressure_force(bx, by, p, ex, ey, ax, ay)
    err = momentum_sweeps(slab, ux, uy, cx, cy, cx[4], cy[4], bx, by, sweeps, stats)

    d_x = np.zeros((m, nx + 1))
    d_y = np.zeros((m + 1, nx))
    correction_factors(d_x, d_y, ex, ey, cx[4], cy[4], ax, ay)
    c_x, c_y = rho * ex * ax * d_x, rho * ey * ay * d_y
    factor = np.zeros((0, nx + 1))
    if solver == 1:  # the split multigrid: one hierarchy serves the step
        t0 = now_ns()
        h, e = slab_setup(slab, c_x, c_y, stats)
        err |= e
        stats[SOLVE_NS] += now_ns() - t0
    du_x, nb_x = np.zeros((m, nx + 1)), np.zeros((m, nx + 1))
    du_y, nb_y = np.zeros((m + 1, nx)), np.zeros((m + 1, nx))
    rows_x = np.zeros((2, m))
    rows_y = np.zeros((2, m + 1))
    c_x_all, c_y_all = c_x, c_y
    banded = solver == 0  # the banded solve gathers the p' system; the multigrid solves it in place
    for c in range(correctors + 1):
        if 0 < c < correctors:  # the neighbour part of the previous correction du (Jacobi)
            neighbour_part_x(nb_x, du_x, cx[0], cx[1], cx[2], cx[3], cx[4], xj0, xj1)
            neighbour_part_y(nb_y, du_y, cy[0], cy[1], cy[2], cy[3], cy[4], yj0, yj1)
            ux += nb_x
            uy += nb_y
            err |= refresh(slab, ux, none, uy, none, stats)
        if c < correctors and slab.top:
            outlet_velocity(uy, out_area, outflow)
        fx, fy = mass_fluxes(ux, uy, ex, ey, rho, ax, ay)
        imbalance = mass_imbalance(fx, fy, eps, eps_old, rho * inv_dt, vol)
        head = np.array([np.max(np.abs(ey[faces] * uy[faces])), 0.0])
        q = 0
        if c == correctors:  # the splitting error: the final fields in the predictor's equations
            bx[:] = cx[5]
            by[:] = cy[5]
            add_pressure_force(bx, by, p, ex, ey, ax, ay)
            residual_rows(ux, cx[0], cx[1], cx[2], cx[3], cx[4], bx, xj0, xj1, 1, nx, rows_x[0], rows_x[1])
            residual_rows(uy, cy[0], cy[1], cy[2], cy[3], cy[4], by, yj0, yj1, 0, nx, rows_y[0], rows_y[1])
            q = 2
            finite = np.all(np.isfinite(p)) and np.all(np.isfinite(ux)) and np.all(np.isfinite(uy))
            head[1] = 0.0 if finite else 1.0
        heads, rows, face_rows, imb, cx_g, cy_g, e = gather_step(
            slab, head, rows_x[:q], rows_y[:q], imbalance, c_x, c_y, banded and c < correctors,
            banded and c == 0, stats)
        if err | e:
            return c, MPI_FAILED
        if banded and c == 0:  # the p' matrix: d does not change within the step
            c_x_all, c_y_all = cx_g, cy_g
        flux_scale = max(flux_ref, rho * np.max(heads[:, 0]) * width * depth)
        history[c, 0] = row_order_sum(rows[:, q].copy()) / flux_scale
        if not np.isfinite(history[c, 0]):
            return c, DIVERGED
        if c == correctors:
            history[c, 1], history[c, 2] = momentum_residuals(rows, face_rows)
            if np.any(heads[:, 1] > 0.0):
                return c, DIVERGED
            break
        t0 = now_ns()
        if solver == 1:
            p_corr, p_corr_top, _, _, e = slab_solve(h, -imbalance, MG_RTOL, MG_MAX_ITER, 1, 1, 0.0, stats)
            err |= e
        else:
            p_corr, p_corr_top, _, factor = banded_correction(slab, c_x_all, c_y_all, imb, factor, m)
        stats[SOLVE_NS] += now_ns() - t0
        more = c + 1 < correctors  # another neighbour part follows: du needs its halos
        correct(ux, uy, p, p_top, d_x, d_y, p_corr, p_corr_top, 1.0, du_x, du_y, nb_x, nb_y)
        err |= refresh(slab, ux, du_x if more else none, uy, du_y if more else none, stats)
    status = CONVERGED if history[correctors, 0] < 1e-9 else NOT_CONVERGED
    return correctors, status


def check_time_step(dt: float, controls: SimpleControls) -> float:
    """1/dt of a gas step (0 for dt = inf, the steady problem: SIMPLE only)."""
    if not dt > 0:
        raise ValueError(f"gas time step must be positive, got {dt}")
    if math.isinf(dt) and controls.algorithm == "piso":
        raise ValueError("PISO is a time-stepping scheme: a steady solve (dt = inf) needs SIMPLE")
    return 0.0 if math.isinf(dt) else 1.0 / dt


def run_kernel(grid: Grid, props: GasProperties, controls: SimpleControls, inv_dt: float, fields: tuple,
               slab, step_number: int):
    """The kernel of controls.algorithm on one slab's local arrays `fields` (ux, uy, p, p_top, which
    it overwrites, then ux_old, uy_old, eps, eps_old, K_x, K_y, Kvs_x, Kvs_y): the serial step and
    the slab step both come here. Returns (StepReport, the MPI calls it made, the bytes they
    brought); raises ValueError for bad input, GasDiverged for a field that is not finite (the
    same on every rank)."""
    stats = np.zeros(3, dtype=np.int64)
    args = (*fields, props.density, props.viscosity, inv_dt, props.density * props.gravity,
            props.inlet_velocity, grid.dx, grid.dy, grid.depth, grid.width)
    solver = PRESSURE_SOLVERS.index(controls.pressure_solver)
    if controls.algorithm == "piso":
        history = np.zeros((controls.correctors + 1, 3))
        it, status = piso_kernel(*args, controls.correctors, controls.momentum_sweeps, history, solver, slab,
                                 stats)
        last = controls.correctors
    else:
        history = np.zeros((controls.max_iter, 3))
        it, status = simple_kernel(*args, controls.alpha_u, controls.alpha_p, controls.tol, controls.max_iter,
                                   controls.momentum_sweeps, history, solver, slab, stats)
        last, history = it - 1, history[:it]
    if status == BAD_VOID_FRACTION:
        raise ValueError("void fractions must lie in (0, 1]")
    if status == BAD_DRAG:
        raise ValueError("drag coefficients K must be >= 0")
    if status == MPI_FAILED:
        raise RuntimeError(f"an MPI call of gas step {step_number} failed")
    if status == DIVERGED:
        raise GasDiverged(f"gas fields not finite at iteration {it} of gas step {step_number}")
    r_mass, r_x, r_y = history[last]
    report = StepReport(status == CONVERGED, it, float(r_mass), float(r_x), float(r_y), controls.tol,
                        [tuple(map(float, h)) for h in history], 1e-9 * float(stats[SOLVE_NS]))
    return report, int(stats[MESSAGES]), 8 * int(stats[RECEIVED])


def step(grid: Grid, state: GasState, dt: float, props: GasProperties, eps, eps_old=None,
         K_x=None, K_y=None, Kvs_x=None, Kvs_y=None, controls: SimpleControls | None = None) -> StepReport:
    """Advance the gas by dt (backward Euler) by SIMPLE or PISO (`controls.algorithm`); dt = inf
    (SIMPLE only) solves the steady problem.

    eps (ny, nx) is the void fraction at the new time level, eps_old (default: state.eps) at the old
    one. K_x (ny, nx+1) and K_y (ny+1, nx) are the drag coefficients per unit volume on the faces
    (N s/m^4, >= 0, default 0) and Kvs_x, Kvs_y the matching K v_s (N/m^3, default 0); wall, inlet and
    outlet entries are ignored. With K = 0 and eps = 1 this is incompressible Navier-Stokes.

    On return the state holds the new p, u_x, u_y, eps and eps_old, also when SIMPLE stopped at its
    cap (then report.converged is False, or GasNotConverged is raised if controls say so). A NaN or
    infinite field raises GasDiverged and leaves the state unchanged. The kernels run on one slab
    covering the grid (`halo.whole`: no MPI).
    """
    controls = controls or SimpleControls()
    nx, ny = grid.nx, grid.ny
    xshape, yshape = (ny, nx + 1), (ny + 1, nx)
    eps = _field(eps, (ny, nx), "eps").copy()
    eps_old = _field(state.eps if eps_old is None else eps_old, (ny, nx), "eps_old").copy()
    kx, ky = _field(K_x, xshape, "K_x"), _field(K_y, yshape, "K_y")
    kvx, kvy = _field(Kvs_x, xshape, "Kvs_x"), _field(Kvs_y, yshape, "Kvs_y")
    inv_dt = check_time_step(dt, controls)
    ux, uy, p = state.ux.copy(), state.uy.copy(), state.p.copy()
    fields = (ux, uy, p, p[-1].copy(), state.ux, state.uy, eps, eps_old, kx, ky, kvx, kvy)
    report, _, _ = run_kernel(grid, props, controls, inv_dt, fields, whole(ny), state.steps + 1)
    advance(state, dt, report, controls, p=p, ux=ux, uy=uy, eps=eps, eps_old=eps_old)
    return report


def advance(holder, dt: float, report: StepReport, controls: SimpleControls, **fields) -> None:
    """The end of a gas step on a GasState (or a `parallel.gas_slabs.GasSlab`): its new fields and
    counters; then GasNotConverged if the step stopped short of its tolerance and controls say so."""
    for name, value in fields.items():
        setattr(holder, name, value)
    holder.time += 0.0 if math.isinf(dt) else dt
    holder.steps += 1
    holder.iterations += report.iterations
    holder.last_iterations = report.iterations
    if not report.converged and controls.raise_on_failure:
        raise GasNotConverged(report.message)


def pressure_drop(grid: Grid, state: GasState) -> float:
    """Bed pressure drop (PHYSICS.md 7): the mean pressure at the distributor minus the mean pressure
    at the outlet (Pa), each extrapolated linearly from the two cell rows next to it.

    PHYSICS.md takes the first cell row itself, whose centres sit dy/2 above the distributor: that
    misses the weight of the bed's bottom half cell (2.4 % of a 63 mm bed at 3 mm cells), more than
    the 3 % the weight balance is tested to. The drop includes the gas's own hydrostatic head rho g H.
    """
    p = state.p.mean(axis=1)
    return float((1.5 * p[0] - 0.5 * p[1]) - (1.5 * p[-1] - 0.5 * p[-2]))


def row_fluxes(grid: Grid, state: GasState) -> np.ndarray:
    """Volume flow of gas (m^3/s) up through each row of y faces, j = 0 (inlet) .. ny (outlet):
    sum over the row of eps_f u_y dx T."""
    return np.sum(y_face_average(state.eps) * state.uy, axis=1) * grid.dx * grid.depth


