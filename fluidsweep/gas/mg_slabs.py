"""The p' solve of `multigrid` (CG preconditioned with the y-semi-coarsening V-cycle, constant
prolongation) on row slabs, compiled with its messages (`halo`): the serial `multigrid.mg_solve`'s
bits on any number of ranks. The gas kernels call it for `SimpleControls.pressure_solver` =
"multigrid" on every decomposition, one slab covering the grid included.

Rank r owns rows [B_l[r], B_l[r + 1]) of level l, B_0 the gas slab's row bounds and
B_{l+1} = ceil(B_l / 2) (coarse row J is fine rows 2J, 2J + 1, owned where 2J is), with one halo
row (and y face) on each side where a neighbour exists: the frame of `gas_slabs.SlabLayout` on the
fine level. The levels on which every rank owns at least MIN_ROWS rows are split (D of them; D = 0
when the grid has a single level); level D is gathered whole onto every rank, which runs the serial
V-cycle from there down (`multigrid.v_cycle` on `multigrid.hierarchy` of the gathered level, with
its rows' heights and centres), so the bottom of the cycle costs one gather of n_D x nx values.
Every split operation is the serial row operation on the rank's own rows, with the halo refreshes
listed in the docstring of `multigrid` (one after each smoothing colour, one of the residual before
restriction, one of the coefficients per level at set-up; a level's y-face coefficients take the
gas's face halos, `halo.refresh`). Global sums are per-row partial sums gathered (ny values) and
added in row order (`multigrid.sum_rows`), as the serial solve adds them. The CG update of d also
runs on the halo rows, whose z and d are current, so A d needs no refresh; the prolongation also
corrects the halo rows (from the coarse halo).
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.typed import List

from fluidsweep.gas import multigrid as mg
from fluidsweep.gas.halo import Slab, bcast, gather_rows, refresh

MIN_ROWS = 2  # a level is split over the ranks while each owns at least this many rows
FIELD = types.float64[:, ::1]  # a level's arrays, in the typed lists of the hierarchy


@njit(cache=True, error_model="numpy")
def restrict_constant(res, bc, j0, j1, nf, fo, co):
    """`multigrid.restrict_rows` with CONSTANT transfer for the global coarse rows j0 <= J < j1 in
    frames offset by fo (fine) and co (coarse): bc[J] = res[2J] + res[2J + 1] (weights 1)."""
    nx = res.shape[1]
    for J in range(j0, j1):
        for i in range(nx):
            bc[J - co, i] = 0.0
        for f in range(2 * J, min(nf, 2 * J + 2)):
            for i in range(nx):
                bc[J - co, i] += 1.0 * res[f - fo, i]


@njit(cache=True, error_model="numpy")
def prolong_constant(xc, x, j0, j1, fo, co):
    """`multigrid.prolong_rows` with CONSTANT transfer for the global fine rows j0 <= f < j1:
    x[f] += xc[f // 2], in frames offset by fo (fine) and co (coarse)."""
    nx = x.shape[1]
    for f in range(j0, j1):
        for i in range(nx):
            x[f - fo, i] += xc[f // 2 - co, i]


@njit(cache=True, error_model="numpy")
def level_slab(slab, bounds, n_rows):
    """This rank's frame of a level with row bounds `bounds` (K + 1,) and n_rows rows, as a
    `halo.Slab` (neighbours and handles those of the fine slab)."""
    k_ranks = bounds.shape[0] - 1
    r = 0
    while r < k_ranks - 1 and slab.bounds[r + 1] <= slab.off + slab.lo:
        r += 1
    a, b = bounds[r], bounds[r + 1]
    lo = 1 if a > 0 else 0
    return Slab(a - lo, lo, b - a, a == 0, b == n_rows, slab.left, slab.right, bounds.copy(), slab.mpi)


@njit(cache=True, error_model="numpy")
def local_rows(s):
    """Rows of a level's local frame: owned, and a halo row each side where a neighbour is."""
    return s.n + s.lo + (0 if s.top else 1)


@njit(cache=True, error_model="numpy")
def slab_setup(slab, c_x, c_y, stats, coarse_rows=2):
    """`multigrid.mg_setup` (HARMONIC coarse c_y, CONSTANT transfer) on the slab's rows, from the
    owned rows of the gas slab's local c_x (m, nx + 1) and owned y faces of c_y (m + 1, nx) (zero on
    the boundary faces; the halos are refreshed here). Returns the hierarchy for `slab_solve` and
    MPI's error code."""
    nx = c_y.shape[1]
    ny = slab.bounds[-1]
    nyl, roff, height, centre = mg.level_geometry(ny, coarse_rows)
    nlev = nyl.shape[0]
    k_ranks = slab.bounds.shape[0] - 1
    bounds = np.empty((nlev, k_ranks + 1), dtype=np.int64)
    bounds[0] = slab.bounds
    for level in range(1, nlev):
        for r in range(k_ranks + 1):
            bounds[level, r] = (bounds[level - 1, r] + 1) // 2
    split = 0
    while split < nlev - 1 and np.min(bounds[split, 1:] - bounds[split, :-1]) >= MIN_ROWS:
        split += 1
    slabs = List()
    for level in range(split + 1):
        slabs.append(level_slab(slab, bounds[level], nyl[level]))
    F = slabs[0]
    m = local_rows(F)
    cx, cy = np.zeros((m, nx + 1)), np.zeros((m + 1, nx))
    cx[F.lo:F.lo + F.n] = c_x[F.lo:F.lo + F.n]
    cy[F.lo:F.lo + F.n + int(F.top)] = c_y[F.lo:F.lo + F.n + int(F.top)]
    none = np.empty((0, nx))
    err = refresh(F, cx, none, cy, none, stats)
    fine_cx, fine_cy = cx, cy
    cxs, cys = List.empty_list(FIELD), List.empty_list(FIELD)
    cps, invs = List.empty_list(FIELD), List.empty_list(FIELD)
    for level in range(split):
        F, C = slabs[level], slabs[level + 1]
        m, mc = local_rows(F), local_rows(C)
        cp, inv = np.zeros((m, nx)), np.zeros((m, nx))
        mg.line_factors(cx, cy, cp, inv, F.lo, F.lo + F.n)
        cxs.append(cx)
        cys.append(cy)
        cps.append(cp)
        invs.append(inv)
        cx_c, cy_c = np.zeros((mc, nx + 1)), np.zeros((mc + 1, nx))
        f0, c0 = roff[level], roff[level + 1]
        cen_f, cen_c = centre[f0:f0 + nyl[level]], centre[c0:c0 + nyl[level + 1]]
        ca, cb = C.off + C.lo, C.off + C.lo + C.n
        for J in range(ca, cb):
            mg.coarse_cx_row(cx, cx_c, J - C.off, 2 * J - F.off)
            if J > 0:
                mg.coarse_cy_row(cy, cy_c, J - C.off, J, nyl[level], F.off, cen_f, cen_c, mg.HARMONIC)
        if level + 1 < split:
            err |= refresh(C, cx_c, none, cy_c, none, stats)
        cx, cy = cx_c, cy_c
    C = slabs[split]
    _, cx_d, cy_d, e = gather_rows(C, np.empty(0), cx[C.lo:C.lo + C.n].copy(),
                                   cy[C.lo:C.lo + C.n + int(C.top)].copy(), stats)
    r0 = roff[split]
    bottom = mg.hierarchy(cx_d, cy_d, nyl[split:].copy(), roff[split:] - r0, height[r0:].copy(),
                          centre[r0:].copy(), mg.HARMONIC, mg.CONSTANT)
    xs, bs, rs = List.empty_list(FIELD), List.empty_list(FIELD), List.empty_list(FIELD)
    for level in range(split):
        m = local_rows(slabs[level])
        xs.append(np.zeros((m, nx)))
        bs.append(np.zeros((m, nx)))
        rs.append(np.zeros((m, nx)))
    rows = roff[nlev] - r0
    work = (np.empty((rows, nx)), np.empty((rows, nx)), np.empty((rows, nx)), np.empty(max(rows, 1)),
            np.empty((C.n, nx)), np.empty((nyl[split], nx)), none)
    return (slabs, cxs, cys, cps, invs, bottom, xs, bs, rs, work, fine_cx, fine_cy), err | e


@njit(cache=True, error_model="numpy")
def _smooth(h, level, first, nu, stats):
    """nu zebra sweeps of level `level`, colours `first` then 1 - first, a halo refresh after each."""
    slabs, cxs, cys, cps, invs, _, xs, bs, _, work, _, _ = h
    F, x, none = slabs[level], xs[level], work[6]
    cx, cy, cp, inv, b = cxs[level], cys[level], cps[level], invs[level], bs[level]
    err = 0
    for _ in range(nu):
        for colour in (first, 1 - first):
            mg.smooth_colour(cx, cy, cp, inv, x, b, (colour + F.off) & 1, F.lo, F.lo + F.n)
            err |= refresh(F, x, none, none, none, stats)
    return err


@njit(cache=True, error_model="numpy")
def v_cycle(h, r, z, nu1, nu2, stats):
    """z = `multigrid.v_cycle` of r (fine frame arrays; z's halo rows current on return); returns
    MPI's error code. On one rank the bottom level is the rank's own rows: no gather, no copy."""
    slabs, cxs, cys, _, _, bottom, xs, bs, rs, work, _, _ = h
    X, B, R, partial, own, z_d, none = work
    split = len(cxs)
    err = 0
    C = slabs[0]
    if split == 0:  # the fine rows themselves are the gathered level
        own[:] = r[C.lo:C.lo + C.n]
    else:
        bs[0][:] = r
    for level in range(split):
        F, C = slabs[level], slabs[level + 1]
        xs[level][:] = 0.0
        err |= _smooth(h, level, 0, nu1, stats)
        mg.residual_rows(cxs[level], cys[level], xs[level], bs[level], rs[level], F.lo, F.lo + F.n)
        err |= refresh(F, rs[level], none, none, none, stats)
        ca, cb = C.off + C.lo, C.off + C.lo + C.n
        if level + 1 < split:
            restrict_constant(rs[level], bs[level + 1], ca, cb, F.bounds[-1], F.off, C.off)
        else:
            restrict_constant(rs[level], own, ca, cb, F.bounds[-1], F.off, ca)
    e = 0
    if C.bottom and C.top:
        mg.v_cycle(bottom, own, z_d, X, B, R, partial, nu1, nu2)
    else:
        _, b_d, _, e = gather_rows(C, np.empty(0), own, np.empty((C.n + int(C.top), 0)), stats)
        mg.v_cycle(bottom, b_d, z_d, X, B, R, partial, nu1, nu2)
    if split == 0:
        z[:] = z_d[C.off:C.off + z.shape[0]]
        return err | e
    coarse, co = z_d, 0
    for level in range(split - 1, -1, -1):
        F = slabs[level]
        prolong_constant(coarse, xs[level], F.off, F.off + local_rows(F), F.off, co)  # halos too
        err |= _smooth(h, level, 1, nu2, stats)
        coarse, co = xs[level], F.off
    z[:] = xs[0]
    return err | e


@njit(cache=True, error_model="numpy")
def _total(F, partial, stats):
    """The sum over the whole grid of the owned rows' partial sums, in row order: (sum, error); one
    gather of n values per rank (none on one rank)."""
    n = F.n
    if F.bottom and F.top:
        return mg.sum_rows(partial[F.lo:F.lo + n]), 0
    _, whole, _, err = gather_rows(F, np.empty(0), partial[F.lo:F.lo + n].copy().reshape(n, 1),
                                   np.empty((n + int(F.top), 0)), stats)
    return mg.sum_rows(whole[:, 0].copy()), err


@njit(cache=True, error_model="numpy")
def _dot(F, a, b, partial, stats):
    """(a, b) over the owned rows of the fine frame F, in row order: (dot, error)."""
    mg.row_partials(a, b, partial, F.lo, F.lo + F.n)
    return _total(F, partial, stats)


@njit(cache=True, error_model="numpy")
def _mean(F, a, partial, stats):
    """The mean of a over the whole grid (owned rows of F), in row order: (mean, error)."""
    mg.row_sums(a, partial, F.lo, F.lo + F.n)
    total, err = _total(F, partial, stats)
    return total / (F.bounds[-1] * a.shape[1]), err


@njit(cache=True, error_model="numpy")
def slab_solve(h, rhs, rtol, max_iter, nu1, nu2, atol, stats):
    """`multigrid.mg_solve` for b' = rhs on the owned rows of the fine frame (m, nx): (p' on the
    frame's rows, halos included; the top row of p' (nx,), the same on every rank; iterations;
    converged; MPI's error code)."""
    F = h[0][0]
    m, nx = rhs.shape
    partial = np.zeros(m)
    r_in = np.zeros((m, nx))
    r_in[F.lo:F.lo + F.n] = rhs[F.lo:F.lo + F.n]
    mean, err = _mean(F, r_in, partial, stats)
    r = r_in - mean
    x = np.zeros((m, nx))
    rr, e = _dot(F, r, r, partial, stats)
    err |= e
    bnorm = np.sqrt(rr)
    limit = max(rtol * bnorm, atol)
    if bnorm == 0.0:
        return x, np.zeros(nx), 0, True, err
    z, q = np.zeros((m, nx)), np.zeros((m, nx))
    err |= v_cycle(h, r, z, nu1, nu2, stats)
    zm, e = _mean(F, z, partial, stats)
    z -= zm
    d = z.copy()
    rz, e2 = _dot(F, r, z, partial, stats)
    err |= e | e2
    converged, it = False, max_iter
    for k in range(1, max_iter + 1):
        mg.apply_rows(h[10], h[11], d, q, F.lo, F.lo + F.n)
        dq, e = _dot(F, d, q, partial, stats)
        alpha = rz / dq
        for j in range(m):
            for i in range(nx):
                x[j, i] += alpha * d[j, i]
                r[j, i] -= alpha * q[j, i]
        rr, e2 = _dot(F, r, r, partial, stats)
        err |= e | e2
        if np.sqrt(rr) <= limit:
            converged, it = True, k
            break
        err |= v_cycle(h, r, z, nu1, nu2, stats)
        zm, e = _mean(F, z, partial, stats)
        z -= zm
        rz_new, e2 = _dot(F, r, z, partial, stats)
        err |= e | e2
        beta = rz_new / rz
        rz = rz_new
        for j in range(m):
            for i in range(nx):
                d[j, i] = z[j, i] + beta * d[j, i]
    top = x[F.lo + F.n - 1].copy() if F.top else np.empty(nx)
    err |= bcast(F.mpi, top, F.bounds.shape[0] - 2)
    shift = top[-1]
    x -= shift
    return x, top - shift, it, converged, err
