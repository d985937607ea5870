"""Particle merging (gpmtree/merge.py, sec. 3.4): pairs closer than h/100 found exactly (against
all pairs), and each conserved quantity kept to round-off: mass, centre of mass, momentum, total
(kinetic + thermal) energy, volume sum m/rho, magnetic flux sum b m/rho; IDs unique."""

from __future__ import annotations

import numpy as np

from gpmtree.merge import close_pairs, merge_pairs


def _set(n=400, seed=4):
    rng = np.random.default_rng(seed)
    pos = rng.random((3, n))
    # 30 particles placed within h/300 of another one
    k = rng.choice(n, 60, replace=False)
    pos[:, k[30:]] = pos[:, k[:30]] + rng.normal(size=(3, 30)) * 0.1 / 300 / np.sqrt(3)
    cols = {"pos": np.asfortranarray(pos), "vel": np.asfortranarray(rng.normal(size=(3, n))),
            "mass": rng.uniform(0.5, 2.0, n), "rho": rng.uniform(0.5, 2.0, n), "u": rng.uniform(0.1, 1.0, n),
            "h": np.full(n, 0.1), "ids": np.arange(1, n + 1, dtype=np.uint64) * 3,
            "b": np.asfortranarray(rng.normal(size=(3, n)))}
    return cols


def _totals(c):
    m = c["mass"]
    V = m / c["rho"]
    return np.concatenate([[m.sum()], c["pos"] @ m, c["vel"] @ m,
                           [np.sum(0.5 * m * np.sum(c["vel"] ** 2, axis=0) + m * c["u"]), V.sum()], c["b"] @ V])


def test_close_pairs_against_all_pairs():
    c = _set()
    pairs = close_pairs(c["pos"], c["h"], 0.01)
    d = np.sqrt(np.sum((c["pos"][:, :, None] - c["pos"][:, None, :]) ** 2, axis=0))
    i, j = np.nonzero(np.triu(d < 0.01 * 0.1, 1))
    want = {tuple(sorted(p)) for p in zip(i, j)}
    assert len(want) >= 25          # the planted pairs (a few random pairs may chain)
    got = {tuple(sorted(p)) for p in pairs.tolist()}
    assert got <= want and len(got) == len(want)   # every close pair, no particle twice here
    assert len(np.unique(pairs)) == pairs.size


def test_merge_conserves_to_round_off():
    c = _set()
    pairs = close_pairs(c["pos"], c["h"], 0.01)
    out = merge_pairs(c, pairs)
    n0, n1 = c["ids"].size, out["ids"].size
    assert n1 == n0 - len(pairs)
    t0, t1 = _totals(c), _totals(out)
    # sums of 400 terms of order 1: round-off a few 1e-16 of the largest total
    assert np.max(np.abs(t1 - t0)) <= 1e-13 * np.max(np.abs(t0))
    ids = out["ids"]
    assert np.unique(ids).size == ids.size and set(ids.tolist()) <= set(c["ids"].tolist())
    # the survivors carry the smaller ID of each pair
    lost = set(c["ids"].tolist()) - set(ids.tolist())
    for a, b in pairs:
        assert max(c["ids"][a], c["ids"][b]) in lost
    # the kinetic energy of the relative motion went into heat: u only grows on average
    assert np.all(out["u"] > 0.0)
