"""Particle arrangements: any index range is generated alone and equals that slice of the
whole, so each MPI rank builds only its own particles and the set is rank-count independent."""

from __future__ import annotations

import numpy as np
import pytest

from gpmtree.ics import BLOCK, arrange


@pytest.mark.parametrize("kind", ["lattice", "pseudorandom", "random"])
def test_ranges_match_the_whole(kind):
    n = (37, 11, 29)  # not a multiple of the block size
    whole = arrange(kind, n, np.zeros(3), np.array([1.0, 0.3, 0.8]), 0.25, 5)
    total = whole.shape[1]
    cuts = [0, 1, BLOCK - 1, BLOCK + 3, total // 2, total - 1, total]
    parts = [arrange(kind, n, np.zeros(3), np.array([1.0, 0.3, 0.8]), 0.25, 5, a, b) for a, b in zip(cuts, cuts[1:])]
    assert np.array_equal(np.hstack(parts), whole)


def test_lattice_is_cell_centred_and_x_fastest():
    pos = arrange("lattice", (4, 2), np.zeros(2), np.array([1.0, 0.5]))
    assert np.allclose(pos[:, :5], [[0.125, 0.375, 0.625, 0.875, 0.125], [0.125, 0.125, 0.125, 0.125, 0.375]])


def test_random_inside_box_and_seeded():
    a = arrange("random", (1000,), np.array([-1.0]), np.array([2.0]), seed=3)
    b = arrange("random", (1000,), np.array([-1.0]), np.array([2.0]), seed=4)
    assert np.all((a >= -1) & (a < 1)) and not np.array_equal(a, b)
