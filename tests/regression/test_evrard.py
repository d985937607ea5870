"""Evrard collapse (runs/gravity/evrard.toml), reduced to 527 particles and t = 1 (through the
infall into the bounce): self-gravity drives the collapse, and the total energy with the
potential term 1/2 sum m Phi is conserved (conservative GPM, kdk).

Measured (the scene's reconstructed viscosity, session 11): E changes by 1.5e-4 of |E| (max over
the run 2.1e-4); the thermal energy grows 16x (0.05 -> 0.82) as the gas falls in (9x with the
paper's viscosity); W(0) = -0.652 against the exact -2/3 of the unsoftened profile (2.2 %:
softening eps = 0.02 and 527 particles).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scene


REDUCED = ("particles.n=[10,10,10]", "time.t_end=1.0", "output.times=[0.5]", "output.plots=false",
           "time.cfl_mode=loose")


@pytest.fixture(scope="module")
def evrard():
    # the loose CFL (103 steps; the scene's strict one takes thousands at this size, the centre's
    # nearest distances being short): its step only fails late, when the spread of the nearest
    # distances reaches their mean (the scene's comment)
    return run_scene("gravity/evrard.toml", *REDUCED)


@pytest.fixture(scope="module")
def evrard_paper_viscosity():
    """The scene with the paper's viscosity instead of its reconstructed one."""
    return run_scene("gravity/evrard.toml", *REDUCED, "physics.viscosity_switch=none")


def test_evrard_collapses(evrard):
    _, m = evrard
    e0, e1 = m["errors_at_outputs"][0], m["errors_at_outputs"][-1]
    assert e1["t"] == pytest.approx(1.0)
    assert e0["potential"] == pytest.approx(-2.0 / 3.0, rel=0.05)
    assert e1["thermal"] > 5.0 * e0["thermal"]          # measured 16x: the infall heats the gas
    assert e1["potential"] < 1.4 * e0["potential"]      # measured 2.37x deeper


def test_evrard_energy_conserved(evrard):
    _, m = evrard
    c = m["conservation"]
    # bound 1e-3 (5x the measured 2.1e-4; the target is 1 % to t = 3); a missing or
    # mis-scaled potential term would show the whole change of W (0.44 |E|)
    assert abs(c["energy_rel"]) < 1e-3
    assert c["energy_rel_max"] < 1e-3


def test_evrard_against_the_1d_reference(evrard):
    """The run's errors carry the comparison with the stored 1-D reference
    (gpmtree/analysis/evrard_1d.py).  Measured at 527 particles: energy_vs_ref_max 0.023 at t = 0
    (W(0) sampling), 0.055 at t = 0.5 (K 0.104 against 0.128; with the paper's viscosity 0.115,
    K 0.057).  Bounds 0.05 and 0.2; a reference read at the wrong time (t = 1 for 0.5) gives 2.8."""
    _, m = evrard
    e0, e1 = m["errors_at_outputs"][0], m["errors_at_outputs"][1]
    assert e1["t"] == pytest.approx(0.5)
    assert e0["kinetic_ref"] == 0.0 and e0["potential_ref"] == pytest.approx(-2.0 / 3.0, abs=1e-5)
    assert e0["energy_vs_ref_max"] < 0.05
    assert e1["energy_vs_ref_max"] < 0.2
    assert e1["kinetic_ref"] == pytest.approx(0.1284, abs=1e-3)      # the stored curve at t = 0.5


def test_reconstructed_viscosity_lets_the_gas_fall_in(evrard, evrard_paper_viscosity):
    """The paper's q damps the smooth (homologous) infall; the reconstructed one sees no
    approach in a linear flow.  Measured at 527 particles, t = 0.5: kinetic_vs_ref -0.039 with
    the scene's reconstructed viscosity against -0.115 with the paper's (K 0.104 / 0.057, the
    reference 0.128); energy_vs_ref_max 0.055 / 0.115."""
    rec = evrard[1]["errors_at_outputs"][1]
    paper = evrard_paper_viscosity[1]["errors_at_outputs"][1]
    assert rec["t"] == paper["t"] == pytest.approx(0.5)
    assert abs(rec["kinetic_vs_ref"]) < 0.5 * abs(paper["kinetic_vs_ref"])
    assert rec["energy_vs_ref_max"] < 0.1


def test_combined_walk_gives_the_same_bits(evrard):
    """gravity.walk = "combined" (sec. 3.4: the neighbour lists from the gravity walk of each
    rebuild, whose gravity the evaluation there reuses): the run is the separate search's bit
    for bit, every field and every figure."""
    sim, m = run_scene("gravity/evrard.toml", *REDUCED, "gravity.walk=combined")
    ref_sim, ref = evrard
    walker = next(g for g in sim.physics if g.kind == "gravity")
    assert walker.combined_walks == sim.counters.rebuilds > 10     # every rebuild's lists so made
    assert m["steps"] == ref["steps"] and m["conservation"] == ref["conservation"]
    assert m["errors"] == ref["errors"]
    n = sim.p.nloc
    for f in ("pos", "vel", "u", "rho", "h", "gacc", "pot"):
        assert np.array_equal(getattr(sim.p, f)[..., :n], getattr(ref_sim.p, f)[..., :n]), f
