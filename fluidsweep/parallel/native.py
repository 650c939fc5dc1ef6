"""MPI from compiled code: the calls the K-rank steps make every step, callable inside njit kernels.

`sendrecv` (MPI_Sendrecv: the ghost refresh, the gas's halo refresh), `allreduce_max`
(MPI_Allreduce with MPI_MAX: the step's checks), `allgatherv` (MPI_Allgatherv of doubles: the
gas step's gathers of per-row sums and of the p' system) and `bcast` (MPI_Bcast of doubles: the
split multigrid's top row of p') are declared to numba by symbol name over
the MPI library that mpi4py loaded, so a kernel that calls them is linked like one that calls libm,
and caches like any other. They also implement the gas kernels' message calls (`gas.halo`) for a
slab whose `mpi` is a handle array, so that the one gas step of `gas.solver` runs on K ranks. `load(comm)`
makes the library's symbols visible to numba's linker and returns the run-time handles of the
communicator, MPI_DOUBLE and MPI_MAX as an array: MPICH's handles are 32-bit integers, Open MPI's
pointers, and the array's dtype (int32 or int64) selects the matching declarations when the
kernel is compiled, so machine code built under one MPI is never called under the other.

mpi4py is imported only by `mpi` (called by `load` and by the communicator of a K-rank run), so
serial runs never touch MPI.
"""

from __future__ import annotations

import ctypes.util
import os
import re

import numpy as np
from numba import types
from numba.extending import overload

from fluidsweep.gas import halo

COMM, DOUBLE, MAX = 0, 1, 2  # rows of the handle array
TAG = 17  # the ghost refresh's messages
STATUS_WORDS = 8  # 64 bytes: more than MPI_Status takes in MPICH (20) and Open MPI (24)

_loaded = None
# Only a run's main thread calls MPI. mpi4py's default, MPI_THREAD_MULTIPLE, makes MPICH take a lock
# on every call: a 3-double MPI_Allreduce between two ranks of one node took 4.3 us against 0.3 us
# at "funneled" (MPICH 5.0.2 wheel, C ping-pong), the step loop's two MPI_Sendrecv and one
# MPI_Allreduce 8.8 us against 4.9 us (studies/scaling/kstep_profile.py's lockstep). But at
# "funneled" MPICH spins in its waits without yielding the core: with more ranks than cores on a
# node (the tests' 3 ranks on 2 cores) a short 3-rank gas run took 287 s against 10 s at
# "multiple". So "funneled" only where the launcher says this node's ranks fit its cores.
LOCAL_SIZE_VARIABLES = ("MPI_LOCALNRANKS", "OMPI_COMM_WORLD_LOCAL_SIZE")  # MPICH/Intel hydra; Open MPI


def thread_level() -> str:
    """ "funneled" when the ranks on this node fit the cores this process may use, else "multiple"
    (also when the launcher does not say how many ranks share the node)."""
    given = [os.environ.get(name, "") for name in LOCAL_SIZE_VARIABLES]
    local = next((int(value) for value in given if value.isdigit()), None)
    return "funneled" if local is not None and local <= len(os.sched_getaffinity(0)) else "multiple"


def mpi():
    """mpi4py's MPI module, MPI initialised at `thread_level()` (set before the first import, which
    initialises MPI)."""
    import mpi4py

    mpi4py.rc.thread_level = thread_level()
    from mpi4py import MPI

    return MPI



def library_path() -> str:
    """The MPI library mpi4py loaded (from /proc/self/maps), else the one the linker finds."""
    mpi()  # loads libmpi

    pattern = re.compile(r"/lib(mpi|mpich|mpi_ilp64|impi)\.so[.0-9]*$")
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.split()[-1]
                if pattern.search(path):
                    return path
    except OSError:
        pass
    path = ctypes.util.find_library("mpi") or ctypes.util.find_library("mpich")
    if path is None:
        raise RuntimeError("cannot find the MPI library that mpi4py uses; set LD_LIBRARY_PATH to its folder")
    return path


def load(comm) -> np.ndarray:
    """The handles of `comm` (an mpi4py communicator), MPI_DOUBLE and MPI_MAX for the kernels of
    this module, after making the MPI library's symbols visible to numba."""
    global _loaded
    import llvmlite.binding as llvm

    MPI = mpi()

    if _loaded is None:
        _loaded = library_path()
        llvm.load_library_permanently(_loaded)
    values = [MPI._handleof(comm), MPI._handleof(MPI.DOUBLE), MPI._handleof(MPI.MAX)]
    if MPI._sizeof(MPI.Comm) == 4:
        return np.array([v % 2**32 for v in values], dtype=np.uint32).view(np.int32)
    return np.array([v % 2**64 for v in values], dtype=np.uint64).view(np.int64)


def _declare(handle):
    """MPI_Allreduce, MPI_Sendrecv, MPI_Allgatherv and MPI_Bcast with handles of numba type `handle`
    (pointers as intp)."""
    i32, ptr = types.int32, types.intp
    allreduce = types.ExternalFunction("MPI_Allreduce", i32(ptr, ptr, i32, handle, handle, handle))
    sendrecv = types.ExternalFunction(
        "MPI_Sendrecv", i32(ptr, i32, handle, i32, i32, ptr, i32, handle, i32, i32, handle, ptr))
    allgatherv = types.ExternalFunction(
        "MPI_Allgatherv", i32(ptr, i32, handle, ptr, ptr, ptr, handle, handle))
    bcast = types.ExternalFunction("MPI_Bcast", i32(ptr, i32, handle, i32, handle))
    return allreduce, sendrecv, allgatherv, bcast


_DECLARED = {types.int32: _declare(types.int32), types.int64: _declare(types.int64)}


def sendrecv(handles, send, dest, recv, source):
    """Send the float array `send` to rank `dest` and receive `recv` from rank `source` (either may
    be MPI_PROC_NULL); returns MPI's error code. Only callable from compiled code."""
    raise TypeError("native.sendrecv is callable only from numba-compiled code")


def allreduce_max(handles, send, out):
    """out = the element-wise maximum of `send` over the ranks (exact: max does not round);
    returns MPI's error code. Only callable from compiled code."""
    raise TypeError("native.allreduce_max is callable only from numba-compiled code")


def allgatherv(handles, send, recv, counts, displs):
    """recv[displs[r]:displs[r] + counts[r]] = the float array `send` of rank r, on every rank
    (counts, displs: int32 arrays); returns MPI's error code. Only callable from compiled code."""
    raise TypeError("native.allgatherv is callable only from numba-compiled code")


def bcast(handles, buf, root):
    """The float array `buf` of rank `root` into `buf` on every rank; returns MPI's error code.
    Only callable from compiled code."""
    raise TypeError("native.bcast is callable only from numba-compiled code")


@overload(sendrecv)
def _sendrecv(handles, send, dest, recv, source):
    _, mpi_sendrecv, _, _ = _DECLARED[handles.dtype]

    def impl(handles, send, dest, recv, source):
        status = np.empty(STATUS_WORDS, np.int64)
        return mpi_sendrecv(send.ctypes.data, send.size, handles[DOUBLE], dest, TAG,
                            recv.ctypes.data, recv.size, handles[DOUBLE], source, TAG,
                            handles[COMM], status.ctypes.data)
    return impl


@overload(allreduce_max)
def _allreduce_max(handles, send, out):
    mpi_allreduce, _, _, _ = _DECLARED[handles.dtype]

    def impl(handles, send, out):
        return mpi_allreduce(send.ctypes.data, out.ctypes.data, send.size, handles[DOUBLE],
                             handles[MAX], handles[COMM])
    return impl


@overload(allgatherv)
def _allgatherv(handles, send, recv, counts, displs):
    _, _, mpi_allgatherv, _ = _DECLARED[handles.dtype]

    def impl(handles, send, recv, counts, displs):
        return mpi_allgatherv(send.ctypes.data, send.size, handles[DOUBLE], recv.ctypes.data,
                              counts.ctypes.data, displs.ctypes.data, handles[DOUBLE], handles[COMM])
    return impl


@overload(bcast)
def _bcast(handles, buf, root):
    _, _, _, mpi_bcast = _DECLARED[handles.dtype]

    def impl(handles, buf, root):
        return mpi_bcast(buf.ctypes.data, buf.size, handles[DOUBLE], root, handles[COMM])
    return impl


def _handles(mpi) -> bool:
    """A slab's `mpi` is a handle array of `load` (not None: one rank)."""
    return isinstance(mpi, types.Array) and mpi.dtype in _DECLARED


@overload(halo.sendrecv)
def _halo_sendrecv(mpi, send, dest, recv, source):
    if _handles(mpi):
        return lambda mpi, send, dest, recv, source: sendrecv(mpi, send, dest, recv, source)


@overload(halo.allgatherv)
def _halo_allgatherv(mpi, send, recv, counts, displs):
    if _handles(mpi):
        return lambda mpi, send, recv, counts, displs: allgatherv(mpi, send, recv, counts, displs)



@overload(halo.bcast)
def _halo_bcast(mpi, buf, root):
    if _handles(mpi):
        return lambda mpi, buf, root: bcast(mpi, buf, root)
