"""Gravity as a physics module (gpmtree/physics/gravity.py): external potentials wired into runs.

The gravitational acceleration is exactly the formula's and is added to the scheme's; the total
momentum in a uniform field grows as M g t; the potential energy joins the total energy, which a
short run in the point mass conserves to a measured figure; snapshots carry the GADGET fields;
the scene refuses bad [gravity] input.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUNS

from gpmtree.driver import Simulation
from gpmtree.problems import problem_schema
from gpmtree.scene import SceneError, load_scene

WAVE = RUNS / "hydro" / "soundwave_2d.toml"
COLLAPSE = RUNS / "gravity" / "collapse_isothermal.toml"
#: the collapse scene at 1.5 % of its size, in the unit sphere (fixed here: the tests do not
#: follow the scene file's choices)
SMALL_COLLAPSE = ("particles.n=[9,9,9]", "problem.radius=1.0", "domain.box=[2.0,2.0,2.0]",
                  "domain.origin=[-1.0,-1.0,-1.0]", "problem.stretch=1.5", "scheme.order=1",
                  "domain.periodic=[false,false,false]")
ADIABATIC = RUNS / "gravity" / "collapse_adiabatic.toml"
SMALL_WAVE = ("particles.n=[32,4]", "smoothing.h=0.0977", "time.t_end=0.05", "output.times=[]")


def _sim(path, *overrides) -> Simulation:
    return Simulation(load_scene(path, tuple(overrides), problem_schema=problem_schema))


def test_uniform_field_exact_and_added_to_the_hydro():
    g = [0.3, -0.2]
    plain = _sim(WAVE, *SMALL_WAVE)
    sim = _sim(WAVE, *SMALL_WAVE, "physics.gravity=external", "gravity.potential=uniform", "gravity.g=[0.3,-0.2]")
    p = sim.p
    n = p.nloc
    assert np.array_equal(p.gacc, np.repeat(np.array(g)[:, None], n, axis=1))
    assert np.array_equal(p.pot, -(g[0] * p.pos[0, :n] + g[1] * p.pos[1, :n]))
    # same particles, same hydro: the difference is g, to the round-off of the sum hydro + g
    assert np.array_equal(plain.p.pos, p.pos)
    scale = np.max(np.abs(p.acc))
    assert np.max(np.abs(p.acc - plain.p.acc - p.gacc)) <= 4e-16 * scale


def test_uniform_field_momentum_grows_as_M_g_t():
    # conservative GPM: the hydro forces cancel pair by pair, so the total momentum changes by
    # M g t alone (to round-off of the sums: 1e-13 of M |g| t is 1000 ulps of the total)
    g = np.array([0.3, -0.2])
    sim = _sim(WAVE, *SMALL_WAVE, "scheme.form=conservative", "scheme.weight=gaussian_c0",
               "physics.gravity=external", "gravity.potential=uniform", "gravity.g=[0.3,-0.2]",
               "time.dt_fixed=0.005", "output.plots=false")
    c0 = sim.conserved()
    sim.run(progress=False)
    c1 = sim.conserved()
    M, t = c0["mass"], sim.t
    assert abs(t - 0.05) < 1e-12
    for d, ax in enumerate("xy"):
        dp = c1[f"momentum_{ax}"] - c0[f"momentum_{ax}"]
        assert abs(dp - M * g[d] * t) <= 1e-13 * M * np.linalg.norm(g) * t


def test_harmonic_and_point_mass_formulas():
    sim = _sim(COLLAPSE, *SMALL_COLLAPSE, "physics.gravity=external", "gravity.potential=harmonic",
               "gravity.omega=1.7", "gravity.centre=[0.1,-0.2,0.05]")
    p, n = sim.p, sim.p.nloc
    d = p.pos[:, :n] - np.array([0.1, -0.2, 0.05])[:, None]
    assert np.allclose(p.gacc, -1.7**2 * d, rtol=0, atol=1e-15)
    assert np.allclose(p.pot, 0.5 * 1.7**2 * np.sum(d * d, axis=0), rtol=0, atol=1e-15)
    sim = _sim(COLLAPSE, *SMALL_COLLAPSE, "gravity.G=2.0", "gravity.mass=1.5", "gravity.r0=0.3")
    p, n = sim.p, sim.p.nloc
    r = np.linalg.norm(p.pos[:, :n], axis=0)
    gm = 3.0
    want = gm / r**3 * np.expm1(-((r / 0.3) ** 3)) * p.pos[:, :n]   # 1 - e^-x without cancellation
    assert np.max(np.abs(p.gacc - want)) <= 1e-14 * np.max(np.abs(want))


def _energy_run(cfl: float) -> tuple[dict, dict]:
    sim = _sim(ADIABATIC, *SMALL_COLLAPSE, "problem.start=equilibrium",
               "physics.gamma=1.6666666666666667", "scheme.form=conservative", "scheme.weight=gaussian_c0",
               "gravity.r0=0.5", "problem.cs=1.2", "physics.alpha=0.1", "physics.beta=0.2",
               f"time.cfl={cfl}", "time.t_end=0.2", "output.plots=false", "output.times=[]")
    c0 = sim.conserved()
    sim.run(progress=False)
    return c0, sim.conserved()


def test_energy_with_potential_conserved_in_the_point_mass():
    # adiabatic gas in equilibrium in eq. 19's well (r0 = 0.5), conservative GPM (pairwise
    # energy exchange): the total kinetic + thermal + potential energy changes only by the kdk
    # time error.  The gas is not exactly balanced at 380 particles, so it moves (kinetic energy
    # 4e-3 of |W| by t = 0.2, potential +4.9e-3 |W|).  Measured |dE|/|W| (the scene's strict
    # CFL): 5.8e-6 at CFL 0.2, 1.5e-6 at 0.1 (second order).  Bounds: 5e-6 at 0.1 (3x), and the
    # ratio between CFL 0.2 and 0.1 above 3 (4 for a second-order error; measured 3.8): a
    # missing or wrong potential term would leave an O(1e-3 |W|) change that does not shrink.
    e = {}
    for cfl in (0.2, 0.1):
        c0, c1 = _energy_run(cfl)
        W = abs(c0["potential"])
        assert c0["energy"] == pytest.approx(c0["kinetic"] + c0["internal"] + c0["potential"], rel=1e-15)
        assert c1["kinetic"] > 1e-3 * W      # the gas moved: the check is not of a frozen state
        e[cfl] = abs(c1["energy"] - c0["energy"]) / W
    assert e[0.1] < 5e-6
    assert e[0.2] / e[0.1] > 3.0


def test_snapshot_has_gravity_fields(tmp_path):
    import h5py

    sim = Simulation(load_scene(COLLAPSE, (*SMALL_COLLAPSE, "gravity.r0=0.2", "time.t_end=0.01", "output.plots=false",
                                           "output.times=[]"), problem_schema=problem_schema), outdir=tmp_path)
    sim.run(progress=False)
    with h5py.File(tmp_path / "snap_000.hdf5") as f:
        acc = f["PartType0/Acceleration"][:]
        pot = f["PartType0/Potential"][:]
        x = f["PartType0/Coordinates"][:]
    r = np.linalg.norm(x, axis=1)
    assert acc.shape == x.shape and pot.shape == r.shape
    # gravitational part only: radial, inward, and equal to eq. 19 (G = M = 1, r0 = 0.2)
    want = np.expm1(-((r / 0.2) ** 3)) / r**3
    assert np.allclose(acc, want[:, None] * x, rtol=1e-12, atol=0)
    assert np.all(pot < 0.0)


@pytest.mark.parametrize("item,msg", [
    ("gravity.potential=kepler", "gravity.potential"),
    ("gravity.g=[1.0,2.0]", "gravity.g"),
    ("gravity.r0=0", "gravity.r0"),
    ("gravity.theta=0.5", "gravity.theta"),
])
def test_bad_gravity_input(item, msg):
    with pytest.raises(SceneError, match=msg.replace(".", r"\.")):
        load_scene(COLLAPSE, (item,), problem_schema=problem_schema)


def test_gravity_keys_refused_without_gravity():
    with pytest.raises(SceneError, match="no effect"):
        load_scene(WAVE, ("gravity.G=2.0",), problem_schema=problem_schema)


PLUMMER = RUNS / "gravity" / "plummer_forces.toml"


@pytest.mark.parametrize("extra,bound", [
    (("gravity.theta=0",), 1e-12),                               # the direct sum, other order
    (("gravity.theta=0.7",), 1e-2),                              # measured p99 2e-3 (N = 500)
    (("gravity.criterion=relative", "gravity.softening=h"), 1e-2),  # geometric at t = 0
])
def test_self_gravity_in_a_run_against_direct_summation(extra, bound):
    sim = _sim(PLUMMER, "problem.n=500", "output.plots=false", *extra)
    sim.run(progress=False)
    for e in sim.rs.output_errors:       # t = 0 and after the step
        assert e["force_err_p99"] <= bound
    c = sim.conserved()
    # the potential-energy term is 1/2 sum m Phi (each pair once): -G M^2 3 pi / (32 a) for the
    # untruncated sphere (0.2945); the truncated, softened sample is within 3 % of it
    assert c["potential"] == pytest.approx(0.5 * np.dot(sim.p.mass[: sim.p.nloc], sim.p.pot), rel=1e-12)
    assert c["potential"] == pytest.approx(-3 * np.pi / 32, rel=0.03)


def test_self_gravity_needs_an_open_3d_domain():
    from gpmtree.errors import InputError

    with pytest.raises(InputError, match="domain.dim = 3"):
        _sim(WAVE, "physics.gravity=self")


def test_combined_walk_needs_global_steps():
    from gpmtree.errors import InputError

    scene = load_scene(RUNS / "gravity" / "evrard.toml", ("gravity.walk=combined", "time.stepping=individual"),
                       problem_schema=problem_schema)
    with pytest.raises(InputError, match="gravity.walk = 'combined' needs time.stepping = 'global'"):
        Simulation(scene)
