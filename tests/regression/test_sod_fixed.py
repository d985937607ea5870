"""Sod tube closed by boundary particles held in their initial state (problem.fixed), the set-up
of issue "Time to accuracy": an open tube [-0.56, 0.56) instead of the doubled periodic one,
conservative GPM as runs/hydro/sod_2d_conservative.toml, at 100 columns per unit length.  Against
the exact Riemann solution and the periodic tube at the same spacing."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scene
from test_sod import slab_momentum

SCENE = "hydro/sod_2d_conservative.toml"
BASE = ("output.times=[]", "output.plots=false")
OPEN = ("particles.n=[112,5]", "domain.box=[1.12,0.05]", "domain.origin=[-0.56,0]", "domain.periodic=[false,true]")


@pytest.fixture(scope="module")
def runs():
    return {"periodic": run_scene(SCENE, *BASE, "particles.n=[200,5]"),
            "fixed": run_scene(SCENE, *BASE, *OPEN, "problem.fixed=0.5"),
            "free": run_scene(SCENE, *BASE, *OPEN),
            "fast": run_scene(SCENE, *BASE, *OPEN, "problem.fixed=0.5", "time.cfl=0.3",
                              "smoothing.reevaluate=false")}


def test_boundary_particles_keep_their_initial_state(runs):
    sim, _ = runs["fixed"]
    a, b = sim.records[0], sim.records[-1]
    ia, ib = np.argsort(a.ids), np.argsort(b.ids)
    held = np.abs(a.pos[0, ia]) >= 0.5
    assert 0 < np.count_nonzero(held) < held.size
    for name in ("pos", "rho", "u", "mass", "vel"):
        x, y = getattr(a, name)[..., ia], getattr(b, name)[..., ib]
        assert np.array_equal(x[..., held], y[..., held]), name
    assert not np.any(b.vel[:, ib][:, held])
    assert np.count_nonzero(sim.p.local("fixed")) == np.count_nonzero(held)


def test_open_tube_with_boundary_particles_matches_the_periodic_tube(runs):
    e = {k: m["errors"] for k, (_, m) in runs.items()}
    # the same spacing and the same waves in |x| < 0.5: measured 8.81e-3 against 8.78e-3
    # (+0.3 %); 5 % allows for the other rebuild times of a shorter tube, not for a boundary
    # that acts (the free ends below)
    assert e["fixed"]["rho_L1"] == pytest.approx(e["periodic"]["rho_L1"], rel=5e-2)
    # without them the conservative force at the open ends is a free surface: its rarefaction
    # into vacuum reaches the measured region (measured 4.7e-2, 5.3x)
    assert e["free"]["rho_L1"] > 3.0 * e["fixed"]["rho_L1"]
    # three times the CFL number and no evaluation after an h reset: measured 8.88e-3 in a
    # third of the steps (+1.2 %)
    assert e["fast"]["rho_L1"] == pytest.approx(e["periodic"]["rho_L1"], rel=5e-2)
    assert runs["fast"][1]["steps"] < 0.4 * runs["fixed"][1]["steps"]


def test_momentum_and_energy_with_boundary_particles(runs):
    for key in ("fixed", "fast"):
        sim, m = runs[key]
        # every evolved particle is in the slab |x| < 0.5, which gains exactly (p_L - p_R) L_y t
        # from the boundary particles' pair forces (measured 5e-11): the pair forces stay
        # antisymmetric across the boundary
        got, want = slab_momentum(sim)
        assert got == pytest.approx(want, rel=1e-6)
        # total energy: the boundary does no work (it does not move); the kdk time error only
        # (measured 1.4e-6 at CFL 0.1, 2.3e-6 at 0.3)
        assert abs(m["conservation"]["energy_rel"]) < 1e-5
