"""Linear solvers of the SIMPLE step (thesis 3.1.2).

- Momentum (eq 3-9 for u_x and u_y): red-black Gauss-Seidel sweeps. The thesis uses lexicographic
  Gauss-Seidel; red-black ordering updates each colour from the other colour only, so a sweep gives
  the same numbers however the grid is later split into slabs (issue 5), at the same cost.
- Pressure correction (eq 3-30): a global direct solve, banded Cholesky in numba (about
  nx^3 ny / 2 multiply-adds, linear in the height of the column, where Gauss-Seidel needs O(ny^2)
  sweeps; no BLAS threads, which oversubscribe a shared machine badly). Its answer is independent of
  any decomposition; on several ranks the face coefficients and b' are gathered for it. The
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
    m, n = u.shape
    for _ in range(sweeps):
        for colour in range(2):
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
def residual_sums(u, a_e, a_w, a_n, a_s, a_p, b, j0, j1, i0, i1):
    """(sum |a_p u_P - sum a_nb u_nb - b|, sum |a_p u_P| + sum |b|) over the block, as in
    `rb_gauss_seidel`: the absolute residual and the scale it is normalised by."""
    m, n = u.shape
    res = 0.0
    scale = 0.0
    for j in range(j0, j1):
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
            res += abs(a_p[j, i] * u[j, i] - acc)
            scale += abs(a_p[j, i] * u[j, i]) + abs(b[j, i])
    return res, scale


@njit(cache=True, error_model="numpy")
def pressure_correction(c_x, c_y, rhs):
    """Solve the p' equation (eq 3-30) on an (ny, nx) grid by banded Cholesky factorisation.

    c_x (ny, nx+1) and c_y (ny+1, nx) are the face coefficients rho eps A d of eqs 3-31 to 3-34 (zero
    on boundary faces), rhs (ny, nx) is b' of eq 3-36. Cells are numbered k = j nx + i, so the matrix
    is symmetric with half-bandwidth nx (the narrow direction of a bed). The last cell is removed
    (p' = 0 there), which leaves a symmetric positive definite matrix. Returns p' (ny, nx).
    """
    ny, nx = rhs.shape
    n = nx * ny - 1  # unknowns: every cell but the last
    bw = nx
    lb = np.zeros((n, bw + 1))  # lb[k, t] = A[k + t, k], then L[k + t, k] (column storage)
    for k in range(n):
        j, i = k // nx, k % nx
        lb[k, 0] = c_x[j, i] + c_x[j, i + 1] + c_y[j, i] + c_y[j + 1, i]
        if i + 1 < nx and k + 1 < n:
            lb[k, 1] = -c_x[j, i + 1]
        if k + nx < n:
            lb[k, bw] = -c_y[j + 1, i]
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
    x = np.zeros(n + 1)
    for k in range(n):
        x[k] = rhs[k // nx, k % nx]
    for k in range(n):  # L y = b
        x[k] /= lb[k, 0]
        for t in range(1, min(bw, n - 1 - k) + 1):
            x[k + t] -= lb[k, t] * x[k]
    for k in range(n - 1, -1, -1):  # L^T x = y
        s = x[k]
        for t in range(1, min(bw, n - 1 - k) + 1):
            s -= lb[k, t] * x[k + t]
        x[k] = s / lb[k, 0]
    return x.reshape(ny, nx)
