"""A snapshot written by a real run opens in yt and pynbody (optional test dependencies)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scene

from gpmtree.io.snapshot import read_snapshot


@pytest.fixture(scope="module")
def snap(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    sim, _ = run_scene("hydro/soundwave_fig2.toml", "time.t_end=0.01", "output.times=[]",
                       "time.integrator=kdk", "time.cfl=0.1", out=out)
    return sim, out / "snap_001.hdf5"


def test_snapshot_matches_state(snap):
    sim, path = snap
    s = read_snapshot(path)
    n = sim.p.nloc
    assert s.dim == 3 and s.pos.shape == (3, n)
    assert np.array_equal(s.ids, sim.p.ids[:n])
    assert np.allclose(s.pos, sim.p.pos[:, :n]) and np.allclose(s.rho, sim.p.rho[:n])
    assert "soundwave" in s.scene_toml and s.code_version


def test_yt_opens_it(snap):
    yt = pytest.importorskip("yt", reason="yt is not installed (optional test dependency)")
    sim, path = snap
    ds = yt.load(str(path))
    ad = ds.all_data()
    assert ad[("PartType0", "Coordinates")].shape == (sim.p.nloc, 3)


def test_pynbody_opens_it(snap):
    pynbody = pytest.importorskip("pynbody", reason="pynbody is not installed (optional test dependency)")
    sim, path = snap
    f = pynbody.load(str(path))
    assert len(f.gas) == sim.p.nloc
    assert np.allclose(np.sort(f.gas["pos"][:, 0]), np.sort(sim.p.pos[0, : sim.p.nloc]))
