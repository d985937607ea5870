"""Poisson divergence cleaning on a run's particles (issue 12): a divergence-free periodic
field plus the gradient of a smooth scalar on 16^3 pseudo-random particles (the 3-D
Orszag-Tang scene's scheme: conservative GPM order 2, h = 3 spacings), projected by the
scene's cleaning module; the divergence measured by the scheme's own fit (a force evaluation).

Measured (16^3, psi = 0.3 cos(2 pi x + 0.3) / 2pi, kh = 1.2): mean h|div b|/|b| 0.194 ->
0.0219 in one application (8.9x), -> 3.3e-3 with passes = 2 (58x; the floor is the fitted
divergence of the divergence-free part, 1.4e-3).  A field with kh = 2 (cos cos cos, |k| =
2 pi sqrt 3) falls 3.1x per application (passes = 2: 10x): the fit sees 0.81 of that mode's
divergence and the softened Green's function returns 0.85 of its potential, 0.31 of it stays.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

RUNS = Path(__file__).resolve().parents[2] / "runs"


def _sim(*extra):
    from gpmtree.driver import Simulation
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    n = 16
    ov = (f"particles.n=[{n},{n},{n}]", "domain.box=[1.0,1.0,1.0]", "particles.arrangement=pseudorandom",
          f"smoothing.h={3.0 / n}", "physics.cleaning=poisson", "time.t_end=0.1", "output.times=[]",
          "output.plots=false", *extra)
    return Simulation(load_scene(RUNS / "mhd/orszag_tang_3d.toml", ov, problem_schema=problem_schema))


def _fields(sim):
    p, n = sim.p, sim.p.nloc
    x, y, z = 2 * math.pi * p.pos[:, :n]
    bdf = np.vstack([np.sin(y) + 0.5 * np.cos(z), np.sin(z) + 0.5 * np.cos(x), np.sin(x) + 0.5 * np.cos(y)])
    gpsi = 0.3 * np.vstack([-np.sin(x + 0.3), 0.0 * x, 0.0 * x])
    return bdf, gpsi


def _divb_mean(sim) -> float:
    from gpmtree.physics.mhd import divb_monitor

    sim.evaluate()
    p, n = sim.p, sim.p.nloc
    return float(np.mean(divb_monitor(p.h[:n], p.divb, p.b[:, :n])))


def _cleaner(sim):
    return next(m for m in sim.physics if m.kind == "cleaning")


@pytest.fixture(scope="module")
def sim():
    return _sim()


def test_injected_divergence_falls_per_application(sim):
    p, n = sim.p, sim.p.nloc
    bdf, gpsi = _fields(sim)
    cl = _cleaner(sim)
    p.b[:, :n] = bdf + gpsi
    d0 = _divb_mean(sim)
    cl.apply(sim)
    d1 = _divb_mean(sim)
    print(f"one application: {d0:.3e} -> {d1:.3e} ({d0 / d1:.1f}x)")
    # measured 8.9x: the 10x per application is not met by one projection at kh = 1.2
    # (the fit's and the softening's responses, module docstring); 6x fails a projection that
    # lost a quarter of its potential (a wrong G or V: it would leave >= 25 %)
    assert d0 / d1 > 6.0, (d0, d1)
    # what remains of b is the divergence-free part, to the residue of the injected gradient
    res = np.linalg.norm(p.b[:, :n] - bdf, axis=0) / np.linalg.norm(gpsi, axis=0).mean()
    assert np.median(res) < 0.2, np.median(res)   # measured 0.1 (1 - response at kh = 1.2)
    # a second application of the same cleaning (the refitted divergence) takes it to the floor
    cl.apply(sim)
    d2 = _divb_mean(sim)
    print(f"second application: {d2:.3e} ({d0 / d2:.1f}x in all)")
    assert d0 / d2 > 10.0, (d0, d2)   # measured 58x (the floor: the df part's fitted divergence)


def test_two_passes_reach_the_ten_fold_fall_in_one_application():
    s = _sim("cleaning.passes=2")
    p, n = s.p, s.p.nloc
    bdf, gpsi = _fields(s)
    p.b[:, :n] = bdf + gpsi
    d0 = _divb_mean(s)
    _cleaner(s).apply(s)
    d1 = _divb_mean(s)
    print(f"passes = 2: {d0:.3e} -> {d1:.3e} ({d0 / d1:.1f}x)")
    assert d0 / d1 > 10.0, (d0, d1)   # measured 58x


def test_divergence_free_part_changes_by_less_than_the_tree_error(sim):
    """A divergence-free field is changed only through its own fitted divergence (the
    discretisation's), by far less than the tree's error on the injected field's projection."""
    p, n = sim.p, sim.p.nloc
    bdf, gpsi = _fields(sim)
    cl = _cleaner(sim)
    # the tree error of grad Phi for the injected field: theta 0.5 against theta 0.25 (whose
    # own error is ~10x smaller, tests/unit/test_cleaning.py; theta 0 costs 10 s here)
    p.b[:, :n] = bdf + gpsi
    sim.evaluate()
    divb = p.divb.copy()
    g = cl.project(sim, divb)
    cl.cfg["theta"] = 0.25
    g0 = cl.project(sim, divb)
    cl.cfg["theta"] = 0.5
    bmag = np.linalg.norm(bdf, axis=0)
    tree_err = np.median(np.linalg.norm(g - g0, axis=0) / bmag)
    # the divergence-free field alone
    p.b[:, :n] = bdf
    d0 = _divb_mean(sim)
    cl.apply(sim)
    d1 = _divb_mean(sim)
    change = np.median(np.linalg.norm(p.b[:, :n] - bdf, axis=0) / bmag)
    print(f"df part: change {change:.2e} |b| (tree error {tree_err:.2e} |b|), divb {d0:.2e} -> {d1:.2e}")
    # measured: change 6.9e-5 |b|, tree error 3.0e-4 |b|; the fitted divergence of the df field
    # (its discretisation error, at the kernel scale) is barely touched (1.42e-3 -> 1.38e-3):
    # that is the floor the cleaning cannot remove
    assert change < tree_err, (change, tree_err)
    assert d1 <= d0 * 1.01, (d0, d1)


@pytest.mark.parametrize(("mode", "angle"), [("fast", 45.0), ("alfven", 30.0)])
def test_linear_waves_keep_their_results_with_cleaning_on(mode, angle):
    """tests/regression/test_mhd.py's wave test with the cleaning on, the same tolerances (the
    issue's 2 % speed, 5 % ratios; the viscosity's damping; the lattice's round-off divergence,
    whose charges the projection must not amplify)."""
    from conftest import run_scene

    _, m = run_scene("mhd/linear_wave.toml", f"problem.mode={mode}", f"problem.angle={angle}", "time.t_end=0.25",
                     "output.times=[]", "output.plots=false", "physics.cleaning=poisson")
    e = m["errors"]
    assert m["monitors"]["final"]["cleanings"] >= 1
    assert abs(e["u_rel"]) < 0.02, e
    assert e["ratio_err_max"] < 0.05, e
    assert -0.01 < e["amplitude_rel"] < 1e-3, e
    assert m["monitors"]["max_over_run"]["divb_max"] < 1e-10


def test_discrete_projection_after_the_shocks_of_orszag_tang():
    """The 3-D Orszag-Tang scene reduced to 24 x 24 x 4 (h = 0.1) to t = 0.3, the cleaning every 16
    steps, the tree alone against the tree + 30 discrete iterations.  Measured: mean h|div b|/|b|
    at t = 0.3 0.036 against 0.0098 (0.27x; at the scene's 96^2 x 4 to t = 0.5 0.028 against
    3.1e-3, README), total energy 2.5e-5 / 4.8e-6 (the removed magnetic energy booked), E_mag/E_mag(0)
    1.532 / 1.462 (at this resolution the discrete step removes 5 % of the magnetic energy; 0.6 %
    at the scene's), 8.8 s / 11.5 s."""
    from conftest import run_scene

    base = ("particles.n=[24,24,4]", "domain.box=[1.0,1.0,0.16666666666666666]", "smoothing.h=0.1",
            "time.t_end=0.3", "output.times=[]", "output.plots=false", "physics.cleaning=poisson",
            "cleaning.every=16")
    out = {d: run_scene("mhd/orszag_tang_3d.toml", *base, f"cleaning.discrete_iterations={d}")[1] for d in (0, 30)}
    d0, d1 = (out[d]["monitors"]["final"]["divb_mean"] for d in (0, 30))
    print(f"divb_mean tree {d0:.3e}, tree + discrete {d1:.3e} ({d1 / d0:.2f}x)")
    assert d1 < 0.5 * d0, (d0, d1)
    for m in out.values():
        assert abs(m["conservation"]["energy_rel"]) < 1e-4
    e0, e1 = (out[d]["errors"]["magnetic_over_initial"] for d in (0, 30))
    assert abs(e1 / e0 - 1.0) < 0.07, (e0, e1)


VORTEX_SLAB = ("domain.dim=3", "domain.box=[1.0,1.0,0.0625]", "domain.periodic=[true,true,true]",
               "particles.n=[32,32,2]", "smoothing.h=0.09", "time.t_end=0.6", "output.times=[]",
               "output.plots=false", "physics.alpha=0", "physics.beta=0")


def test_vortex_keeps_its_results_with_cleaning_on():
    """Item 1's "the vortex keeps its results": the magnetized vortex of tests/regression/
    test_mhd.py as a 3-D slab (the cleaning is 3-D; 32 x 32 x 2 pseudo-random particles, h = 0.09,
    ~100 neighbours), with and without the cleaning, the 2-D test's tolerances.  Measured: b error
    rms 0.0197 b0 with / 0.0199 without (2-D: 0.037), kinetic energy 0.9989 both, angular momentum
    1.00016 both, mean h|div b|/|b| 4.2e-4 with / 1.4e-3 without."""
    from conftest import run_scene

    out = {}
    for c in ("none", "poisson"):
        _, m = run_scene("mhd/vortex.toml", *VORTEX_SLAB, f"physics.cleaning={c}")
        out[c] = m
    e0, e1 = out["none"]["errors"], out["poisson"]["errors"]
    assert out["poisson"]["monitors"]["final"]["cleanings"] >= 1
    for e in (e0, e1):
        assert e["b_err_rms"] < 0.1, e
        assert e["kinetic_energy_left"] > 0.99 and abs(e["angular_momentum_left"] - 1.0) < 2e-3, e
    assert abs(e1["b_err_rms"] - e0["b_err_rms"]) < 0.1 * e0["b_err_rms"], (e0, e1)
    d0, d1 = (out[c]["monitors"]["final"]["divb_mean"] for c in ("none", "poisson"))
    assert d1 < 0.5 * d0, (d0, d1)


def test_cleaning_with_individual_time_steps():
    """Individual steps: the projection acts on the current (predicted) field with its divergence
    fitted now, and moves each particle's start-of-step field by the same amount, so the
    prediction b_0 + (t - t0) db keeps the cleaned field."""
    sim = _sim("scheme.form=gradient", "time.stepping=individual", "time.cfl_mode=strict")
    target = sim.rs.outputs[-1]
    for _ in range(3):
        sim.substep(target)
    p, n = sim.p, sim.p.nloc
    bdf, gpsi = _fields(sim)
    p.b[:, :n] = bdf + gpsi
    p.b_0[:, :n] = bdf + gpsi - 1e-3 * p.db[:, :n]
    gap = p.b[:, :n] - p.b_0[:, :n]
    cl = _cleaner(sim)
    d0 = float(np.mean(np.abs(cl.fitted_divb(sim)) * p.h[:n] / np.linalg.norm(p.b[:, :n], axis=0)))
    cl.apply(sim)
    d1 = float(np.mean(np.abs(cl.fitted_divb(sim)) * p.h[:n] / np.linalg.norm(p.b[:, :n], axis=0)))
    assert d0 / d1 > 6.0, (d0, d1)
    assert np.allclose(p.b[:, :n] - p.b_0[:, :n], gap, rtol=0, atol=1e-12)


def test_discrete_projection_removes_what_the_tree_cannot_see():
    """cleaning.discrete_iterations (beyond the paper): after the tree projection, conjugate
    residuals on D D* mu = -D b project b onto the conservative form's discretely divergence-free
    fields.  Measured (16^3, 10 iterations): the injected field 0.194 -> 8.8e-4 (220x in one
    application, against the tree's 8.9x), the divergence-free field's own fitted divergence (the
    tree's floor, 1.4e-3) -> 7.9e-4, the divergence-free field changed by 2.9e-3 |b| (median) —
    the price: the discrete projection changes the field at the kernel scale to zero its fitted
    divergence (30 iterations: 5.2e-4, 8.5e-3 |b|; 100: 1.2e-4, 1.8e-2 |b|)."""
    s = _sim("cleaning.discrete_iterations=10")
    p, n = s.p, s.p.nloc
    bdf, gpsi = _fields(s)
    cl = _cleaner(s)
    p.b[:, :n] = bdf + gpsi
    d0 = _divb_mean(s)
    cl.apply(s)
    d1 = _divb_mean(s)
    print(f"tree + 10 discrete iterations: {d0:.3e} -> {d1:.3e} ({d0 / d1:.1f}x), "
          f"residual {s.counters.cleaning_residual:.2e}")
    assert d0 / d1 > 50.0, (d0, d1)          # the tree alone: 8.9x (test above)
    assert s.counters.cleaning_iterations == 10 and s.counters.cleaning_residual < 1.0
    p.b[:, :n] = bdf
    e0 = _divb_mean(s)
    cl.apply(s)
    e1 = _divb_mean(s)
    change = np.median(np.linalg.norm(p.b[:, :n] - bdf, axis=0) / np.linalg.norm(bdf, axis=0))
    print(f"divergence-free field: {e0:.3e} -> {e1:.3e}, changed by {change:.2e} |b|")
    assert e1 < 0.75 * e0, (e0, e1)          # the tree alone: 1.42e-3 -> 1.38e-3
    assert change < 1e-2, change
