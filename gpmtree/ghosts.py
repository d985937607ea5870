"""Periodic boxes: positions are wrapped into the box at every rebuild.

The tree and the neighbour search are non-periodic; periodicity enters only through ghost
copies (periodic images), made by the halo of gpmtree.parallel.domain together with the
ghosts of other ranks.
"""

from __future__ import annotations

import numpy as np


def wrap_positions(pos: np.ndarray, origin: np.ndarray, box: np.ndarray, periodic: np.ndarray) -> None:
    """Map positions on periodic axes back into [origin, origin + box), in place."""
    for d in np.nonzero(periodic)[0]:
        pos[d] = origin[d] + np.mod(pos[d] - origin[d], box[d])
