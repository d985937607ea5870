"""Smoothing lengths from the neighbour lists at a rebuild (gpmtree.neighbours.smoothing_from_lists)
against the tree search (smoothing_for_count): the same bits wherever a row is complete, and
rows refused where the drift bound leaves them incomplete."""

from __future__ import annotations

import numpy as np
import pytest

from gpmtree.neighbours import build_neighbour_list, drift_bounds, smoothing_for_count, smoothing_from_lists
from gpmtree.parallel import get_comm
from gpmtree.particles import Particles


def cloud(rng, n=2500, h=0.16):
    pos = np.asfortranarray(rng.random((3, n)))
    return Particles.from_arrays(pos, np.zeros((3, n), order="F"), np.ones(n), np.ones(n), np.ones(n), np.full(n, h))


def test_list_rows_give_the_tree_searchs_h(rng):
    p = cloud(rng)
    _, nl = build_neighbour_list(p, "symmetric", 0.3)
    # move the particles a little after the build, as between rebuilds
    p.pos[:, : p.nloc] += 0.004 * (rng.random((3, p.nloc)) - 0.5)
    d, _ = drift_bounds(p, get_comm(), 0.0)
    assert 0.0 < d <= np.sqrt(3) * 0.002
    want = smoothing_for_count(p, 40)
    flag = rng.random(p.nloc) < 0.6
    rows, h, cnt = smoothing_from_lists(p, nl, 40, flag, d)
    # particles near the cloud's faces see one side only: their (k+1)-th neighbour can lie
    # beyond the list radius (measured: 89 % of the flagged rows resolved)
    assert flag[rows].all() and rows.size > 0.8 * np.count_nonzero(flag)
    assert np.array_equal(h, want[rows])            # bit for bit
    assert np.all(cnt == 40)                        # random points: no ties, k inside h


def test_incomplete_rows_are_left_to_the_tree(rng):
    p = cloud(rng)
    _, nl = build_neighbour_list(p, "symmetric", 0.3)
    flag = np.ones(p.nloc, dtype=bool)
    # a drift bound that leaves less than the k + 1 nearest in the trusted radius: no row
    rows, _, _ = smoothing_from_lists(p, nl, 40, flag, 0.5 * float(np.min(p.list_radius)))
    assert rows.size == 0
    # more neighbours than any row holds: none either
    rows, _, _ = smoothing_from_lists(p, nl, 400, flag, 0.0)
    assert rows.size == 0


def test_tied_lattice_shells_enclosed_whole_as_the_tree_search_does():
    """On a lattice the k-th and (k+1)-th neighbours tie (a shell straddles k): h encloses the
    shell with the same margin and bits as the tree search, and the count is the whole shell."""
    g = (np.arange(12) + 0.5) / 12
    pos = np.asfortranarray(np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1))
    n = pos.shape[1]
    p = Particles.from_arrays(pos, np.zeros((3, n), order="F"), np.ones(n), np.ones(n), np.ones(n),
                              np.full(n, 3.2 / 12))
    _, nl = build_neighbour_list(p, "symmetric", 0.3)
    for k in (20, 32, 40):                  # inside the shells r^2 = 5 (32 others), 6 (56)
        want = smoothing_for_count(p, k)
        rows, h, cnt = smoothing_from_lists(p, nl, k, np.ones(n, dtype=bool), 0.0)
        assert rows.size > 0.2 * n          # interior particles (the faces see one side)
        assert np.array_equal(h, want[rows])
        d2 = np.sum((pos[:, None, rows] - pos[:, :, None]) ** 2, axis=0)          # [j, q]
        assert np.array_equal(cnt, np.count_nonzero((d2 < h * h) & (d2 > 0), axis=0))
