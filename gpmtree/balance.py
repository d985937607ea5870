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
solved here by Jacobi-preconditioned conjugate gradients across ranks: the pair weights and
the diagonal are computed once per solve, the halo refreshes the search direction on the ghosts
each iteration, every dot product is a reproducible sum (the same bits for any rank count), and
the start is the linear extrapolation 2 lam_n - lam_(n-1) of the last two evaluations' solutions
(lam changes smoothly with the positions, so the start's residual is O(dt^2) rather than O(dt)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpmtree import kernels
from gpmtree.neighbours import NeighbourList
from gpmtree.parallel.reduce import exact_sums
from gpmtree.particles import Particles

#: relative 2-norm residual at which the solve stops.  The residual force of a uniform pressure P
#: is P (R - L lam)_k; measured on 400 random particles (tests/unit/test_balance.py): at 1e-12 of
#: |R| it is 6e-12 to 1.4e-11 P/(rho h), at 1e-14 2e-14 to 9e-14, at 1e-15 2e-14 to 4e-14 (the
#: round-off of the force's sum over the pairs), for 2-3 iterations more per decade (~10 %)
TOLERANCE = 1.0e-14
MAX_ITERATIONS = 2000


@dataclass
class BalanceStats:
    iterations: int = 0
    residual: float = 0.0  # relative 2-norm of R - L lam at the end
    imbalance: float = 0.0  # 2-norm of R relative to sum |V_k G_kj| (how unbalanced the plain form is)


def _dots(comm, pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[float]:
    """Global dot products of the pairs, reproducible, in one reduction."""
    return [float(x) for x in exact_sums(comm, [np.ascontiguousarray((a * b).ravel()) for a, b in pairs])]


def cg(res: np.ndarray, lam: np.ndarray, direction: np.ndarray, apply, dots, tol: float = TOLERANCE,
       maxiter: int = MAX_ITERATIONS, diag: np.ndarray | None = None) -> BalanceStats:
    """Conjugate gradients for L lam = res from lam (updated in place; both (ndim, nloc)),
    preconditioned by the diagonal ``diag`` (nloc,) of L when given (Jacobi; entries <= 0 taken
    as 1).  ``direction`` is the storage of the search direction (its local part);
    ``apply(name)`` returns L x for x = "lam" or "direction" (refreshing ghosts as needed);
    ``dots(pairs)`` the global dot products of a list of (a, b) pairs (one reduction).  Stops
    at |res - L lam| <= tol |res| (2-norms).  Without ``diag`` the preconditioner is the identity
    (z = r exactly: plain CG, the same bits)."""
    stats = BalanceStats()
    rnorm = np.sqrt(dots([(res, res)])[0])
    if rnorm == 0.0:
        lam[...] = 0.0
        return stats
    inv = 1.0 if diag is None else np.where(diag > 0.0, 1.0 / np.where(diag > 0.0, diag, 1.0), 1.0)
    r = res - apply("lam")
    z = r * inv
    rz, rr = dots([(r, z), (r, r)])
    direction[...] = z
    it = 0
    while np.sqrt(rr) > tol * rnorm and it < maxiter:
        ap = apply("direction")
        pap = dots([(direction, ap)])[0]
        if not pap > 0.0:
            break
        alpha = rz / pap
        lam += alpha * direction
        r -= alpha * ap
        z = r * inv
        rz_new, rr = dots([(r, z), (r, r)])
        direction[...] = z + (rz_new / rz) * direction
        rz = rz_new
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
    return), starting from 2 lam - lam_prev (``lam_prev`` the solution before, then updated);
    ``lam_dir`` holds the search direction (with ghosts).  Collective."""
    n = p.nloc
    res = residual(p, nl, order, bop, weight, comm)
    s, diag = kernels.gpm_balance_weights(p.pos, p.mass, p.rho, p.h, nl.offsets, nl.indices)
    names = {"lam": "lam", "direction": "lam_dir"}

    def apply(which: str) -> np.ndarray:
        name = names[which]
        p.refresh_ghosts((name,))
        return kernels.gpm_balance_apply(s, getattr(p, name), nl.offsets, nl.indices)

    lam, direction, prev = p.lam[:, :n], p.lam_dir[:, :n], p.lam_prev   # views: updated in place
    big = float(np.max(np.abs(lam), initial=0.0))
    first = (comm.allreduce_max(big) if comm is not None else big) == 0.0  # no solution yet
    start = 2.0 * lam - prev
    prev[...] = lam
    lam[...] = start
    stats = cg(res, lam, direction, apply, lambda pairs: _dots(comm, pairs), tol, maxiter, diag=diag)
    if first:
        prev[...] = lam  # the next start is this solution, not twice it
    p.refresh_ghosts(("lam",))
    return stats
