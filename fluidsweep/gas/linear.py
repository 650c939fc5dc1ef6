"""Linear solvers of the SIMPLE step (thesis 3.1.2).

- Momentum (eq 3-9 for u_x and u_y): red-black Gauss-Seidel sweeps. The thesis uses lexicographic
  Gauss-Seidel; red-black ordering updates each colour from the other colour only, so a sweep gives
  the same numbers however the grid is later split into slabs (issue 5), at the same cost.
- Pressure correction (eq 3-30): a global solve, banded Cholesky in numba (about nx^3 ny / 2
  multiply-adds, linear in the height of the column, where Gauss-Seidel needs O(ny^2) sweeps; no
  BLAS threads, which oversubscribe a shared machine badly), its factor reused by preconditioned
  conjugate gradients for the later SIMPLE iterations of a gas step (`pressure_solve`). Its answer
  is independent of any decomposition; on several ranks the face coefficients and b' are gathered
  for it. The
  p' system has only Neumann boundaries (every boundary velocity is prescribed), so it is singular
  with the constants as null space; the last cell is removed (p' = 0 there). The rows sum to zero
  and the boundary fluxes satisfy the global mass balance, so the dropped equation is the sum of
  the others and still holds.
"""

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def rb_gauss_seidel(u, a_e, a_w, a_n, a_s, a_p, b, j0, j1, i0, i1, sweeps):
    """Red-black Gauss-Seidel sweeps of a_p u_P = a_e u_E + a_w u_W + a_n u_N + a_s u_S + b over the
    unknowns u[j0:j1, i0:i1]; values of u outside that block are fixed boundary values, and a
    neighbour outside the array must have a zero coefficient."""
    for _ in range(sweeps):
        for colour in range(2):
            rb_half_sweep(u, a_e, a_w, a_n, a_s, a_p, b, j0, j1, i0, i1, colour)


@njit(cache=True, error_model="numpy")
def rb_half_sweep(u, a_e, a_w, a_n, a_s, a_p, b, j0, j1, i0, i1, colour):
    """One colour of `rb_gauss_seidel`: the points with i = colour + j mod 2 (j counted in the
    caller's frame), so that a slab's halo refresh can go between the colours (parallel.gas_slabs)."""
    m, n = u.shape
    for j in range(j0, j1):
        for i in range(i0 + ((colour + j + i0) & 1), i1, 2):
            acc = b[j, i]
            if i + 1 < n:
                acc += a_e[j, i] * u[j, i + 1]
            if i > 0:
                acc += a_w[j, i] * u[j, i - 1]
            if j + 1 < m:
                acc += a_n[j, i] * u[j + 1, i]
            if j > 0:
                acc += a_s[j, i] * u[j - 1, i]
            u[j, i] = acc / a_p[j, i]


@njit(cache=True, error_model="numpy")
def residual_rows(u, a_e, a_w, a_n, a_s, a_p, b, j0, j1, i0, i1, res, scale):
    """Per row j of the block, as in `rb_gauss_seidel`: res[j] = sum_i |a_p u_P - sum a_nb u_nb - b|
    and scale[j] = sum_i |a_p u_P| + |b|, the absolute residual and the scale it is normalised by.
    Rows outside [j0, j1) are left as they are (zeros from the caller)."""
    m, n = u.shape
    for j in range(j0, j1):
        r = 0.0
        sc = 0.0
        for i in range(i0, i1):
            acc = b[j, i]
            if i + 1 < n:
                acc += a_e[j, i] * u[j, i + 1]
            if i > 0:
                acc += a_w[j, i] * u[j, i - 1]
            if j + 1 < m:
                acc += a_n[j, i] * u[j + 1, i]
            if j > 0:
                acc += a_s[j, i] * u[j - 1, i]
            r += abs(a_p[j, i] * u[j, i] - acc)
            sc += abs(a_p[j, i] * u[j, i]) + abs(b[j, i])
        res[j] = r
        scale[j] = sc


@njit(cache=True, error_model="numpy")
def row_order_sum(a):
    """Sum of a 1-D or 2-D array, each row left to right and then the row sums bottom to top: the
    order every global sum of the gas takes, so that K row slabs that gather per-row partial sums
    reproduce the serial bits."""
    if a.ndim == 1:
        total = 0.0
        for k in range(a.shape[0]):
            total += a[k]
        return total
    total = 0.0
    for j in range(a.shape[0]):
        r = 0.0
        for i in range(a.shape[1]):
            r += a[j, i]
        total += r
    return total


@njit(cache=True, error_model="numpy")
def pressure_matrix(c_x, c_y):
    """The p' equation's matrix (eq 3-30) in lower band storage, lb[k, t] = A[k + t, k].

    c_x (ny, nx+1) and c_y (ny+1, nx) are the face coefficients rho eps A d of eqs 3-31 to 3-34 (zero
    on boundary faces). Cells are numbered k = j nx + i, so the matrix is symmetric with
    half-bandwidth nx (the narrow direction of a bed). The last cell is removed (p' = 0 there),
    which leaves a symmetric positive definite matrix of n = nx ny - 1 unknowns.
    """
    ny = c_x.shape[0]
    nx = c_y.shape[1]
    n = nx * ny - 1
    bw = nx
    lb = np.zeros((n, bw + 1))
    for k in range(n):
        j, i = k // nx, k % nx
        lb[k, 0] = c_x[j, i] + c_x[j, i + 1] + c_y[j, i] + c_y[j + 1, i]
        if i + 1 < nx and k + 1 < n:
            lb[k, 1] = -c_x[j, i + 1]
        if k + nx < n:
            lb[k, bw] = -c_y[j + 1, i]
    return lb


@njit(cache=True, error_model="numpy")
def band_cholesky(lb):
    """The Cholesky factor L of a band matrix in lower band storage, in the same storage (a copy):
    about n bw^2 / 2 multiply-adds."""
    lb = lb.copy()
    n, w = lb.shape
    bw = w - 1
    for k in range(n):  # right-looking: each column updates the band below it
        d = np.sqrt(lb[k, 0])
        lb[k, 0] = d
        m = min(bw, n - 1 - k)
        for t in range(1, m + 1):
            lb[k, t] /= d
        for t2 in range(1, m + 1):
            l2 = lb[k, t2]
            if l2 != 0.0:
                for t1 in range(t2, m + 1):
                    lb[k + t2, t1 - t2] -= lb[k, t1] * l2
    return lb


@njit(cache=True, error_model="numpy")
def band_solve(factor, b):
    """x with L L^T x = b for the factor of `band_cholesky`: 2 n bw multiply-adds."""
    n, w = factor.shape
    bw = w - 1
    x = b.copy()
    for k in range(n):  # L y = b
        x[k] /= factor[k, 0]
        for t in range(1, min(bw, n - 1 - k) + 1):
            x[k + t] -= factor[k, t] * x[k]
    for k in range(n - 1, -1, -1):  # L^T x = y
        s = x[k]
        for t in range(1, min(bw, n - 1 - k) + 1):
            s -= factor[k, t] * x[k + t]
        x[k] = s / factor[k, 0]
    return x


@njit(cache=True, error_model="numpy")
def band_multiply(lb, x):
    """A x for the p' matrix of `pressure_matrix` (symmetric; only its diagonals 0, 1 and bw are
    non-zero: the five-point stencil)."""
    n, w = lb.shape
    bw = w - 1
    y = np.empty(n)
    for k in range(n):
        y[k] = lb[k, 0] * x[k]
    for k in range(n - 1):
        a = lb[k, 1]
        y[k + 1] += a * x[k]
        y[k] += a * x[k + 1]
    for k in range(n - bw):
        a = lb[k, bw]
        y[k + bw] += a * x[k]
        y[k] += a * x[k + bw]
    return y


@njit(cache=True, error_model="numpy")
def preconditioned_cg(lb, factor, b, rtol, max_iter):
    """Conjugate gradients on A x = b from x = 0, preconditioned by a Cholesky factor of a nearby
    matrix; stops when |r| <= rtol |b| (2-norms). Returns (x, iterations, converged)."""
    n = b.shape[0]
    x = np.zeros(n)
    r = b.copy()
    limit = rtol * np.sqrt(np.dot(b, b))
    if np.sqrt(np.dot(r, r)) <= limit:
        return x, 0, True
    z = band_solve(factor, r)
    d = z.copy()
    rz = np.dot(r, z)
    for it in range(1, max_iter + 1):
        q = band_multiply(lb, d)
        alpha = rz / np.dot(d, q)
        x += alpha * d
        r -= alpha * q
        if np.sqrt(np.dot(r, r)) <= limit:
            return x, it, True
        z = band_solve(factor, r)
        rz_new = np.dot(r, z)
        d = z + (rz_new / rz) * d
        rz = rz_new
    return x, max_iter, False


RTOL = 1e-10  # CG stops at |r| <= RTOL |b'|
MAX_CG = 8  # CG iterations before the factor is renewed


@njit(cache=True, error_model="numpy")
def pressure_solve(c_x, c_y, rhs, factor):
    """One p' solve of a gas step (eq 3-30): (p' (ny, nx) with p' = 0 in the last cell, the factor
    to keep, CG iterations taken, whether it factorised).

    The first solve of a step (factor of 0 rows) factorises the matrix (banded Cholesky) and solves
    directly; the matrix then changes only a little from one SIMPLE iteration to the next, so later
    solves run conjugate gradients preconditioned with that factor, to |r| <= RTOL |b'| (a few band
    solves instead of a factorisation, which costs bw / 4 of them), and factorise afresh when CG
    needs more than MAX_CG iterations. Deterministic: the same systems give the same bits, so the
    serial step and the slab step (`parallel.gas_slabs`) agree.
    """
    ny, nx = rhs.shape
    lb = pressure_matrix(c_x, c_y)
    n = lb.shape[0]
    b = np.empty(n)
    for k in range(n):
        b[k] = rhs[k // nx, k % nx]
    its = 0
    solved = False
    x = b
    if factor.shape[0] == n:
        x, its, solved = preconditioned_cg(lb, factor, b, RTOL, MAX_CG)
    factorised = not solved
    if factorised:
        factor = band_cholesky(lb)
        x = band_solve(factor, b)
    p = np.zeros((ny, nx))
    for k in range(n):
        p[k // nx, k % nx] = x[k]
    return p, factor, its, factorised

