"""Periodic images as ghosts: the neighbour sets through ghosts equal the brute-force sets over
all periodic images, including boxes thinner than the smoothing sphere (64 x 8 x 1 runs)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gpmtree.ghosts import wrap_positions
from gpmtree.parallel import get_comm
from gpmtree.parallel.domain import Domain
from gpmtree.tree import build_tree, curve_order, neighbours


def brute_image_pairs(pos, box, periodic, h):
    ndim, n = pos.shape
    kmax = [int(np.ceil(h / box[d])) + 1 if periodic[d] else 0 for d in range(ndim)]
    pairs = set()
    for shift in itertools.product(*[range(-k, k + 1) for k in kmax]):
        s = np.asarray(shift, dtype=float) * box
        d2 = np.sum((pos[:, None, :] + s[:, None, None] - pos[:, :, None]) ** 2, axis=0)  # [i, j]
        for i, j in zip(*np.nonzero(d2 < h * h)):
            pairs.add((int(i), int(j), shift))
    return pairs


@pytest.mark.parametrize(("box", "periodic"), [
    ((1.0, 0.125, 0.015625), (True, True, True)),     # the paper's thin box: many z images
    ((1.0, 0.3), (True, False)),                      # open in y
    ((0.2, 0.2, 0.2), (True, True, True)),            # box barely larger than 2h
])
def test_neighbours_through_ghosts_match_all_images(box, periodic, rng):
    box = np.asarray(box)
    ndim = box.size
    n = 150
    pos = np.asfortranarray(rng.uniform(0, 1, size=(ndim, n)) * box[:, None])
    pos = np.asfortranarray(pos[:, curve_order(pos)])      # the halo expects curve order
    h = 0.08
    origin = np.zeros(ndim)
    plan = Domain(get_comm(), origin, box, np.asarray(periodic)).make_plan(pos, h)
    src, shift = plan.send_idx, plan.send_shift           # serial: every ghost is a self-image
    allpos = np.asfortranarray(np.hstack([pos, pos[:, src] + shift]))
    rad = np.full(allpos.shape[1], h)
    tree = build_tree(allpos, rad)
    off, idx = neighbours(tree, allpos, rad, n, mode="gather")
    got = set()
    srcs = np.concatenate([np.arange(n), src])
    shifts = np.hstack([np.zeros((ndim, n)), shift])
    for i in range(n):
        for j in idx[off[i]:off[i + 1]]:
            s = tuple(int(round(v)) for v in shifts[:, j] / box)
            got.add((i, int(srcs[j]), s))
    assert got == brute_image_pairs(pos, box, periodic, h)


def test_wrap_positions():
    pos = np.array([[-0.1, 1.05, 0.5], [0.2, 0.3, 2.5]])
    wrap_positions(pos, np.zeros(2), np.array([1.0, 1.0]), np.array([True, False]))
    assert np.allclose(pos[0], [0.9, 0.05, 0.5]) and np.allclose(pos[1], [0.2, 0.3, 2.5])


@pytest.mark.parametrize("chunk", [1, 7, 1 << 22])
def test_halo_box_test_equals_every_point_against_every_box(chunk, rng):
    """The halo plan's sorted-slab test (gpmtree.parallel.domain._in_any_box) selects exactly the
    points that a test of every point against every box selects, including boxes shrunk to a
    point, boxes with no point and chunks that split the (point, box) pairs."""
    from gpmtree.parallel.domain import _in_any_box

    for _ in range(60):
        nd, n, nb = int(rng.integers(1, 4)), int(rng.integers(0, 400)), int(rng.integers(1, 70))
        scale = np.array([3.0, 1.0, 0.2])[:nd, None]
        x = rng.random((nd, n)) * scale
        c, w = rng.random((nd, nb)) * scale, rng.random((nd, nb)) * 0.3
        lo, hi = c - w, c + w
        if n:
            lo[:, 0] = hi[:, 0] = x[:, 0]           # a degenerate box on a point: closed bounds
        want = np.zeros(n, dtype=bool)
        for b in range(nb):
            want |= np.all((x >= lo[:, b:b + 1]) & (x <= hi[:, b:b + 1]), axis=0)
        assert np.array_equal(_in_any_box(x, lo, hi, chunk=chunk), want)


@pytest.mark.parametrize("ranks", [2, 3, 5])
def test_splitters_cut_the_curve_at_the_smallest_key_reaching_each_target(ranks, rng):
    """The probe search of Domain.splitters returns, for each target cost k/ranks of the total,
    the smallest key whose cost below it reaches the target (what a bisection finds), checked
    by brute force over the keys themselves (that minimum is 0 or one of the keys plus one)."""
    from types import SimpleNamespace

    for probes in (1, 7, 63):
        keys = np.sort(rng.integers(0, 2**62, 500)).astype(np.int64)
        keys[100:110] = keys[100]                       # repeated keys (coincident particles)
        cost = rng.integers(1, 300, keys.size).astype(np.float64)
        comm = SimpleNamespace(size=ranks, allreduce_sum=lambda x: x)
        dom = SimpleNamespace(comm=comm, wall={"splitters": 0.0})
        got = Domain.splitters(dom, keys, cost, probes=probes)
        cum = np.concatenate([[0.0], np.cumsum(cost)])
        for r, target in enumerate(cum[-1] * np.arange(1, ranks) / ranks):
            # cost below k is cum[#keys < k]; the smallest k reaching the target is a key's
            # successor boundary: k = key_j + 1 for the first j with cum[j + 1] >= target, or 0
            j = int(np.argmax(cum[1:] >= target))
            want = 0 if cum[0] >= target else int(keys[j]) + 1
            # (keys below want sum to cum[j + 1] >= target; any smaller k leaves key_j out)
            assert got[r] == want, (probes, r, got[r], want)
