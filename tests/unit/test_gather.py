"""Records gathered for plots: sorted by ID, and subsampled to a cap."""

from __future__ import annotations

import numpy as np

from gpmtree.driver import gather_state
from gpmtree.parallel import get_comm
from gpmtree.problems.base import State


def make_state(n: int) -> State:
    rng = np.random.default_rng(2)
    ids = rng.permutation(np.arange(1, n + 1, dtype=np.uint64))
    x = ids.astype(float)
    return State(0.5, np.vstack([x, 2 * x]), np.vstack([-x, x]), x, x, x, x, x, ids)


def test_sorted_by_id():
    g = gather_state(get_comm(), make_state(100))
    assert np.array_equal(g.ids, np.arange(1, 101)) and np.array_equal(g.pos[0], g.ids.astype(float))


def test_capped():
    g = gather_state(get_comm(), make_state(1000), max_total=300)
    assert 250 <= g.ids.size <= 300 and np.all(np.diff(g.ids.astype(np.int64)) > 0)
