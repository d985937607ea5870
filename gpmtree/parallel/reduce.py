"""Reproducible global sums: the same bits for any number of ranks and any storage order.

A float sum depends on the order of its additions, so a plain ``np.sum`` per rank followed by
an ``Allreduce`` changes in the last bits with the decomposition.  ``exact_sum`` instead cuts
every value into integer chunks on a grid fixed by the global maximum (as in the
pre-rounding of Demmel & Nguyen's reproducible summation): with ``M`` = max |x| over all
ranks and ``2**e > M``, level l holds ``q_l = rint(r_l * 2**32)`` of the remainder
``r_l`` (``r_0 = x / 2**e``), so ``x = sum_l q_l 2**(e - 32 (l+1)) + (a tail below 2**(e-128))``.
Each level's integers are summed exactly (int64, then an integer Allreduce), and the levels are
recombined in a fixed order.  Every step is exact or depends only on the value itself, so the
result is a function of the multiset of values alone.  Accuracy: relative 2**-100 of M times
the count, far below a float64 sum's error.  Limits: |q| <= 2**32 per value, so the int64 sums
are exact for up to 2**31 values in all (a larger run needs a wider accumulator).
Non-finite inputs return NaN or inf (a plain sum), flagged by the run's guards anyway.
"""

from __future__ import annotations

import math

import numpy as np

from gpmtree import _kernels as _k
from gpmtree.parallel.comm import Comm

LEVELS = 4
CHUNK_BITS = 32


def _chunks_numpy(x: np.ndarray, e: np.ndarray) -> np.ndarray:
    """(k, LEVELS) int64 sums of the integer chunks of the rows of x (k, n) on the grids
    2**(e_i - 32 (l+1)): the reference of the Fortran kernel _chunks uses."""
    out = np.zeros((x.shape[0], LEVELS), dtype=np.int64)
    r = np.ldexp(x, -e[:, None])  # |r| < 1, exact (a power-of-two scaling)
    for lev in range(LEVELS):
        r = np.ldexp(r, CHUNK_BITS)
        q = np.rint(r)
        out[:, lev] = np.sum(q.astype(np.int64), axis=1)
        r -= q  # exact: |r| <= 0.5
    return out


def _chunks(x: np.ndarray, e: np.ndarray) -> np.ndarray:
    """_chunks_numpy's sums from the Fortran kernel (fortran/reduce.f90), the same integers."""
    xt = np.asfortranarray(np.asarray(x, dtype=np.float64).T)  # (n, k): no copy for a C-ordered x
    return _k.exact_chunks_api(LEVELS, CHUNK_BITS, xt, np.asarray(e, dtype=np.int64)).T


def exact_sums(comm: Comm | None, columns: list[np.ndarray]) -> np.ndarray:
    """Reproducible sums over all ranks of each 1-D array in columns (one float each; all of
    one length on a rank).  Collective: every rank passes the same number of columns, in the
    same order."""
    k = len(columns)
    x = np.vstack([np.asarray(c, dtype=np.float64).reshape(1, -1) for c in columns]) if k else np.zeros((0, 0))
    local_max = np.max(np.abs(x), axis=1, initial=0.0)  # NaN propagates, inf stays inf
    local_ok = np.isfinite(local_max).astype(np.int64)  # a NaN or inf anywhere on this rank
    if comm is not None and comm.mpi is not None:
        from mpi4py import MPI

        gmax = np.empty(k)
        comm.mpi.Allreduce(np.where(local_ok > 0, local_max, 0.0), gmax, op=MPI.MAX)
        ok = np.empty(k, dtype=np.int64)
        comm.mpi.Allreduce(local_ok, ok, op=MPI.MIN)   # (MPI's MAX is not defined for NaN)
        finite = ok > 0
    else:
        gmax, finite = local_max, local_ok > 0
    e = np.zeros(k, dtype=np.int64)
    pos = finite & (gmax > 0.0)
    e[pos] = np.frexp(gmax[pos])[1]  # gmax < 2**e
    ints = np.zeros((k, LEVELS), dtype=np.int64)
    if np.any(pos):
        ints[pos] = _chunks(x[pos], e[pos])
    tot = ints if comm is None else comm.allreduce_sum_int(ints.reshape(-1)).reshape(k, LEVELS)
    out = np.zeros(k)
    for i in range(k):
        if not finite[i]:  # non-finite somewhere: a plain sum carries the NaN / inf
            s = float(np.sum(x[i]))
            out[i] = s if comm is None else comm.allreduce_sum(s)
            continue
        val = 0.0
        for lev in range(LEVELS - 1, -1, -1):  # smallest first, fixed order
            val += math.ldexp(float(int(tot[i, lev])), int(e[i]) - CHUNK_BITS * (lev + 1))
        out[i] = val
    return out


def exact_sum(comm: Comm | None, x: np.ndarray) -> float:
    """Reproducible sum over all ranks of a 1-D array (see the module docstring)."""
    return float(exact_sums(comm, [np.asarray(x, dtype=np.float64).reshape(-1)])[0])


def exact_grouped_sums(comm: Comm | None, groups: np.ndarray, x: np.ndarray, ngroups: int) -> np.ndarray:
    """Reproducible sums over all ranks of x within each group (groups: int, 0..ngroups-1):
    the same integer-chunk scheme as exact_sums, the chunks added per group in int64."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    groups = np.asarray(groups, dtype=np.intp).reshape(-1)
    local_max = float(np.max(np.abs(x), initial=0.0))
    ok_local = 1 if math.isfinite(local_max) else 0
    if comm is not None and comm.mpi is not None:
        gmax = comm.allreduce_max(local_max if ok_local else 0.0)
        ok = int(comm.allreduce_min(float(ok_local)))
    else:
        gmax, ok = local_max, ok_local
    if not ok:
        part = np.bincount(groups, weights=x, minlength=ngroups)
        return part if comm is None else comm.allreduce_sum(part)
    ints = np.zeros((ngroups, LEVELS), dtype=np.int64)
    e = math.frexp(gmax)[1] if gmax > 0.0 else 0
    if gmax > 0.0:
        r = np.ldexp(x, -e)
        for lev in range(LEVELS):
            r = np.ldexp(r, CHUNK_BITS)
            q = np.rint(r)
            np.add.at(ints[:, lev], groups, q.astype(np.int64))
            r -= q
    tot = ints if comm is None else comm.allreduce_sum_int(ints.reshape(-1)).reshape(ngroups, LEVELS)
    out = np.zeros(ngroups)
    for lev in range(LEVELS - 1, -1, -1):
        out += np.ldexp(tot[:, lev].astype(np.float64), e - CHUNK_BITS * (lev + 1))
    return out
