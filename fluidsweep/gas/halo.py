"""The decomposition a gas step runs on, and its messages as calls inside the njit kernels (issue 12
item 6): the one SIMPLE and PISO step of `solver` takes a `Slab`.

A slab is cell rows [a, b) of the ny rows with their halo layers (`parallel.gas_slabs` module
docstring): local row l is global row l + off, local y face l global face l + off; one halo cell row
below where a neighbour is (lo = 1) and one above, one halo y face below and two above. A serial
step passes `whole(ny)`: one slab covering the grid, no halo rows and no MPI handles (mpi = None),
so every halo refresh is skipped and every gather copies the rank's own block: no MPI call is made
and mpi4py is never imported. On K ranks `parallel.gas_slabs` passes its layout with the handles of
`parallel.native.load`, for which `parallel.native` implements the three message calls below
(MPI_Sendrecv, MPI_Allgatherv, MPI_Bcast). Numba picks the implementation by the type of `mpi` when
it compiles a kernel, so the serial and the K-rank steps are one source.

Messages a kernel makes, counted in `stats` (calls, doubles received; and the time its p' solves
take, from the C library's monotonic clock, `now_ns`): `refresh` sends the owned rows next to each
neighbour to it (two MPI_Sendrecv); `gather_rows` is one MPI_Allgatherv that
gives every rank every rank's block, in row order, so that a global sum of per-row partial sums
taken over the gathered rows has the serial bits (`linear.row_order_sum`); `any_rank` is one such
gather of a flag. The split multigrid (`mg_slabs`) broadcasts the top row of p' with `bcast`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.extending import overload

MESSAGES, RECEIVED, SOLVE_NS = 0, 1, 2  # a kernel's stats: MPI calls, doubles received, ns in p' solves
CLOCK_MONOTONIC = 1  # Linux's clock id
_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.intp))


class Slab(NamedTuple):
    """The rows of one rank, as the gas kernels read them (see the module docstring)."""

    off: int  # global row (and y face) of local row (face) 0
    lo: int  # halo rows below the owned ones: 0 on the bottom slab, else 1
    n: int  # owned cell rows
    bottom: bool  # owns row 0 and the inlet face
    top: bool  # owns row ny - 1 and the outlet face ny
    left: int  # the neighbour ranks (MPI_PROC_NULL at the ends of the column)
    right: int
    bounds: np.ndarray  # int64 (K + 1,): every rank's owned rows [bounds[r], bounds[r + 1])
    mpi: object  # `parallel.native.load`'s handles; None on one rank


def whole(ny: int) -> Slab:
    """The one slab of a serial step: all ny rows, no neighbours, no MPI."""
    return Slab(0, 0, ny, True, True, -1, -1, np.array([0, ny], dtype=np.int64), None)


# --- the three message calls: stubs, and their one-rank implementations (mpi None) ---------------

def sendrecv(mpi, send, dest, recv, source):
    """Send the float array `send` to rank `dest`, receive `recv` from rank `source`; returns MPI's
    error code. Compiled code only; one rank: nothing is sent."""
    raise TypeError("halo.sendrecv is callable only from numba-compiled code")


def allgatherv(mpi, send, recv, counts, displs):
    """recv[displs[r]:displs[r] + counts[r]] = rank r's `send`, on every rank; returns MPI's error
    code. Compiled code only; one rank: recv starts with send."""
    raise TypeError("halo.allgatherv is callable only from numba-compiled code")


def bcast(mpi, buf, root):
    """The float array `buf` of rank `root` into `buf` on every rank; returns MPI's error code.
    Compiled code only; one rank: buf is left as it is."""
    raise TypeError("halo.bcast is callable only from numba-compiled code")


@overload(sendrecv)
def _sendrecv_one_rank(mpi, send, dest, recv, source):
    if isinstance(mpi, types.NoneType):
        return lambda mpi, send, dest, recv, source: 0


@overload(allgatherv)
def _allgatherv_one_rank(mpi, send, recv, counts, displs):
    if isinstance(mpi, types.NoneType):
        def impl(mpi, send, recv, counts, displs):
            recv[:send.size] = send
            return 0
        return impl


@overload(bcast)
def _bcast_one_rank(mpi, buf, root):
    if isinstance(mpi, types.NoneType):
        return lambda mpi, buf, root: 0


# --- what the kernels call -----------------------------------------------------------------------

@njit(cache=True)
def now_ns():
    """The monotonic clock (clock_gettime), in nanoseconds: timing from compiled code."""
    ts = np.zeros(2, dtype=np.int64)  # struct timespec: seconds, nanoseconds
    _clock_gettime(CLOCK_MONOTONIC, ts.ctypes.data)
    return ts[0] * 1_000_000_000 + ts[1]


@njit(cache=True)
def unknown_rows(slab):
    """The momentum unknowns' rows in the local frame: u_x on the owned rows, u_y on the owned
    interior faces (xj0, xj1, yj0, yj1)."""
    return slab.lo, slab.lo + slab.n, slab.lo + int(slab.bottom), slab.lo + slab.n


@njit(cache=True)
def _put_halo_rows(a, buf, k, first, last):
    """Copy rows first .. last - 1 of a into buf from k on; returns the next position."""
    for j in range(first, last):
        for i in range(a.shape[1]):
            buf[k] = a[j, i]
            k += 1
    return k


@njit(cache=True)
def _take_halo_rows(a, buf, k, first, last):
    """Rows first .. last - 1 of a from buf, from k on; returns the next position."""
    for j in range(first, last):
        for i in range(a.shape[1]):
            a[j, i] = buf[k]
            k += 1
    return k


@njit(cache=True)
def refresh(slab, c1, c2, f1, f2, stats):
    """Halo refresh (`parallel.gas_slabs` layout): the halo rows of the cell or x-face arrays c1, c2
    and the halo faces of the y-face arrays f1, f2 get the neighbours' owned values; an array of
    0 rows takes no part. Nothing to do on one rank. Returns MPI's error code."""
    if slab.bottom and slab.top:
        return 0
    first, last = slab.lo, slab.lo + slab.n - 1
    arrays = (c1, c2, f1, f2)
    size_l = size_r = 0
    for k in range(4):
        a = arrays[k]
        if a.shape[0] > 0:
            up = 1 + k // 2  # owned rows that go down: one cell row, or two y faces
            size_l += up * a.shape[1]
            size_r += a.shape[1]
    to_left, to_right = np.empty(size_l), np.empty(size_r)
    from_left, from_right = np.empty(size_r), np.empty(size_l)
    kl = kr = 0
    for k in range(4):
        a = arrays[k]
        if a.shape[0] > 0:
            kl = _put_halo_rows(a, to_left, kl, first, first + 1 + k // 2)
            kr = _put_halo_rows(a, to_right, kr, last, last + 1)
    err = sendrecv(slab.mpi, to_right, slab.right, from_left, slab.left)
    err |= sendrecv(slab.mpi, to_left, slab.left, from_right, slab.right)
    stats[MESSAGES] += 2
    kl = kr = 0
    for k in range(4):
        a = arrays[k]
        if a.shape[0] > 0:
            if not slab.bottom:
                kl = _take_halo_rows(a, from_left, kl, 0, 1)
            if not slab.top:
                kr = _take_halo_rows(a, from_right, kr, a.shape[0] - 1 - k // 2, a.shape[0])
    stats[RECEIVED] += (0 if slab.bottom else from_left.size) + (0 if slab.top else from_right.size)
    return err


@njit(cache=True)
def gather_rows(slab, head, cells, faces, stats):
    """One gather of every rank's `head` (a few floats), the owned rows of `cells` (owned rows by
    any width) and the owned y faces of `faces` (owned faces: n, or n + 1 on the top slab, by any
    width). Returns (heads (K, len(head)), the whole-grid cells (ny, width), faces (ny + 1, width),
    MPI's error code), rows in global order on every rank."""
    bounds = slab.bounds
    k_ranks = bounds.shape[0] - 1
    ny = bounds[k_ranks]
    nh, wc, wf = head.shape[0], cells.shape[1], faces.shape[1]
    counts = np.empty(k_ranks, dtype=np.int32)
    displs = np.empty(k_ranks, dtype=np.int32)
    total = 0
    for r in range(k_ranks):
        rows = bounds[r + 1] - bounds[r]
        counts[r] = nh + rows * wc + (rows + (r == k_ranks - 1)) * wf
        displs[r] = total
        total += counts[r]
    send = np.empty(nh + cells.size + faces.size)
    send[:nh] = head
    k = _put_halo_rows(cells, send, nh, 0, cells.shape[0])
    _put_halo_rows(faces, send, k, 0, faces.shape[0])
    recv = np.empty(total)
    err = allgatherv(slab.mpi, send, recv, counts, displs)
    if k_ranks > 1:
        stats[MESSAGES] += 1
        stats[RECEIVED] += total
    heads = np.empty((k_ranks, nh))
    whole_cells = np.empty((ny, wc))
    whole_faces = np.empty((ny + 1, wf))
    for r in range(k_ranks):
        a, b = bounds[r], bounds[r + 1]
        k = displs[r]
        for h in range(nh):
            heads[r, h] = recv[k + h]
        k = _take_halo_rows(whole_cells, recv, k + nh, a, b)
        _take_halo_rows(whole_faces, recv, k, a, b + (r == k_ranks - 1))
    return heads, whole_cells, whole_faces, err



@njit(cache=True)
def any_rank(slab, flag, stats):
    """Whether `flag` is set on some rank (one gather of a flag per rank)."""
    nf = slab.n + int(slab.top)
    heads, _, _, err = gather_rows(slab, np.array([1.0 if flag else 0.0]), np.empty((slab.n, 0)),
                                   np.empty((nf, 0)), stats)
    return np.any(heads[:, 0] > 0.0), err
