"""Tests of the Morton curve, tree and neighbour search (gpmtree.tree) against brute force.

The brute force evaluates the documented rule with the kernel's own floating-point
expression: d2 = (x_j - x_i)**2 summed over d = 0..ndim-1 in order, compared strictly with
rad_i**2 (gather) or max(rad_i, rad_j)**2 (symmetric).  So neighbour sets must agree exactly,
ties (lattices, distances equal to the radius) included.
"""

from __future__ import annotations

import numpy as np
import pytest

from gpmtree import tree as T

# --------------------------------------------------------------------------- helpers

def _f(a):
    return np.asfortranarray(a, dtype=np.float64)


def _d2(pos, nq):
    """Squared distances (nq, n), accumulated over dimensions in order, as the kernel does."""
    d2 = np.zeros((nq, pos.shape[1]))
    for d in range(pos.shape[0]):
        d2 += (pos[d][None, :] - pos[d][:nq, None]) ** 2
    return d2


def brute_csr(pos, rad, nq, mode):
    d2 = _d2(pos, nq)
    if mode == "gather":
        mask = d2 < (rad[:nq] ** 2)[:, None]
    else:
        mask = d2 < np.maximum(rad[:nq, None], rad[None, :]) ** 2
    rows, cols = np.nonzero(mask)                # row-major: ascending j within each row
    offsets = np.zeros(nq + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=nq), out=offsets[1:])
    return offsets, cols.astype(np.int32)


def brute_kth(pos, nq, k):
    """Distances to the k-th and (k+1)-th nearest other particle (self excluded)."""
    d = np.sqrt(_d2(pos, nq))
    d[np.arange(nq), np.arange(nq)] = np.inf
    d.partition(k, axis=1)                        # d[:, :k] <= d[:, k] <= d[:, k+1:]
    return d[:, :k].max(axis=1), d[:, k].copy()


def assert_same_lists(pos, rad, nq, mode, tree=None, **kw):
    tree = T.build_tree(pos, rad) if tree is None else tree
    off, idx = T.neighbours(tree, pos, rad, nq, mode, **kw)
    ref_off, ref_idx = brute_csr(pos, rad, nq, mode)
    assert off.dtype == np.int64 and idx.dtype == np.int32
    assert off.shape == (nq + 1,) and off[0] == 0
    np.testing.assert_array_equal(off, ref_off)
    np.testing.assert_array_equal(idx, ref_idx)  # same sets, each row ascending
    return off, idx


def uniform(ndim, n, seed):
    rng = np.random.default_rng(seed)
    return _f(rng.random((ndim, n)))


def blobs(ndim, n, seed):
    """Three Gaussian blobs of widths 0.005, 0.03, 0.15 plus a uniform background."""
    rng = np.random.default_rng(seed)
    parts, sig = [], [0.005, 0.03, 0.15]
    m = n // 4
    for s, c in zip(sig, rng.random((3, ndim))):
        parts.append(c[:, None] + s * rng.standard_normal((ndim, m)))
    parts.append(rng.random((ndim, n - 3 * m)))
    return _f(np.concatenate(parts, axis=1)[:, rng.permutation(n)])


def plummer(ndim, n, seed):
    rng = np.random.default_rng(seed)
    u = rng.uniform(1e-3, 0.99, n)
    r = (u ** (-2.0 / 3.0) - 1.0) ** -0.5
    v = rng.standard_normal((ndim, n))
    return _f(r * v / np.linalg.norm(v, axis=0))


def kth_radius(pos, k):
    """Radius holding k neighbours per particle (brute force), i.e. adapted to the density:
    midway between the k-th and (k+1)-th distance (self counted), so no pair is within
    rounding of a radius (exact ties are tested on lattices, where arithmetic is exact)."""
    n = pos.shape[1]
    d = np.partition(np.sqrt(_d2(pos, n)), (k - 1, k), axis=1)
    return np.ascontiguousarray(0.5 * (d[:, k - 1] + d[:, k]))


NG = {1: 1500, 2: 2000, 3: 2500}


# --------------------------------------------------------------------------- neighbours

@pytest.mark.parametrize("ndim", [1, 2, 3])
@pytest.mark.parametrize("mode", ["gather", "symmetric"])
def test_uniform_variable_radii(ndim, mode):
    n = NG[ndim]
    pos = uniform(ndim, n, 1 + ndim)
    rng = np.random.default_rng(7)
    rad = (30.0 / n) ** (1.0 / ndim) * rng.uniform(0.3, 3.0, n)  # radii vary 10x
    nq = (3 * n) // 4                                            # the rest act as ghosts
    off, idx = assert_same_lists(pos, rad, nq, mode)
    assert off[-1] > 5 * nq
    # self included in every row
    assert all(i in idx[off[i]:off[i + 1]] for i in range(0, nq, 97))


@pytest.mark.parametrize("ndim", [1, 2, 3])
@pytest.mark.parametrize("make", [blobs, plummer], ids=["blobs", "plummer"])
def test_clustered_density_adapted_radii(ndim, make):
    n = NG[ndim]
    pos = make(ndim, n, 11 * ndim)
    rad = kth_radius(pos, {1: 4, 2: 12, 3: 30}[ndim])
    assert rad.max() / rad.min() > 10.0
    tree = T.build_tree(pos, rad, leafsize=8)
    for mode in ("gather", "symmetric"):
        assert_same_lists(pos, rad, n, mode, tree=tree)


@pytest.mark.parametrize("ndim", [1, 2, 3])
def test_lattice_ties_strict_rule(ndim):
    """Exact lattice, spacing 0.25 (exact binary): distances equal to rad are excluded."""
    m = {1: 200, 2: 30, 3: 11}[ndim]
    g = np.meshgrid(*[np.arange(m) * 0.25] * ndim, indexing="ij")
    pos = _f(np.stack([a.ravel() for a in g]))
    n = pos.shape[1]
    interior = np.all((pos > 0.3) & (pos < 0.25 * (m - 1) - 0.3), axis=0)
    expect = {  # interior row lengths for rad = 0.25, just above, 0.25*sqrt(2) (rounded up)
        1: (1, 3, 3), 2: (1, 5, 9), 3: (1, 7, 19)}[ndim]
    for r, want in zip([0.25, np.nextafter(0.25, 1.0), 0.25 * np.sqrt(2.0)], expect):
        rad = np.full(n, r)
        for mode in ("gather", "symmetric"):
            off, _ = assert_same_lists(pos, rad, n, mode)
            assert set(np.diff(off)[interior]) == {want}
    # mixed radii on the lattice: symmetric = max rule, ties again excluded
    rad = np.where(np.arange(n) % 3 == 0, 0.5, 0.25)
    for mode in ("gather", "symmetric"):
        assert_same_lists(pos, rad, n, mode)


def test_coincident_particles_and_oversized_leaf():
    rng = np.random.default_rng(3)
    pos = np.concatenate([np.full((3, 40), 0.5), rng.random((3, 300))], axis=1)
    pos = _f(pos)
    rad = np.full(pos.shape[1], 0.1)
    tree = T.build_tree(pos, rad, leafsize=4)
    leaves = tree.node_child[: tree.nnodes] == 0
    assert tree.node_count[: tree.nnodes][leaves].max() >= 40   # all-equal keys stay together
    assert_same_lists(pos, rad, pos.shape[1], "symmetric", tree=tree)


def test_radii_may_change_after_build():
    pos = blobs(3, 1500, 5)
    rad0 = np.full(1500, 0.01)
    tree = T.build_tree(pos, rad0)
    rad = kth_radius(pos, 20)
    srad0 = tree.srad.copy()
    for mode in ("gather", "symmetric"):
        assert_same_lists(pos, rad, 1000, mode, tree=tree)
    np.testing.assert_array_equal(tree.srad, srad0)                # tree not modified


def test_index_capacity_overflow_retries():
    pos = uniform(3, 1200, 9)
    rad = np.full(1200, 0.12)
    off, _ = assert_same_lists(pos, rad, 1200, "gather", capacity=10)
    assert off[-1] > 10
    assert_same_lists(pos, rad, 0, "gather")                        # no queries


def test_search_buffers_reused_and_grown():
    pos = uniform(3, 1500, 12)
    bufs = T.SearchBuffers()
    for r, nq in [(0.05, 1500), (0.15, 1000), (0.08, 1500)]:     # second call must grow
        rad = np.full(1500, r)
        tree = T.build_tree(pos, rad)
        size_before = bufs.indices.shape[0]
        off, idx = T.neighbours(tree, pos, rad, nq, buffers=bufs, capacity=nq * 8)
        ref_off, ref_idx = brute_csr(pos, rad, nq, "gather")
        np.testing.assert_array_equal(off, ref_off)
        np.testing.assert_array_equal(idx, ref_idx)
        assert np.shares_memory(idx, bufs.indices)
        assert bufs.indices.shape[0] >= max(size_before, off[-1])


def test_build_reusing_a_previous_tree():
    pos = blobs(3, 1500, 13)
    rad = kth_radius(pos, 20)
    old = T.build_tree(uniform(3, 1500, 14), rad)
    keys_buf = old.keys
    tree = T.build_tree(pos, rad, reuse=old)
    assert tree.keys is keys_buf                                    # storage reused
    ref = T.build_tree(pos, rad)
    assert tree.nnodes == ref.nnodes
    for name in ("keys", "perm", "spos", "srad"):
        np.testing.assert_array_equal(getattr(tree, name), getattr(ref, name))
    for name in ("node_first", "node_count", "node_child", "node_next", "node_rmax"):
        np.testing.assert_array_equal(getattr(tree, name)[: tree.nnodes],
                                      getattr(ref, name)[: ref.nnodes])
    assert_same_lists(pos, rad, 1500, "symmetric", tree=tree)
    other = T.build_tree(pos[:2].copy(order="F"), rad, reuse=tree)  # other shape: fresh arrays
    assert other.keys is not tree.keys


def test_node_capacity_overflow_retries():
    pos = uniform(2, 1000, 4)
    rad = np.full(1000, 0.05)
    tree = T.build_tree(pos, rad, leafsize=2, ncap=3)
    ref = T.build_tree(pos, rad, leafsize=2)
    assert tree.nnodes == ref.nnodes > 3
    assert_same_lists(pos, rad, 1000, "gather", tree=tree)


@pytest.mark.parametrize("leafsize", [1, 3, 8, 16, 64])
def test_leafsize_does_not_change_lists(leafsize):
    pos = blobs(3, 1200, 2)
    rad = kth_radius(pos, 25)
    tree = T.build_tree(pos, rad, leafsize=leafsize)
    assert_same_lists(pos, rad, 1200, "symmetric", tree=tree)


def test_tiny_sets():
    pos = _f([[0.5], [0.5]])
    off, idx = T.neighbours(T.build_tree(pos, np.ones(1)), pos, np.ones(1), 1)
    assert list(off) == [0, 1] and list(idx) == [0]
    pos = _f([[0.0, 1.0, 3.0]])
    rad = np.array([1.5, 0.5, 0.5])
    assert_same_lists(pos, rad, 3, "gather")
    assert_same_lists(pos, rad, 3, "symmetric")


# --------------------------------------------------------------------------- tree structure

@pytest.mark.parametrize("ndim", [1, 2, 3])
def test_tree_invariants(ndim):
    pos = blobs(ndim, 2000, 8)
    rad = kth_radius(pos, 10)
    ls = 8
    t = T.build_tree(pos, rad, leafsize=ls)
    nn = t.nnodes
    first, count = t.node_first[:nn], t.node_count[:nn]
    child, nxt = t.node_child[:nn], t.node_next[:nn]
    assert first[0] == 1 and count[0] == t.n
    np.testing.assert_array_equal(np.sort(t.perm), np.arange(1, t.n + 1))
    assert np.all(np.diff(t.keys) >= 0)
    np.testing.assert_array_equal(t.spos, pos[:, t.order].T)
    leaves = child == 0
    # leaves tile the tree order, in preorder
    lf, lc = first[leaves], count[leaves]
    np.testing.assert_array_equal(lf[1:], (lf + lc)[:-1])
    assert lf[0] == 1 and lf[-1] + lc[-1] == t.n + 1
    assert np.all(count[leaves] <= ls)                   # no coincident points here
    for p in range(1, nn + 1):
        a, c = first[p - 1], count[p - 1]
        x = t.spos[a - 1 : a - 1 + c]
        np.testing.assert_array_equal(t.node_bmin[:, p - 1], x.min(axis=0))
        np.testing.assert_array_equal(t.node_bmax[:, p - 1], x.max(axis=0))
        assert t.node_rmax[p - 1] == t.srad[a - 1 : a - 1 + c].max()
        if child[p - 1]:
            assert child[p - 1] == p + 1 and c > ls
            kids, q = [], child[p - 1]
            while q != nxt[p - 1]:
                kids.append(q)
                q = nxt[q - 1]
            assert len(kids) >= 2 and sum(count[q - 1] for q in kids) == c
            assert first[kids[0] - 1] == a
    # the stack-free walk visits every node exactly once, in preorder
    seen, p = [], 1
    while p:
        seen.append(p)
        p = child[p - 1] or nxt[p - 1]
    assert seen == list(range(1, nn + 1))


# --------------------------------------------------------------------------- Morton keys

def _spread(v, ndim, nb):
    out = 0
    for b in range(nb):
        out |= ((v >> b) & 1) << (ndim * b)
    return out


@pytest.mark.parametrize("ndim", [1, 2, 3])
def test_morton_keys_match_reference(ndim):
    nb = {1: 62, 2: 31, 3: 21}[ndim]
    pos = uniform(ndim, 300, 20 + ndim)
    lo, width = np.full(ndim, -0.1), 1.3
    keys, perm = T.morton_keys(pos, lo, width)
    scale = 2.0**nb / width
    ref = []
    for i in range(pos.shape[1]):
        key = 0
        for d in range(ndim):
            c = min(int((pos[d, i] - lo[d]) * scale), 2**nb - 1)
            key |= _spread(c, ndim, nb) << d
        ref.append(key)
    ref = np.array(ref, dtype=np.int64)
    np.testing.assert_array_equal(keys, ref[perm])
    np.testing.assert_array_equal(perm, np.argsort(ref, kind="stable"))
    assert keys.max() < 2 ** (nb * ndim)


def test_curve_order_and_clamping():
    pos = uniform(3, 1000, 6)
    order = T.curve_order(pos)
    assert order.dtype == np.intp
    np.testing.assert_array_equal(np.sort(order), np.arange(1000))
    tree = T.build_tree(pos, np.full(1000, 0.1))
    np.testing.assert_array_equal(order, tree.order)      # same curve as the tree
    # the first octant comes first; points outside the cube clamp to its faces
    k, _ = T.morton_keys(_f([[-5.0, 0.0, 0.99, 7.0]]), lo=[0.0], width=1.0)
    assert k[0] == 0 and k[1] == 0 and k[-1] == 2**62 - 1
    # equal keys keep storage order (stable)
    _, p = T.morton_keys(_f(np.zeros((2, 5))))
    np.testing.assert_array_equal(p, np.arange(5))


# --------------------------------------------------------------------------- k-th distances

@pytest.mark.parametrize("ndim", [1, 2, 3])
@pytest.mark.parametrize("make", [uniform, blobs], ids=["uniform", "blobs"])
def test_kth_distances_brute(ndim, make):
    n = NG[ndim]
    pos = make(ndim, n, 30 + ndim)
    k = {1: 5, 2: 20, 3: 40}[ndim]
    tree = T.build_tree(pos, np.zeros(n))
    nq = n - 200
    ref_k, ref_k1 = brute_kth(pos, nq, k)
    rng = np.random.default_rng(1)
    guesses = [None, ref_k * rng.uniform(0.05, 3.0, nq), np.full(nq, 1e-9)]  # retries, too big
    for g in guesses:
        dk, dk1 = T.kth_distances(tree, pos, nq, k, g)
        np.testing.assert_allclose(dk, ref_k, rtol=1e-14, atol=0)
        np.testing.assert_allclose(dk1, ref_k1, rtol=1e-14, atol=0)
    # h = (dk + dk1)/2 holds exactly k others (when dk < dk1)
    h = 0.5 * (dk + dk1)
    off, _ = T.neighbours(tree, pos, np.concatenate([h, np.ones(n - nq)]), nq)
    gap = dk < dk1
    np.testing.assert_array_equal((np.diff(off) - 1)[gap], k)


def test_kth_distances_lattice_ties_and_coincident():
    m = 12
    g = np.meshgrid(*[np.arange(m, dtype=float)] * 3, indexing="ij")
    pos = _f(np.stack([a.ravel() for a in g]))
    pos = _f(np.concatenate([pos, pos[:, :5]], axis=1))          # 5 duplicated points
    n = pos.shape[1]
    tree = T.build_tree(pos, np.zeros(n))
    for k in (1, 6, 7, 18, 26):
        dk, dk1 = T.kth_distances(tree, pos, n, k, np.full(n, 1.0))
        ref_k, ref_k1 = brute_kth(pos, n, k)
        np.testing.assert_array_equal(dk, ref_k)
        np.testing.assert_array_equal(dk1, ref_k1)
    dk, _ = T.kth_distances(tree, pos, n, 1, None)
    assert dk[0] == 0.0 and dk[n - 1] == 0.0                       # duplicate at distance 0


# --------------------------------------------------------------------------- argument checks

def test_input_checks():
    pos = uniform(3, 100, 1)
    rad = np.full(100, 0.2)
    with pytest.raises(TypeError, match="float64"):
        T.build_tree(pos.astype(np.float32), rad)
    with pytest.raises(ValueError, match="Fortran-contiguous"):
        T.build_tree(np.ascontiguousarray(pos), rad)
    with pytest.raises(TypeError, match="numpy.ndarray"):
        T.build_tree(pos.tolist(), rad)
    with pytest.raises(TypeError, match="rad must have dtype"):
        T.build_tree(pos, rad.astype(np.int64))
    with pytest.raises(ValueError, match="shape"):
        T.build_tree(pos, rad[:50])
    with pytest.raises(ValueError, match="ndim in 1..3"):
        T.build_tree(_f(np.zeros((4, 10))), np.ones(10))
    with pytest.raises(ValueError, match="Fortran-contiguous"):
        T.build_tree(pos, np.full(200, 0.2)[::2])
    tree = T.build_tree(pos, rad)
    with pytest.raises(ValueError, match="mode"):
        T.neighbours(tree, pos, rad, 100, mode="scatter")
    with pytest.raises(ValueError, match="nquery"):
        T.neighbours(tree, pos, rad, 101)
    with pytest.raises(ValueError, match="built for"):
        T.neighbours(tree, pos[:2].copy(order="F"), rad, 10)
    with pytest.raises(ValueError, match="negative or NaN"):
        T.neighbours(tree, pos, -rad, 10)
    with pytest.raises(ValueError, match="k must be"):
        T.kth_distances(tree, pos, 10, 99)
    with pytest.raises(TypeError, match="rguess"):
        T.kth_distances(tree, pos, 10, 5, np.ones(10, dtype=np.float32))
    with pytest.raises(ValueError, match="leafsize"):
        T.build_tree(pos, rad, leafsize=0)


@pytest.mark.parametrize("pair", [False, True])
def test_rows_min_within_against_brute_force(pair):
    """The smallest value over each row's entries within h_i (pair: within max(h_i, h_j), the
    neighbours whose slopes the reconstructed viscosity reads), whatever the list's skin."""
    rng = np.random.default_rng(5)
    n, nloc = 600, 400
    pos = np.asfortranarray(rng.random((3, n)))
    h = np.ascontiguousarray(rng.uniform(0.05, 0.2, n))
    v = rng.integers(0, 50, n).astype(np.int64)
    rad = np.ascontiguousarray(1.3 * h)                    # a list with a skin
    off, idx = T.neighbours(T.build_tree(pos, rad), pos, rad, nloc, mode="symmetric")
    got = T.rows_min_within(pos, h, v, off, idx, pair=pair)
    d = np.sqrt(((pos[:, :nloc, None] - pos[:, None, :]) ** 2).sum(axis=0))
    reach = np.maximum(h[:nloc, None], h[None, :]) if pair else h[:nloc, None] * np.ones((1, n))
    inside = d < reach
    want = np.array([min(v[i], v[inside[i]].min()) for i in range(nloc)])
    assert np.array_equal(got, want)
    if pair:   # the wider test finds smaller values somewhere (the case is not vacuous)
        assert np.any(got < T.rows_min_within(pos, h, v, off, idx))
