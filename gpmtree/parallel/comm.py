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
