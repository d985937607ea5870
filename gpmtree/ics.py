"""Particle arrangements for initial conditions: lattice, pseudo-random lattice, random.

Lattice points sit at cell centres, origin + (i + 1/2) dx_d.  "pseudorandom" displaces each
lattice point uniformly by up to +-jitter dx_d per axis; "random" draws positions uniformly
in the box.  Both use numpy's PCG64 with the scene's seed, so a run is reproducible.
"""

from __future__ import annotations

import numpy as np


def lattice(n: tuple[int, ...], origin: np.ndarray, box: np.ndarray) -> np.ndarray:
    axes = [origin[d] + (np.arange(n[d]) + 0.5) * box[d] / n[d] for d in range(len(n))]
    grids = np.meshgrid(*axes, indexing="ij")
    return np.asfortranarray(np.stack([g.ravel(order="F") for g in grids]))


def arrange(kind: str, n: tuple[int, ...], origin, box, jitter: float = 0.25, seed: int = 1) -> np.ndarray:
    origin = np.asarray(origin, dtype=float)
    box = np.asarray(box, dtype=float)
    rng = np.random.default_rng(seed)
    if kind == "lattice":
        return lattice(n, origin, box)
    if kind == "pseudorandom":
        pos = lattice(n, origin, box)
        dx = (box / np.asarray(n))[:, None]
        pos += jitter * dx * rng.uniform(-1.0, 1.0, size=pos.shape)
        return np.asfortranarray(pos)
    if kind == "random":
        npart = int(np.prod(n))
        pos = origin[:, None] + box[:, None] * rng.uniform(0.0, 1.0, size=(len(n), npart))
        return np.asfortranarray(pos)
    raise ValueError(f"unknown particle arrangement {kind!r}")
