"""Collapse scene (runs/gravity/collapse_isothermal.toml, sec. 4.5, eq. 19, in its periodic box),
reduced: the gas set up in the exact isothermal equilibrium must be in hydrostatic balance at
t = 0, the GPM pressure force cancelling the external gravity to the fit's truncation error,
which falls as h^2 (GPM order 2 on a profile whose curvature over h is not small).

Measured (0.2 < r < 1, median over particles of |a_total| / |g|): 0.102 at 16^3 (4096
particles), 0.046 at 24^3 (13824); the median h there shrinks by 1.49, so h^2 predicts a ratio
of 2.21 (measured 2.22), h^1 1.49.  Without gravity the figure would be 1, with gravity of the
wrong sign 2, with a G wrong by 20 % about 0.2 on top.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUNS

from gpmtree.driver import Simulation
from gpmtree.problems import collapse as C
from gpmtree.problems import problem_schema
from gpmtree.scene import load_scene

SCENE = RUNS / "gravity" / "collapse_isothermal.toml"
SCENE_INDIVIDUAL = RUNS / "gravity" / "collapse_isothermal_individual.toml"


def _balance(n: int) -> tuple[float, dict, float]:
    sim = Simulation(load_scene(SCENE, (f"particles.n=[{n},{n},{n}]", "problem.start=equilibrium"),
                                problem_schema=problem_schema))
    p, k = sim.p, sim.p.nloc
    r = C.radii(sim.scene, p.pos[:, :k])
    mid = (r > 0.2) & (r < 1.0)
    err = sim.problem.errors(sim.scene, sim.state(), 0.0, sim.reducer)
    return float(np.median(p.gbalance[mid])), err, float(np.median(p.h[:k][mid]))


@pytest.fixture(scope="module")
def balances():
    return {n: _balance(n) for n in (16, 24)}


def test_equilibrium_is_balanced_at_t0(balances):
    b16, _, h16 = balances[16]
    b24, _, h24 = balances[24]
    assert b24 < 0.07                       # measured 0.046
    # second order in h: the ratio within 20 % of (h16/h24)^2 (first order would be 33 % off)
    assert b16 / b24 == pytest.approx((h16 / h24) ** 2, rel=0.2)


def test_equilibrium_start_matches_its_reference(balances):
    # the set-up is the reference at the particles; only the constant differs, by the sampled
    # mass against the box integral (the Jacobian volumes' quadrature): measured 7e-4 in 9 shells
    _, err, _ = balances[24]
    assert err["shells"] >= 8
    assert err["profile_err_max"] < 2e-3
    assert err["kinetic"] == 0.0


def test_individual_steps_agree_with_global_steps():
    """The collapse (from rest, through the drag) with individual time steps (issue 12) reaches
    the profile of the global steps' run with a fraction of the particle updates.  Measured at
    12^3 to t = 1: profile_err_max 0.1610 / 0.1611 (individual / global), rms 0.1000 / 0.1001,
    kinetic 0.01031 / 0.01033, updates 0.24 of the global run's."""
    ov = ("particles.n=[12,12,12]", "time.t_end=1.0", "output.times=[]",
          "output.plots=false")
    scenes = {"global": load_scene(SCENE, ov, problem_schema=problem_schema),
              "individual": load_scene(SCENE_INDIVIDUAL, ov, problem_schema=problem_schema)}
    # the individual-steps scene file is the global one with individual steps, nothing else
    same = load_scene(SCENE, (*ov, "time.stepping=individual"), problem_schema=problem_schema)
    a, b = scenes["individual"].to_dict(), same.to_dict()
    assert a.pop("meta")["description"] != b.pop("meta")["description"] and a == b
    out = {st: Simulation(sc).run(progress=False) for st, sc in scenes.items()}
    g, i = out["global"], out["individual"]
    for k in ("profile_err_max", "profile_err_rms", "kinetic"):
        assert i["errors"][k] == pytest.approx(g["errors"][k], rel=0.02), k
    assert i["particle_updates"] < 0.35 * g["particle_updates"]
