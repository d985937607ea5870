"""Neighbour lists reused between rebuilds are exact: a run that rebuilds only when the skin's
validity check demands it equals one that rebuilds every step, to round-off (the particle
order, hence the summation order, differs)."""

from __future__ import annotations

import numpy as np
from conftest import run_scene

from gpmtree.driver import gather_state

COARSE = ("particles.n=[200,5]", "smoothing.h=0.03", "output.times=[]", "time.t_end=0.1", "output.plots=false")


def test_skin_reuse_matches_rebuild_every_step():
    s1, m1 = run_scene("hydro/sod_2d.toml", *COARSE, "time.rebuild_every=1")
    s2, m2 = run_scene("hydro/sod_2d.toml", *COARSE, "time.rebuild_every=100000")
    assert m1["steps"] == m2["steps"]
    assert m1["rebuilds"] == m1["steps"]           # the initial build, then before every later step
    # the shock moves particles by more than the skin: the validity check must have fired,
    # and the lists must have been reused in between
    assert 1 < m2["rebuilds"] < m2["steps"] / 2
    a, b = gather_state(s1.comm, s1.records[-1]), gather_state(s2.comm, s2.records[-1])
    for x, y in ((a.pos, b.pos), (a.vel, b.vel), (a.rho, b.rho), (a.u, b.u)):
        assert np.max(np.abs(x - y)) <= 1e-9 * max(np.max(np.abs(x)), 1.0)
