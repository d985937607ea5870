"""Periodic images as ghost particles.

The tree and the neighbour search are non-periodic; periodicity enters only through ghost
copies of particles lying within ``reach`` of a periodic face, for every image shift needed.
This also covers boxes thinner than 2h in a redundant direction (the paper's 64 x 8 x 1 runs),
where one particle has several images inside a smoothing sphere: shifts run over
-ceil(reach/L) ... ceil(reach/L).  Axes are treated in turn, images of images included, so edge
and corner images exist.  Ghosts of MPI neighbours will join the same list.
"""

from __future__ import annotations

import numpy as np


def wrap_positions(pos: np.ndarray, origin: np.ndarray, box: np.ndarray, periodic: np.ndarray) -> None:
    """Map positions on periodic axes back into [origin, origin + box), in place."""
    for d in np.nonzero(periodic)[0]:
        pos[d] = origin[d] + np.mod(pos[d] - origin[d], box[d])


def periodic_images(pos: np.ndarray, origin: np.ndarray, box: np.ndarray, periodic: np.ndarray,
                    reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Sources (indices of local particles) and shifts of all images within reach of the box.

    pos: (ndim, n) local positions inside the box.  Returns src (nghost,) int64 and shift
    (ndim, nghost) such that pos[:, src] + shift are the ghost positions.
    """
    ndim, n = pos.shape
    src = np.arange(n, dtype=np.int64)
    shift = np.zeros((ndim, n))
    for d in range(ndim):
        if not periodic[d]:
            continue
        length = float(box[d])
        kmax = int(np.ceil(reach / length))
        lo, hi = origin[d] - reach, origin[d] + length + reach
        x = pos[d, src] + shift[d]
        parts_src, parts_shift = [src], [shift]
        for s in range(-kmax, kmax + 1):
            if s == 0:
                continue
            xs = x + s * length
            sel = (xs >= lo) & (xs < hi)
            if not np.any(sel):
                continue
            sh = shift[:, sel].copy()
            sh[d] += s * length
            parts_src.append(src[sel])
            parts_shift.append(sh)
        src = np.concatenate(parts_src)
        shift = np.concatenate(parts_shift, axis=1)
    return src[n:], np.asfortranarray(shift[:, n:])
