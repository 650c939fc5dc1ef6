"""The p' solve (eq 3-30) by conjugate gradients preconditioned with one geometric multigrid V-cycle,
built from row operations so that a row-slab decomposition can run it (issue 12, item 2).

The system is the one of `linear.pressure_matrix`: per cell (j, i)

    (c_x[j,i] + c_x[j,i+1] + c_y[j,i] + c_y[j+1,i]) p_P - c_x[j,i] p_W - c_x[j,i+1] p_E
        - c_y[j,i] p_S - c_y[j+1,i] p_N = b[j,i],

face coefficients c_x (ny, nx+1) and c_y (ny+1, nx), zero on the boundary faces: all Neumann, so
singular with the constants as null space. Here it is solved on the zero-mean subspace: the rhs is
projected to zero mean (b - mean b: a rhs with a nonzero mean has no solution; the projection solves
the nearest consistent system, whereas `linear.pressure_solve` puts the whole inconsistency in the
dropped last cell), every preconditioned residual z is projected, so every search direction and
iterate is zero-mean (up to rounding), and the returned p' is shifted to p' = 0 in the last cell, as
`linear.pressure_solve` returns it (only differences of p' enter the corrections).

Multigrid (`mg_setup`, `v_cycle`):
- Levels: semi-coarsening in y only. Coarse row J of a level is the fine rows 2J and 2J+1 (the last
  coarse row is a single fine row when the fine level has an odd count). Coarse c_x = the sum of the
  fine rows' c_x (the x faces of a coarse cell are the fine faces stacked). Coarse c_y is
  re-discretised (not Galerkin: the piecewise-constant Galerkin c_y would be the fine face's c_y,
  twice too stiff): HARMONIC (default) takes the conductance of the path between the two coarse
  centres, the fine face resistances 1/c_y in series, each weighted by the fraction of its
  centre-to-centre interval the path covers (uniform c gives c/2; a dense/dilute interface gets the
  series value); HALF takes the fine face's c_y scaled by the fine/coarse centre distance ratio
  (c/2 on uniform rows). Levels stop at `coarse_rows` rows or fewer.
- Smoother: x-line zebra Gauss-Seidel. Each cell row is one tridiagonal solve in i with the c_x
  couplings (its factorisation is precomputed), the c_y couplings to the rows below and above taken
  from the current iterate; all even rows, then all odd rows. Post-smoothing takes the colours in
  the opposite order (odd, then even), the adjoint of the pre-smoother, so that the V-cycle is a
  symmetric preconditioner (tested).
- Transfer: CONSTANT prolongation (each fine row takes its coarse row's value) with restriction =
  the sum of the fine residuals of the coarse row (its transpose), or LINEAR prolongation in y
  (between coarse row centres, constant beyond the first and last) with its transpose as the
  restriction. Both keep the residual's sum (restricting a zero-sum residual gives a zero-sum one).
- Coarsest level: banded Cholesky of `linear.pressure_matrix` (the last cell pinned), factorised once
  in `mg_setup`; the solution then has its mean removed.

Row operations and halos (what a slab owning rows [a, b) of a level exchanges). Every operation
below writes rows of its level independently (`j0`, `j1` arguments) and reads only the rows listed:
- `smooth_colour` on row j reads x rows j-1 and j+1 (the other colour): a halo refresh of x after
  each colour (before the next colour, before `residual_rows`, and before the next cycle's sweep).
- `residual_rows` (and `apply_rows`, the CG product A d) on row j reads rows j-1, j, j+1 of x (of d):
  the halo of x after the last pre-smoothing colour; the halo of d after d is updated.
- `restrict_rows` for coarse row J reads the fine residual rows 2J, 2J+1 (CONSTANT) or 2J-1 .. 2J+2
  (LINEAR): a residual halo before restriction unless the slab starts on an even fine row (and,
  for LINEAR, always one row each side).
- `prolong_rows` for fine row f reads coarse rows f // 2 (and its neighbour for LINEAR): a coarse
  halo before prolongation.
- The coarsest level (and whichever bottom levels have fewer rows than ranks) is gathered whole:
  its rhs rows are gathered, solved on every rank (same bits), rows kept.
- Global sums: `row_partials` fills one partial per row; the total is the sum of the ny partials
  in row order (`sum_rows`), so a slab run that gathers the ny partials gives the serial bits. CG
  needs per iteration: (d, A d), |r|^2, (r, z) and the mean of z, i.e. four gathers of ny doubles
  (two if fused), plus one for the mean of b and |b| at the start.

Stopping: |r| <= max(rtol |b|, atol) (2-norms, b the projected rhs), r the CG recurrence residual.
What the gas step needs (measured on a 10 x 170 bed with a rising bubble, 40 steps of 1e-4 s, the
solve swapped into a scratch copy of gas.solver): PISO's final mass residual (criterion 1e-9 of the
flux scale) was 2e-6, 2e-8, 4e-9, 4e-10 at rtol 1e-6, 1e-8, 1e-9, 1e-10, so PISO needs rtol 1e-10
(its first corrector's b' is of the order of the flux scale); SIMPLE took the same 1701 iterations
and ended on the same p (to 6e-15 of its range) at every rtol from 1e-6 down, its outer iterations
absorbing the inexact p'.

Measured (tests/verification/test_multigrid.py): 12-19 iterations to 1e-10 from 10 x 64 to
66 x 400 on random and bed-like coefficients, independent of ny; per iteration about 30-40 ns per
cell on one core, so the banded Cholesky solve is faster below about 33 x 200 cells and MG-CG above
(3.4x at 66 x 400).
"""

import numpy as np
from numba import njit

from fluidsweep.gas.linear import band_cholesky, band_solve, pressure_matrix

HARMONIC = 0  # coarse c_y: the fine face resistances in series between the coarse centres
HALF = 1  # coarse c_y: the fine face's c_y times fine / coarse centre distance
CONSTANT = 0  # piecewise-constant prolongation, summing restriction
LINEAR = 1  # linear prolongation in y, its transpose as restriction

RTOL = 1e-10
MAX_ITER = 100
LINES = 8  # rows of one colour whose line solves `smooth_colour` interleaves


# --- row-ordered global sums ---------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def row_partials(a, b, partial, j0, j1):
    """partial[j] = sum_i a[j, i] b[j, i] (left to right) for the rows j0 <= j < j1."""
    nx = a.shape[1]
    for j in range(j0, j1):
        s = 0.0
        for i in range(nx):
            s += a[j, i] * b[j, i]
        partial[j] = s


@njit(cache=True, error_model="numpy")
def row_sums(a, partial, j0, j1):
    """partial[j] = sum_i a[j, i] (left to right) for the rows j0 <= j < j1."""
    nx = a.shape[1]
    for j in range(j0, j1):
        s = 0.0
        for i in range(nx):
            s += a[j, i]
        partial[j] = s


@njit(cache=True, error_model="numpy")
def sum_rows(partial):
    """The total of per-row partial sums, bottom row to top: the gas's global summation order
    (`linear.row_order_sum`)."""
    total = 0.0
    for j in range(partial.shape[0]):
        total += partial[j]
    return total


@njit(cache=True, error_model="numpy")
def row_dot(a, b, partial):
    """(a, b) of two (rows, nx) fields in row order."""
    row_partials(a, b, partial, 0, a.shape[0])
    return sum_rows(partial[:a.shape[0]])


@njit(cache=True, error_model="numpy")
def row_mean(a, partial):
    """The mean of a (rows, nx) field, summed in row order."""
    row_sums(a, partial, 0, a.shape[0])
    return sum_rows(partial[:a.shape[0]]) / (a.shape[0] * a.shape[1])


# --- row operations of one level -----------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def apply_rows(cx, cy, x, y, j0, j1):
    """y = A x on the rows j0 <= j < j1 of a level (reads x rows j0-1 .. j1)."""
    ny, nx = x.shape
    for j in range(j0, j1):
        for i in range(nx):
            w = cx[j, i]
            e = cx[j, i + 1]
            s = cy[j, i]
            n = cy[j + 1, i]
            acc = (w + e + s + n) * x[j, i]
            if i > 0:
                acc -= w * x[j, i - 1]
            if i + 1 < nx:
                acc -= e * x[j, i + 1]
            if j > 0:
                acc -= s * x[j - 1, i]
            if j + 1 < ny:
                acc -= n * x[j + 1, i]
            y[j, i] = acc


@njit(cache=True, error_model="numpy")
def residual_rows(cx, cy, x, b, res, j0, j1):
    """res = b - A x on the rows j0 <= j < j1 of a level (reads x rows j0-1 .. j1)."""
    apply_rows(cx, cy, x, res, j0, j1)
    nx = x.shape[1]
    for j in range(j0, j1):
        for i in range(nx):
            res[j, i] = b[j, i] - res[j, i]


@njit(cache=True, error_model="numpy")
def line_factors(cx, cy, cp, inv, j0, j1):
    """The Thomas factorisation of each row's tridiagonal (diagonal sum of the four faces,
    off-diagonals -c_x): cp the modified upper coefficients, inv the inverse pivots."""
    nx = cp.shape[1]
    for j in range(j0, j1):
        prev = 0.0
        for i in range(nx):
            d = cx[j, i] + cx[j, i + 1] + cy[j, i] + cy[j + 1, i]
            piv = d + cx[j, i] * prev  # minus the lower coefficient -c_x[j, i] times the previous cp
            inv[j, i] = 1.0 / piv
            prev = -cx[j, i + 1] * inv[j, i]
            cp[j, i] = prev


@njit(cache=True, error_model="numpy")
def smooth_colour(cx, cy, cp, inv, x, b, colour, j0, j1):
    """One zebra colour of x-line Gauss-Seidel: every row j0 <= j < j1 with j % 2 == colour solved
    exactly in i with the rows j-1 and j+1 held at their current values. The rows of a colour are
    independent: LINES of them go through each step of the recurrences together (the same operations
    per row as one at a time, so the same bits), so that their dependent chains overlap."""
    ny, nx = x.shape
    start = j0 + ((j0 + colour) & 1)
    for first in range(start, j1, 2 * LINES):
        last = min(j1, first + 2 * LINES)
        for i in range(nx):  # forward: d'_i = (d_i + c_x[j,i] d'_{i-1}) / pivot_i
            for j in range(first, last, 2):
                d = b[j, i]
                if j > 0:
                    d += cy[j, i] * x[j - 1, i]
                if j + 1 < ny:
                    d += cy[j + 1, i] * x[j + 1, i]
                prev = x[j, i - 1] if i > 0 else 0.0
                x[j, i] = (d + cx[j, i] * prev) * inv[j, i]
        for i in range(nx - 2, -1, -1):  # back: x_i = d'_i - cp_i x_{i+1}
            for j in range(first, last, 2):
                x[j, i] -= cp[j, i] * x[j, i + 1]


@njit(cache=True, error_model="numpy")
def restrict_rows(res, pj, pk, pw, bc, j0, j1):
    """Coarse rhs rows j0 <= J < j1: bc[J] = sum over fine rows f of the weight of coarse row J in
    f's prolongation (pj[f] with 1 - pw[f], pk[f] with pw[f]) times res[f], f ascending over
    2J-1 .. 2J+2: the transpose of `prolong_rows`."""
    nf, nx = res.shape
    for J in range(j0, j1):
        for i in range(nx):
            bc[J, i] = 0.0
        for f in range(max(0, 2 * J - 1), min(nf, 2 * J + 3)):
            w = 0.0
            if pj[f] == J:
                w += 1.0 - pw[f]
            if pk[f] == J:
                w += pw[f]
            if w != 0.0:
                for i in range(nx):
                    bc[J, i] += w * res[f, i]


@njit(cache=True, error_model="numpy")
def prolong_rows(xc, pj, pk, pw, x, j0, j1):
    """x[f] += (1 - pw[f]) xc[pj[f]] + pw[f] xc[pk[f]] for the fine rows j0 <= f < j1."""
    nx = x.shape[1]
    for f in range(j0, j1):
        a = pj[f]
        k = pk[f]
        w = pw[f]
        if w == 0.0:
            for i in range(nx):
                x[f, i] += xc[a, i]
        else:
            for i in range(nx):
                x[f, i] += (1.0 - w) * xc[a, i] + w * xc[k, i]


# --- hierarchy -----------------------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def level_geometry(ny, coarse_rows):
    """The levels of a column of ny unit rows: (rows per level, row offsets of the levels in the
    concatenated arrays, height and centre of every row of every level, in fine-row units)."""
    counts = [ny]
    while counts[-1] > coarse_rows and counts[-1] > 1:
        counts.append((counts[-1] + 1) // 2)
    nlev = len(counts)
    nyl = np.empty(nlev, dtype=np.int64)
    roff = np.zeros(nlev + 1, dtype=np.int64)
    for l in range(nlev):
        nyl[l] = counts[l]
        roff[l + 1] = roff[l] + counts[l]
    height = np.zeros(roff[nlev])
    centre = np.zeros(roff[nlev])
    for j in range(ny):
        height[j] = 1.0
        centre[j] = j + 0.5
    for l in range(nlev - 1):
        f0, nf, c0, nc = roff[l], nyl[l], roff[l + 1], nyl[l + 1]
        bottom = centre[f0] - 0.5 * height[f0]
        for J in range(nc):
            for f in range(2 * J, min(2 * J + 2, nf)):
                height[c0 + J] += height[f0 + f]
            centre[c0 + J] = bottom + 0.5 * height[c0 + J]
            bottom += height[c0 + J]
    return nyl, roff, height, centre


@njit(cache=True, error_model="numpy")
def coarse_cx_row(cx_f, cx_c, J, f):
    """Coarse c_x row J = the sum of the fine rows 2J, 2J + 1 (rows of the given arrays; f the fine
    row 2J, the second fine row taken where the fine array has it)."""
    for i in range(cx_c.shape[1]):
        cx_c[J, i] = 0.0
    for k in range(f, min(f + 2, cx_f.shape[0])):
        for i in range(cx_c.shape[1]):
            cx_c[J, i] += cx_f[k, i]


@njit(cache=True, error_model="numpy")
def coarse_cy_row(cy_f, cy_c, Jl, J, nf, fo, cen_f, cen_c, coarse):
    """Coarse c_y on the interior coarse face J (global; local row Jl of cy_c) from the fine faces
    (cy_f local, global face f at local f - fo) and the row centres cen_f, cen_c (global) of the
    two levels: HARMONIC or HALF (module docstring)."""
    y0, y1 = cen_c[J - 1], cen_c[J]
    for i in range(cy_c.shape[1]):
        if coarse == HALF:
            f = 2 * J
            cy_c[Jl, i] = (cy_f[f - fo, i] * (cen_f[f] - cen_f[f - 1]) / (y1 - y0))
        else:
            resist = 0.0
            blocked = False
            for f in range(max(1, 2 * J - 1), min(nf, 2 * J + 2)):
                lo, hi = cen_f[f - 1], cen_f[f]
                cover = min(hi, y1) - max(lo, y0)
                if cover > 0.0:
                    c = cy_f[f - fo, i]
                    if c <= 0.0:
                        blocked = True
                    else:
                        resist += cover / (hi - lo) / c
            cy_c[Jl, i] = 0.0 if blocked or resist == 0.0 else 1.0 / resist


@njit(cache=True, error_model="numpy")
def mg_setup(c_x, c_y, coarse_rows=2, coarse_cy=HARMONIC, prolong=CONSTANT):
    """The multigrid hierarchy of the p' matrix with face coefficients c_x (ny, nx+1), c_y (ny+1, nx)
    (zero on the boundary faces), for `mg_solve`: a tuple of arrays (per level concatenated by rows,
    level l in rows roff[l]:roff[l+1], its y faces in rows roff[l]+l : roff[l+1]+l+1).

    A matrix that serves several solves (PISO's correctors) is set up once. Cost: O(nx ny) plus the
    coarsest factorisation (nx^3 coarse_rows / 2).
    """
    nyl, roff, height, centre = level_geometry(c_x.shape[0], coarse_rows)
    return hierarchy(c_x, c_y, nyl, roff, height, centre, coarse_cy, prolong)


@njit(cache=True, error_model="numpy")
def hierarchy(c_x, c_y, nyl, roff, height, centre, coarse_cy=HARMONIC, prolong=CONSTANT):
    """`mg_setup` for levels given by `level_geometry` (or the levels from some level on, whose
    rows have the given heights and centres: a slab run's gathered bottom levels)."""
    ny, nx = c_x.shape[0], c_y.shape[1]
    nlev = nyl.shape[0]
    rows = roff[nlev]
    cx = np.zeros((rows, nx + 1))
    cy = np.zeros((rows + nlev, nx))
    pj = np.zeros(rows, dtype=np.int64)
    pk = np.zeros(rows, dtype=np.int64)
    pw = np.zeros(rows)
    cx[0:ny] = c_x
    cy[0:ny + 1] = c_y
    for l in range(nlev - 1):
        f0, nf = roff[l], nyl[l]
        c0, nc = roff[l + 1], nyl[l + 1]
        g0, h0 = f0 + l, c0 + l + 1  # first y-face row of the fine and the coarse level
        for J in range(nc):
            coarse_cx_row(cx[f0:f0 + nf], cx[c0:c0 + nc], J, 2 * J)
        for J in range(1, nc):  # interior coarse faces; the boundary rows stay zero
            coarse_cy_row(cy[g0:g0 + nf + 1], cy[h0:h0 + nc + 1], J, J, nf, 0, centre[f0:f0 + nf],
                      centre[c0:c0 + nc], coarse_cy)
        for f in range(nf):  # how the fine rows take the coarse correction
            J = f // 2
            pj[f0 + f] = J
            pk[f0 + f] = J
            if prolong == LINEAR:
                y = centre[f0 + f]
                yc = centre[c0 + J]
                if y < yc and J > 0:
                    pk[f0 + f] = J - 1
                    pw[f0 + f] = (yc - y) / (yc - centre[c0 + J - 1])
                elif y > yc and J + 1 < nc:
                    pk[f0 + f] = J + 1
                    pw[f0 + f] = (y - yc) / (centre[c0 + J + 1] - yc)
    cp = np.zeros((rows, nx))
    inv = np.zeros((rows, nx))
    for l in range(nlev - 1):
        r0 = roff[l]
        line_factors(cx[r0:roff[l + 1]], cy[r0 + l:roff[l + 1] + l + 1], cp[r0:roff[l + 1]],
                     inv[r0:roff[l + 1]], 0, nyl[l])
    last = nlev - 1
    factor = band_cholesky(pressure_matrix(cx[roff[last]:rows], cy[roff[last] + last:rows + last + 1]))
    return nyl, roff, cx, cy, cp, inv, pj, pk, pw, factor


@njit(cache=True, error_model="numpy")
def coarsest_solve(factor, b, x, partial):
    """x = the zero-mean solution of the coarsest level for a zero-sum b: the banded Cholesky solve
    with the last cell pinned, then its mean removed."""
    nyc, nx = b.shape
    n = nyc * nx - 1
    v = np.empty(n)
    for k in range(n):
        v[k] = b[k // nx, k % nx]
    v = band_solve(factor, v)
    for k in range(n):
        x[k // nx, k % nx] = v[k]
    x[nyc - 1, nx - 1] = 0.0
    m = row_mean(x, partial)
    for j in range(nyc):
        for i in range(nx):
            x[j, i] -= m


@njit(cache=True, error_model="numpy")
def v_cycle(h, r, z, X, B, Rs, partial, nu1, nu2):
    """z = one V(nu1, nu2)-cycle applied to r (fine level, zero initial guess); X, B, Rs are
    (all rows, nx) work arrays. The sequence, with the halo exchanges a slab run needs (module
    docstring), per level l from the finest down:
        pre-smooth nu1 times: colour 0 [halo x], colour 1 [halo x];
        residual; [halo res]; restrict to level l+1;
    the coarsest solve [gathered]; then per level from the coarsest-but-one up:
        [halo coarse x]; prolong and add; post-smooth nu2 times: colour 1 [halo x], colour 0 [halo x].
    """
    nyl, roff, cx, cy, cp, inv, pj, pk, pw, factor = h
    nlev = nyl.shape[0]
    ny, nx = r.shape
    for j in range(ny):
        for i in range(nx):
            B[j, i] = r[j, i]
    for l in range(nlev - 1):
        a, e, n = roff[l], roff[l + 1], nyl[l]
        xl, bl, rl = X[a:e], B[a:e], Rs[a:e]
        cxl, cyl, cpl, invl = cx[a:e], cy[a + l:e + l + 1], cp[a:e], inv[a:e]
        xl[:] = 0.0
        for _ in range(nu1):
            smooth_colour(cxl, cyl, cpl, invl, xl, bl, 0, 0, n)
            smooth_colour(cxl, cyl, cpl, invl, xl, bl, 1, 0, n)
        residual_rows(cxl, cyl, xl, bl, rl, 0, n)
        c0, c1 = roff[l + 1], roff[l + 2]
        restrict_rows(rl, pj[a:e], pk[a:e], pw[a:e], B[c0:c1], 0, nyl[l + 1])
    last = nlev - 1
    coarsest_solve(factor, B[roff[last]:roff[last + 1]], X[roff[last]:roff[last + 1]], partial)
    for l in range(nlev - 2, -1, -1):
        a, e, n = roff[l], roff[l + 1], nyl[l]
        xl, bl = X[a:e], B[a:e]
        cxl, cyl, cpl, invl = cx[a:e], cy[a + l:e + l + 1], cp[a:e], inv[a:e]
        prolong_rows(X[roff[l + 1]:roff[l + 2]], pj[a:e], pk[a:e], pw[a:e], xl, 0, n)
        for _ in range(nu2):
            smooth_colour(cxl, cyl, cpl, invl, xl, bl, 1, 0, n)
            smooth_colour(cxl, cyl, cpl, invl, xl, bl, 0, 0, n)
    for j in range(ny):
        for i in range(nx):
            z[j, i] = X[j, i]


# --- CG ------------------------------------------------------------------------------------------

@njit(cache=True, error_model="numpy")
def mg_solve(h, rhs, rtol=RTOL, max_iter=MAX_ITER, nu1=1, nu2=1, atol=0.0):
    """p' for the hierarchy h of `mg_setup` and b' = rhs (ny, nx), by CG preconditioned with one
    V(nu1, nu2)-cycle, from p' = 0, until |r| <= max(rtol |b|, atol) (2-norms; b = rhs minus its
    mean). A caller that needs sum |r| <= m (a mass balance per cell, PISO's 1e-9 of the flux
    scale) can pass atol = m / sqrt(nx ny), since sum |r| <= sqrt(nx ny) |r|.

    Returns (p', iterations, converged, |r| / |b|), p' = 0 in the last cell. The sequence per
    iteration, with the slab run's exchanges: q = A d [halo d before]; (d, q) [gather ny partials];
    x += alpha d, r -= alpha q; |r|^2 [gather]; z = V(r); mean z [gather]; z -= mean; (r, z) [gather];
    d = z + beta d [halo d].
    """
    nyl, roff, cx, cy = h[0], h[1], h[2], h[3]
    ny, nx = rhs.shape
    rows = roff[nyl.shape[0]]
    X = np.empty((rows, nx))
    B = np.empty((rows, nx))
    Rs = np.empty((rows, nx))
    partial = np.empty(ny)
    cx0, cy0 = cx[0:ny], cy[0:ny + 1]
    m = row_mean(rhs, partial)
    r = rhs - m
    x = np.zeros((ny, nx))
    bnorm = np.sqrt(row_dot(r, r, partial))
    limit = max(rtol * bnorm, atol)
    if bnorm == 0.0:
        return x, 0, True, 0.0
    z = np.empty((ny, nx))
    q = np.empty((ny, nx))
    v_cycle(h, r, z, X, B, Rs, partial, nu1, nu2)
    zm = row_mean(z, partial)
    z -= zm
    d = z.copy()
    rz = row_dot(r, z, partial)
    rnorm = bnorm
    for it in range(1, max_iter + 1):
        apply_rows(cx0, cy0, d, q, 0, ny)
        alpha = rz / row_dot(d, q, partial)
        for j in range(ny):
            for i in range(nx):
                x[j, i] += alpha * d[j, i]
                r[j, i] -= alpha * q[j, i]
        rnorm = np.sqrt(row_dot(r, r, partial))
        if rnorm <= limit:
            _pin_last(x)
            return x, it, True, rnorm / bnorm
        v_cycle(h, r, z, X, B, Rs, partial, nu1, nu2)
        zm = row_mean(z, partial)
        z -= zm
        rz_new = row_dot(r, z, partial)
        beta = rz_new / rz
        rz = rz_new
        for j in range(ny):
            for i in range(nx):
                d[j, i] = z[j, i] + beta * d[j, i]
    _pin_last(x)
    return x, max_iter, False, rnorm / bnorm


@njit(cache=True, error_model="numpy")
def _pin_last(x):
    """Shift x by a constant so that its last cell is 0 (the reference of `linear.pressure_solve`)."""
    ny, nx = x.shape
    s = x[ny - 1, nx - 1]
    for j in range(ny):
        for i in range(nx):
            x[j, i] -= s


@njit(cache=True, error_model="numpy")
def mg_pressure_solve(c_x, c_y, rhs, rtol=RTOL, max_iter=MAX_ITER):
    """One p' solve: `mg_setup` then `mg_solve` with the defaults. Returns (p', iterations,
    converged, |r| / |b|)."""
    h = mg_setup(c_x, c_y, 2, HARMONIC, CONSTANT)
    return mg_solve(h, rhs, rtol, max_iter, 1, 1, 0.0)
