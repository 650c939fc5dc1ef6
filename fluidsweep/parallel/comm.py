"""The communicator of a run, and every collective the rest of the code uses (the reductions module).

`world()` starts MPI only when the process was launched with more than one rank (`mpiexec -n K`,
`srun`): mpi4py is imported then and never otherwise, so a serial run needs no MPI library. The
communicator is a clone of COMM_WORLD, so that fluidsweep's messages cannot meet a caller's.
`SerialComm` stands in with the same methods for one rank.

Only the methods here talk to MPI: arrays go through the buffer interface (no pickling) on the
per-step paths (`max_`, `sum_`, `shift`), at list builds (`neighbour_blocks`, `exchange`) and in
the gas coupling (`exchange`), objects through pickle on the rare ones (outputs, failures).
Reductions are done in a fixed order (`gather` to rank 0, combine in rank order, broadcast), so
every rank holds the same bits whatever MPI's own reduction tree does.
"""

from __future__ import annotations

import os
import pickle
import sys
import traceback
from collections import Counter

import numpy as np

# Environment variables by which launchers (MPICH/Intel hydra and PMI-2 srun; Open MPI) announce
# the number of ranks; a PMIx launch announces itself by PMIX_RANK.
SIZE_VARIABLES = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE")
BLOCK_TAG = 23  # the list builds' messages (the step loop's refresh has native.TAG)


def launched_by_mpi() -> bool:
    """True when a launcher started this process as one of several ranks (or FLUIDSWEEP_MPI=1
    says so, for a launcher that sets none of SIZE_VARIABLES)."""
    if os.environ.get("FLUIDSWEEP_MPI") == "1" or "PMIX_RANK" in os.environ:
        return True
    return any(os.environ.get(name, "1").isdigit() and int(os.environ.get(name, "1")) > 1
               for name in SIZE_VARIABLES)


def world() -> SerialComm | MpiComm:
    """This run's communicator: MPI's when launched on several ranks, else the serial stand-in."""
    if not launched_by_mpi():
        return SerialComm()
    from fluidsweep.parallel.native import mpi

    comm = mpi().COMM_WORLD
    return MpiComm(comm.Clone()) if comm.Get_size() > 1 else SerialComm()


def mpi_world() -> MpiComm:
    """MPI's communicator even on one rank: the K-rank code run on one rank (the benchmarks'
    measure of its overhead against the serial engine)."""
    from fluidsweep.parallel.native import mpi

    return MpiComm(mpi().COMM_WORLD.Clone())


class SerialComm:
    """One rank: every collective returns its input."""

    rank = 0
    size = 1
    root = True
    received = Counter()  # nothing is ever received

    def max_(self, values: np.ndarray) -> np.ndarray:
        return np.array(values, dtype=float)

    def sum_(self, values: np.ndarray) -> np.ndarray:
        return np.array(values, dtype=float)

    def gather(self, obj) -> list | None:
        return [obj]

    def allgather(self, obj) -> list:
        return [obj]

    def bcast(self, obj):
        return obj

    def allgatherv(self, send: np.ndarray, counts: list, kind: str = "gas fields") -> np.ndarray:
        return np.array(send, dtype=float)

    def bcast_array(self, values: np.ndarray, root: int) -> np.ndarray:
        return values

    def shift(self, to_left, to_right, from_left, from_right, kind: str = "ghost refresh") -> None:
        """No neighbours: nothing arrives."""

    def neighbour_blocks(self, to_left: np.ndarray, to_right: np.ndarray, kind: str = "ghost lists"):
        """No neighbours: empty blocks arrive."""
        return np.empty((0, to_left.shape[1])), np.empty((0, to_right.shape[1]))

    def alltoall_counts(self, counts: np.ndarray, kind: str = "migration") -> np.ndarray:
        return np.array(counts)

    def exchange(self, send: dict, sizes: dict, kind: str = "migration") -> dict:
        """One rank: nothing is ever sent elsewhere."""
        return {}

    def abort(self, code: int = 1) -> None:
        sys.exit(code)


class MpiComm:
    """K ranks in a row (slab r has neighbours r - 1 and r + 1) on an mpi4py communicator.

    With `counting` on (`fluidsweep bench scaling`), `received` adds up the bytes each call brings
    to this rank, by kind: the load on its network link.
    """

    def __init__(self, comm):
        from fluidsweep.parallel.native import mpi

        self._mpi = mpi()
        self.comm = comm
        self.rank = comm.Get_rank()
        self.size = comm.Get_size()
        self.root = self.rank == 0
        self.left = self.rank - 1 if self.rank > 0 else self._mpi.PROC_NULL
        self.right = self.rank + 1 if self.rank < self.size - 1 else self._mpi.PROC_NULL
        self.counting = False
        self.received = Counter()
        self._native = None

    def native_handles(self) -> np.ndarray:
        """This communicator's handles for the compiled step loop's MPI calls (`native.load`)."""
        if self._native is None:
            from fluidsweep.parallel.native import load

            self._native = load(self.comm)
        return self._native

    def tally(self, kind: str, nbytes: int) -> None:
        """Count bytes that compiled code received (the step loop's refreshes and reductions)."""
        if self.counting:
            self.received[kind] += nbytes

    def _count(self, kind: str, *payload) -> None:
        if self.counting:
            self.received[kind] += sum(
                p.nbytes if isinstance(p, np.ndarray) else len(pickle.dumps(p, 5))
                for p in payload if p is not None)

    def max_(self, values: np.ndarray) -> np.ndarray:
        """Element-wise maximum over the ranks (exact: max does not round)."""
        send = np.ascontiguousarray(values, dtype=float)
        out = np.empty_like(send)
        self.comm.Allreduce(send, out, op=self._mpi.MAX)
        self._count("reductions", out)
        return out

    def sum_(self, values: np.ndarray) -> np.ndarray:
        """Element-wise sum over the ranks, added in rank order so that every rank gets the same bits."""
        send = np.ascontiguousarray(values, dtype=float)
        every = np.empty((self.size,) + send.shape)
        self.comm.Allgather(send, every)
        self._count("reductions", every)
        out = every[0].copy()
        for r in range(1, self.size):
            out += every[r]
        return out

    def allgatherv(self, send: np.ndarray, counts: list, kind: str = "gas fields") -> np.ndarray:
        """Float blocks of counts[r] values from each rank r, concatenated in rank order, on every rank."""
        recv = np.empty(int(sum(counts)))
        displs = np.concatenate(([0], np.cumsum(counts)[:-1])).astype(int)
        block = np.ascontiguousarray(send, dtype=float)
        self.comm.Allgatherv(block, [recv, counts, displs, self._mpi.DOUBLE])
        self._count(kind, recv)
        return recv

    def bcast_array(self, values: np.ndarray, root: int) -> np.ndarray:
        """A float array from rank `root` to every rank (in place)."""
        self.comm.Bcast(values, root=root)
        self._count("gas solve", values)
        return values

    def gather(self, obj) -> list | None:
        """Every rank's obj on rank 0 (in rank order); None on the others."""
        out = self.comm.gather(obj, root=0)
        self._count("output", *(out or []))
        return out

    def allgather(self, obj) -> list:
        out = self.comm.allgather(obj)
        self._count("reductions", *out)
        return out

    def bcast(self, obj):
        out = self.comm.bcast(obj, root=0)
        self._count("output", out)
        return out

    def shift(self, to_left, to_right, from_left, from_right, kind: str = "ghost refresh") -> None:
        """Send float arrays to both neighbours and receive theirs in place (the per-step ghost
        refresh): to_right arrives as the right neighbour's from_left, and the other way round."""
        self.comm.Sendrecv(to_right, dest=self.right, recvbuf=from_left, source=self.left)
        self.comm.Sendrecv(to_left, dest=self.left, recvbuf=from_right, source=self.right)
        self._count(kind, from_left if self.left != self._mpi.PROC_NULL else None,
                    from_right if self.right != self._mpi.PROC_NULL else None)

    def neighbour_blocks(self, to_left: np.ndarray, to_right: np.ndarray, kind: str = "ghost lists"):
        """Float blocks of rows (the same columns on every rank) to both neighbours; returns (from
        the left, from the right), empty at the ends. A block's size is read from its message (a
        matched probe), so the exchange is one round trip."""
        mpi, c, width = self._mpi, self.comm, to_left.shape[1]
        sends = [c.Isend(np.ascontiguousarray(to_right), dest=self.right, tag=BLOCK_TAG),
                 c.Isend(np.ascontiguousarray(to_left), dest=self.left, tag=BLOCK_TAG)]
        blocks = []
        for source in (self.left, self.right):
            status = mpi.Status()
            message = c.Mprobe(source=source, tag=BLOCK_TAG, status=status)
            blocks.append(np.empty((status.Get_count(mpi.DOUBLE) // width, width)))
            message.Recv(blocks[-1])
        mpi.Request.Waitall(sends)
        self._count(kind, *blocks)
        return blocks[0], blocks[1]

    def alltoall_counts(self, counts: np.ndarray, kind: str = "migration") -> np.ndarray:
        """counts[r] (a row of int64) goes to rank r; returns the rows each rank sent here, in rank order."""
        send = np.ascontiguousarray(counts, dtype=np.int64)
        out = np.empty_like(send)
        self.comm.Alltoall(send, out)
        self._count(kind, out)
        return out

    def exchange(self, send: dict, sizes: dict, kind: str = "migration") -> dict:
        """Float arrays send[r] to rank r, and sizes[r] floats from each rank r (point to point, as
        the counts agreed by `alltoall_counts` say); returns {r: what rank r sent}."""
        got = {r: np.empty(n) for r, n in sizes.items()}
        c = self.comm
        self._mpi.Request.Waitall([c.Irecv(buf, source=r, tag=BLOCK_TAG) for r, buf in got.items()]
                                  + [c.Isend(buf, dest=r, tag=BLOCK_TAG) for r, buf in send.items()])
        self._count(kind, *got.values())
        return got

    def abort(self, code: int = 1) -> None:
        self.comm.Abort(code)


def fail_all(comm, exc: BaseException) -> None:
    """Stop every rank after an error that only this rank may have seen: its message (and
    traceback) on stderr with the rank named, then MPI_Abort, so no other rank waits forever in a
    collective. On one rank the error is simply raised again."""
    if comm.size == 1:
        raise exc
    detail = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    print(f"fluidsweep: rank {comm.rank} of {comm.size} failed: {type(exc).__name__}: {exc}\n{detail}",
          file=sys.stderr, flush=True)
    comm.abort(1)
