"""The balance of the conservative GPM form: pair vectors corrected so that a uniform state
exerts no force on any particle arrangement (issue "MHD", item 1's goal).

In the conservative form the force of a uniform pressure P on particle k is -P R_k with
R_k = sum_j (V_k G_kj - V_j G_jk), which vanishes on a symmetric neighbourhood but not on
disordered particles (there it is SPH's zeroth-order error).  The balanced form replaces the
pair vectors by D_kj = V_k G_kj + s_kj (lam_j - lam_k)/2 and D_jk = V_j G_jk - s_kj (lam_j -
lam_k)/2 (s_kj a symmetric positive pair weight), which keeps every pair antisymmetric (momentum
and energy conserved pair by pair) and makes sum_j (D_kj - D_jk) = R_k - (L lam)_k, with L the
graph Laplacian (L x)_k = sum_j s_kj (x_k - x_j) of the neighbour graph.  So lam solves
L lam = R: a sparse, symmetric positive semi-definite system (its null space the constants,
orthogonal to R, whose global sum is zero pair by pair), one right-hand side per dimension,
solved here by conjugate gradients across ranks: the halo refreshes the search direction on
the ghosts each iteration, every dot product is a reproducible sum (the same bits for any
rank count), and the previous evaluation's lam is the starting guess.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpmtree import kernels
from gpmtree.neighbours import NeighbourList
from gpmtree.parallel.reduce import exact_sum, exact_sums
from gpmtree.particles import Particles

#: relative 2-norm residual at which the solve stops (the residual force of a uniform pressure P is
#: P (R - L lam)_k: at 1e-12 of |R| it is ~1e-13 P V/h, below the rest of the round-off)
TOLERANCE = 1.0e-12
MAX_ITERATIONS = 2000


@dataclass
class BalanceStats:
    iterations: int = 0
    residual: float = 0.0  # relative 2-norm of R - L lam at the end
    imbalance: float = 0.0  # 2-norm of R relative to sum |V_k G_kj| (how unbalanced the plain form is)


def _dot(comm, a: np.ndarray, b: np.ndarray) -> float:
    return exact_sum(comm, np.ascontiguousarray((a * b).ravel()))


def cg(res: np.ndarray, lam: np.ndarray, direction: np.ndarray, apply, dot, tol: float = TOLERANCE,
       maxiter: int = MAX_ITERATIONS) -> BalanceStats:
    """Conjugate gradients for L lam = res from lam (updated in place; both (ndim, nloc)).
    ``direction`` is the storage of the search direction (its local part); ``apply(name)``
    returns L x for x = "lam" or "direction" (refreshing ghosts as needed); ``dot`` the global
    dot product."""
    stats = BalanceStats()
    rnorm = np.sqrt(dot(res, res))
    if rnorm == 0.0:
        lam[...] = 0.0
        return stats
    r = res - apply("lam")
    rr = dot(r, r)
    direction[...] = r
    it = 0
    while np.sqrt(rr) > tol * rnorm and it < maxiter:
        ap = apply("direction")
        pap = dot(direction, ap)
        if not pap > 0.0:
            break
        alpha = rr / pap
        lam += alpha * direction
        r -= alpha * ap
        rr_new = dot(r, r)
        direction[...] = r + (rr_new / rr) * direction
        rr = rr_new
        it += 1
    stats.iterations, stats.residual = it, float(np.sqrt(rr) / rnorm)
    return stats


def residual(p: Particles, nl: NeighbourList, order: int, bop: np.ndarray, weight: str, comm) -> np.ndarray:
    """R (ndim, nloc) with its global mean removed (zero pair by pair up to round-off: R must
    lie in L's range)."""
    n, d = p.nloc, p.ndim
    res = kernels.gpm_balance_residual(order, p.pos, p.mass, p.rho, p.h, bop, nl.offsets, nl.indices, weight=weight)
    count = float(comm.allreduce_sum_int(np.array([n]))[0]) if comm is not None else float(n)
    mean = np.asarray(exact_sums(comm, [np.ascontiguousarray(res[c]) for c in range(d)])) / max(count, 1.0)
    return res - mean[:, None]


def solve(p: Particles, nl: NeighbourList, order: int, bop: np.ndarray, weight: str, comm,
          tol: float = TOLERANCE, maxiter: int = MAX_ITERATIONS) -> BalanceStats:
    """Solve L lam = R for the store's field ``lam`` (local particles; ghosts refreshed on
    return), from its current value; ``lam_dir`` holds the search direction (with ghosts).
    Collective."""
    n = p.nloc
    res = residual(p, nl, order, bop, weight, comm)
    names = {"lam": "lam", "direction": "lam_dir"}

    def apply(which: str) -> np.ndarray:
        name = names[which]
        p.refresh_ghosts((name,))
        return kernels.gpm_balance_apply(p.pos, p.mass, p.rho, p.h, getattr(p, name), nl.offsets, nl.indices)

    lam, direction = p.lam[:, :n], p.lam_dir[:, :n]   # views: updated in place
    stats = cg(res, lam, direction, apply, lambda a, b: _dot(comm, a, b), tol, maxiter)
    p.refresh_ghosts(("lam",))
    return stats
