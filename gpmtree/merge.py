"""Particle removal by merging (Maron & Howes 2003 sec. 3.4): two particles closer than
``frac`` h (the paper: h/100) become one, conserving mass, centre of mass, momentum, total
energy, volume and magnetic flux.  Not yet called by the driver (issue "Gravity and collapse",
item 5): it operates on the local particles' arrays and returns the merged set, to be called at
a tree rebuild (before the ghosts are made), after which the run's particle count, the ID
counter and the lists follow.

Rules for a pair (i, j), m = m_i + m_j:
  position  x = (m_i x_i + m_j x_j) / m          (centre of mass)
  velocity  v = (m_i v_i + m_j v_j) / m          (momentum)
  volume    V = m_i/rho_i + m_j/rho_j, rho = m / V (GPM's density is a particle property;
                                                  sum m/rho is kept)
  energy    m u = m_i u_i + m_j u_j + (1/2) m_i m_j / m |v_i - v_j|^2
            (the kinetic energy of the relative motion becomes heat; total energy kept)
  field     b V = b_i V_i + b_j V_j              (flux; the magnetic energy changes by
                                                  O(|b_i - b_j|^2), which is not put back)
  h         max(h_i, h_j) (reset at the next rebuild in neighbours mode)
  ID        the smaller of the two (IDs stay unique; none is reused)
A pair's external-potential energy changes by O(m g |x_i - x_j|^2 / h) on moving to the centre
of mass (second order in the separation, h/100); it is not compensated.  Pairs are chosen
greedily, closest first, each particle in at most one merge per call.  Pairs are searched
within the local particles only (a pair split between ranks waits until both are on one).
"""

from __future__ import annotations

import numpy as np

from gpmtree.tree import build_tree, neighbours

__all__ = ["close_pairs", "merge_pairs"]


def close_pairs(pos: np.ndarray, h: np.ndarray, frac: float = 0.01) -> np.ndarray:
    """Disjoint pairs (k, 2) int64 of particles closer than frac * min(h_i, h_j), closest
    first (greedy).  pos (ndim, n) float64 Fortran-ordered, h (n,) float64."""
    n = pos.shape[1]
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    rad = np.ascontiguousarray(frac * h, dtype=np.float64)
    tree = build_tree(pos, rad)
    off, idx = neighbours(tree, pos, rad, n, mode="gather")
    rows = np.repeat(np.arange(n), np.diff(off))
    cols = idx.astype(np.int64)
    keep = cols > rows                       # each pair once; self excluded
    i, j = rows[keep], cols[keep]
    d = np.sqrt(np.sum((pos[:, i] - pos[:, j]) ** 2, axis=0))
    ok = d < frac * np.minimum(h[i], h[j])
    i, j, d = i[ok], j[ok], d[ok]
    used = np.zeros(n, dtype=bool)
    out = []
    for k in np.argsort(d, kind="stable"):
        a, b = i[k], j[k]
        if not (used[a] or used[b]):
            used[a] = used[b] = True
            out.append((a, b))
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)


def merge_pairs(cols: dict[str, np.ndarray], pairs: np.ndarray) -> dict[str, np.ndarray]:
    """The particle columns (name -> (n,) or (k, n)) with each pair merged into its first
    member's slot, rewritten as above, and the second members removed.  Needs pos, vel, mass,
    rho, u, h, ids; b if present; every other column keeps the survivor's value."""
    a, b = pairs[:, 0], pairs[:, 1]
    ids = cols["ids"]
    swap = ids[b] < ids[a]                   # the survivor carries the smaller ID
    a, b = np.where(swap, b, a), np.where(swap, a, b)
    out = {k: v.copy() for k, v in cols.items()}
    mi, mj = cols["mass"][a], cols["mass"][b]
    m = mi + mj
    vi, vj = cols["vel"][:, a], cols["vel"][:, b]
    Vi, Vj = mi / cols["rho"][a], mj / cols["rho"][b]
    out["mass"][a] = m
    out["pos"][:, a] = (mi * cols["pos"][:, a] + mj * cols["pos"][:, b]) / m
    out["vel"][:, a] = (mi * vi + mj * vj) / m
    out["rho"][a] = m / (Vi + Vj)
    dk = 0.5 * mi * mj / m * np.sum((vi - vj) ** 2, axis=0)
    out["u"][a] = (mi * cols["u"][a] + mj * cols["u"][b] + dk) / m
    out["h"][a] = np.maximum(cols["h"][a], cols["h"][b])
    if "b" in cols:
        out["b"][:, a] = (Vi * cols["b"][:, a] + Vj * cols["b"][:, b]) / (Vi + Vj)
    keep = np.ones(ids.size, dtype=bool)
    keep[b] = False
    return {k: (np.asfortranarray(v[:, keep]) if v.ndim == 2 else np.ascontiguousarray(v[keep]))
            for k, v in out.items()}
