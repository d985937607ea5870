"""A thin MPI context.

Until the domain decomposition (issue "MPI") lands, every rank runs the same, complete
computation and only rank 0 writes files; the data are already shaped for decomposition
(local particles followed by ghost copies).  ``Comm.abort_on_error`` makes an exception on
any rank end the whole job with the rank and the reason instead of a hang.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


def _mpi_type(dtype: np.dtype):
    from mpi4py import MPI

    return {np.dtype(np.float64): MPI.DOUBLE, np.dtype(np.int64): MPI.INT64_T,
            np.dtype(np.uint64): MPI.UINT64_T, np.dtype(np.int32): MPI.INT32_T}[np.dtype(dtype)]


def _under_mpirun() -> bool:
    keys = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS")
    return any(k in os.environ for k in keys)


@dataclass
class Comm:
    """Rank/size and the few collectives the driver needs (identity when serial)."""

    mpi: Any = None  # mpi4py.MPI.Comm or None

    @property
    def rank(self) -> int:
        return 0 if self.mpi is None else int(self.mpi.Get_rank())

    @property
    def size(self) -> int:
        return 1 if self.mpi is None else int(self.mpi.Get_size())

    @property
    def is_root(self) -> bool:
        return self.rank == 0

    def allreduce_min(self, x: float) -> float:
        if self.mpi is None:
            return x
        from mpi4py import MPI

        return float(self.mpi.allreduce(x, op=MPI.MIN))

    def allreduce_max(self, x: float) -> float:
        if self.mpi is None:
            return x
        from mpi4py import MPI

        return float(self.mpi.allreduce(x, op=MPI.MAX))

    def _allreduce_array(self, a: np.ndarray, op: str) -> np.ndarray:
        """Elementwise reduction over ranks of a contiguous array (MPI's ``op`` by name)."""
        if self.mpi is None:
            return a.copy()
        from mpi4py import MPI

        out = np.empty_like(a)
        self.mpi.Allreduce(a, out, op=getattr(MPI, op))
        return out

    def allreduce_max_array(self, x: np.ndarray) -> np.ndarray:
        """Elementwise maximum over ranks of a float64 array (exact: no rounding)."""
        return self._allreduce_array(np.ascontiguousarray(x, dtype=np.float64), "MAX")

    def allreduce_sum(self, x):
        """Sum over ranks of a float or a float64 array (returned as the same kind)."""
        if self.mpi is None:
            return x
        if np.isscalar(x):
            from mpi4py import MPI

            return float(self.mpi.allreduce(float(x), op=MPI.SUM))
        return self._allreduce_array(np.ascontiguousarray(x, dtype=np.float64), "SUM")

    def allreduce_sum_int(self, a: np.ndarray) -> np.ndarray:
        """Exact sum over ranks of an int64 array (integer addition: order-independent)."""
        return self._allreduce_array(np.ascontiguousarray(a, dtype=np.int64), "SUM")

    def bcast(self, obj: Any, root: int = 0) -> Any:
        """A small Python object from root to every rank (pickled; not for particle data)."""
        return obj if self.mpi is None else self.mpi.bcast(obj, root=root)

    def allgather(self, obj: Any) -> list:
        """Small Python objects of every rank, in rank order (pickled; not for particle data)."""
        return [obj] if self.mpi is None else self.mpi.allgather(obj)

    def allgather_counts(self, n: int) -> np.ndarray:
        if self.mpi is None:
            return np.array([n], dtype=np.int64)
        return np.asarray(self.mpi.allgather(int(n)), dtype=np.int64)

    def allgatherv(self, a: np.ndarray) -> np.ndarray:
        """Concatenate the rows-last arrays (k, n_r) of all ranks, in rank order: (k, sum n_r)."""
        a = np.ascontiguousarray(a)
        if self.mpi is None:
            return a.copy()
        k = a.shape[0]
        counts = self.allgather_counts(a.shape[1])
        flat = np.ascontiguousarray(a.T)  # (n, k): one particle's values contiguous
        out = np.empty((int(counts.sum()), k), dtype=a.dtype)
        self.mpi.Allgatherv(flat, [out, counts * k])
        return np.ascontiguousarray(out.T)

    def alltoallv(self, a: np.ndarray, send_counts: np.ndarray) -> np.ndarray:
        """Exchange columns of a (k, n): the first send_counts[0] columns go to rank 0, and so
        on; returns the received columns (k, m) ordered by source rank (buffer-based, no pickle)."""
        a = np.asarray(a)
        if self.mpi is None:
            return np.array(a, copy=True)
        k = a.shape[0]
        send_counts = np.asarray(send_counts, dtype=np.int64)
        recv_counts = np.empty_like(send_counts)
        self.mpi.Alltoall(send_counts, recv_counts)
        flat = np.ascontiguousarray(a.T)
        out = np.empty((int(recv_counts.sum()), k), dtype=a.dtype)
        sd = np.concatenate([[0], np.cumsum(send_counts)[:-1]]) * k
        rd = np.concatenate([[0], np.cumsum(recv_counts)[:-1]]) * k
        self.mpi.Alltoallv([flat, send_counts * k, sd, _mpi_type(a.dtype)],
                           [out, recv_counts * k, rd, _mpi_type(a.dtype)])
        return np.ascontiguousarray(out.T)

    def barrier(self) -> None:
        if self.mpi is not None:
            self.mpi.Barrier()

    def abort_on_error(self, fn: Callable[[], int]) -> int:
        """Run fn; on an exception in a multi-rank job print it with the rank and abort all."""
        try:
            return fn()
        except SystemExit:
            raise
        except BaseException as exc:  # noqa: BLE001 - we re-raise or abort
            if self.size > 1:
                sys.stderr.write(f"gpmtree: rank {self.rank}: {type(exc).__name__}: {exc}\n")
                sys.stderr.flush()
                self.mpi.Abort(1)
            raise


def get_comm() -> Comm:
    """COMM_WORLD when launched by mpirun (mpi4py imported only then), else a serial Comm."""
    if not _under_mpirun():
        return Comm(None)
    from mpi4py import MPI

    return Comm(MPI.COMM_WORLD)
