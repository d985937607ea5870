"""Particle arrangements for initial conditions: lattice, pseudo-random lattice, random.

Lattice points sit at cell centres, origin + (i + 1/2) dx_d.  "pseudorandom" displaces each
lattice point uniformly by up to +-jitter dx_d per axis; "random" draws positions uniformly
in the box.  Random numbers come in fixed blocks of particle indices (PCG64 seeded with the
scene's seed and the block number), so each rank generates just its own range of particles and
the arrangement is the same for every number of ranks.
"""

from __future__ import annotations

import numpy as np


#: particles per random-number block: block b draws from PCG64 seeded with (seed, b), so any
#: range of particle indices is generated alone, identically for every number of ranks
BLOCK = 4096


def lattice(n: tuple[int, ...], origin: np.ndarray, box: np.ndarray, start: int = 0,
            stop: int | None = None) -> np.ndarray:
    """Cell-centred lattice points [start, stop) in x-fastest order."""
    total = int(np.prod(n))
    idx = np.arange(start, total if stop is None else stop, dtype=np.int64)
    pos = np.empty((len(n), idx.size))
    rest = idx
    for d in range(len(n)):
        pos[d] = origin[d] + (rest % n[d] + 0.5) * box[d] / n[d]
        rest = rest // n[d]
    return np.asfortranarray(pos)


def uniform_block_draws(ndim: int, seed: int, start: int, stop: int) -> np.ndarray:
    """U(0, 1) numbers (ndim, stop - start) for particle indices [start, stop), by blocks."""
    out = np.empty((ndim, stop - start))
    for b in range(start // BLOCK, (stop - 1) // BLOCK + 1 if stop > start else start // BLOCK):
        lo, hi = max(start, b * BLOCK), min(stop, (b + 1) * BLOCK)
        draws = np.random.default_rng([seed, b]).uniform(0.0, 1.0, size=(BLOCK, ndim)).T
        out[:, lo - start: hi - start] = draws[:, lo - b * BLOCK: hi - b * BLOCK]
    return out


def arrange(kind: str, n: tuple[int, ...], origin, box, jitter: float = 0.25, seed: int = 1,
            start: int = 0, stop: int | None = None) -> np.ndarray:
    """Positions of particles [start, stop) of the arrangement (all by default)."""
    origin = np.asarray(origin, dtype=float)
    box = np.asarray(box, dtype=float)
    total = int(np.prod(n))
    stop = total if stop is None else stop
    if kind == "lattice":
        return lattice(n, origin, box, start, stop)
    if kind == "pseudorandom":
        pos = lattice(n, origin, box, start, stop)
        dx = (box / np.asarray(n))[:, None]
        pos += jitter * dx * (2.0 * uniform_block_draws(len(n), seed, start, stop) - 1.0)
        return np.asfortranarray(pos)
    if kind == "random":
        pos = origin[:, None] + box[:, None] * uniform_block_draws(len(n), seed, start, stop)
        return np.asfortranarray(pos)
    raise ValueError(f"unknown particle arrangement {kind!r}")
