"""Neighbour lists with a skin, reused between tree rebuilds.

A list is built from the tree with search radius R_i = h_i (1 + skin) over all particles
(local + ghost), for the local particles only ("gather": r_ij < R_i; "symmetric":
r_ij < max(R_i, R_j), which SPH's symmetrised forces need).  Kernels filter r_ij < h_i
themselves, so a list stays exact while no pair can have entered a sphere since the build.

Validity check (sufficient): every pair's separation changed by at most 2 d_max, d_max the
largest displacement of any particle since the build (ghosts move with their sources), so the
list holds while h_i + 2 (d_max + margin) <= R_i for every particle, margin covering the motion
within the coming step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpmtree.particles import Particles
from gpmtree.tree import SearchBuffers, Tree, build_tree, kth_distances, neighbours


@dataclass
class NeighbourList:
    offsets: np.ndarray  # (nloc + 1,) int64
    indices: np.ndarray  # (nnz,) int32
    mode: str
    radius: np.ndarray  # (nloc,) search radius of the build
    pos0: np.ndarray  # (ndim, nloc) positions at the build

    @property
    def nnz(self) -> int:
        return int(self.indices.size)

    def max_displacement(self, p: Particles) -> float:
        """Largest displacement of a local particle since the build."""
        n = p.nloc
        d = p.pos[:, :n] - self.pos0
        return float(np.sqrt(np.max(np.sum(d * d, axis=0)))) if n else 0.0

    def valid(self, p: Particles, margin: float = 0.0, dmax: float | None = None) -> bool:
        """This rank's check; dmax defaults to this rank's largest displacement (the driver
        passes the one over all ranks and reduces the verdict)."""
        dmax = self.max_displacement(p) if dmax is None else dmax
        return bool(np.all(p.h[: p.nloc] + 2.0 * (dmax + margin) <= self.radius))


def build_neighbour_list(p: Particles, mode: str, skin: float, buffers: SearchBuffers | None = None,
                         reuse: Tree | None = None) -> tuple[Tree, NeighbourList]:
    """Tree over all particles and the lists of the local ones.  buffers / reuse: storage of
    the previous build to fill again (performance only: first-touch page faults)."""
    rad = np.ascontiguousarray(p.h * (1.0 + skin))
    tree = build_tree(p.pos, rad, reuse=reuse)
    off, idx = neighbours(tree, p.pos, rad, p.nloc, mode=mode, buffers=buffers)
    return tree, NeighbourList(off, idx, mode, rad[: p.nloc].copy(), p.pos[:, : p.nloc].copy())


def smoothing_for_count(p: Particles, k: int) -> np.ndarray:
    """h_i halfway between the k-th and (k+1)-th nearest other particle: exactly k inside.

    Where the two distances tie (a lattice shell straddles k), h_i encloses the whole shell
    with a relative margin of 1e-6, so that round-off in positions can never split a
    symmetric shell (which would seed spurious cross-field dispersion).
    """
    tree = build_tree(p.pos, np.ascontiguousarray(p.h))
    # h itself encloses about k neighbours: start a little wider so one pass suffices
    dk, dk1 = kth_distances(tree, p.pos, p.nloc, k, np.ascontiguousarray(1.15 * p.h[: p.nloc]))
    tie = dk1 - dk <= 1e-9 * dk
    return np.where(tie, dk * (1.0 + 1e-6), 0.5 * (dk + dk1))
