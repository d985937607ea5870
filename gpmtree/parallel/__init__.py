"""MPI context: rank, size and reductions, working with or without mpi4py/mpirun."""

from gpmtree.parallel.comm import Comm, get_comm

__all__ = ["Comm", "get_comm"]
