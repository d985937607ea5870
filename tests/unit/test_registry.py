"""The particle store's field registry and the reproducible sums (issue "Run state ...").

Adding a field is one declaration: a field declared at construction is allocated, follows
its particle through every reorder and migration, reaches the ghosts, the snapshots and the
checkpoints, and comes back on restart -- checked here with a tracer equal to a function of
the particle ID, so any mix-up of rows shows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import RUNS

from gpmtree.driver import Simulation
from gpmtree.io.checkpoint import checkpoint_sets
from gpmtree.io.snapshot import read_snapshot
from gpmtree.parallel.reduce import exact_sum
from gpmtree.particles import VECTOR, Field, Particles, Registry, core_fields
from gpmtree.problems import problem_schema
from gpmtree.scene import load_scene

TRACER = Field("tracer", 2, refresh=True, snapshot="Tracer", doc="two numbers per particle: f(ID)")


def _tag(ids):
    x = ids.astype(np.float64)
    return np.vstack([x, np.sqrt(x)])


def test_registry_flags_and_evolved_pairs():
    reg = Registry(core_fields(evolves_density=True))
    assert reg.evolved() == (("pos", "vel"), ("vel", "acc"), ("rho", "drho"), ("u", "du"))
    assert Registry(core_fields(evolves_density=False)).evolved() == (("pos", "vel"), ("vel", "acc"), ("u", "du"))
    assert reg.names(refresh=True) == ("pos", "vel", "rho", "u")
    with pytest.raises(ValueError, match="declared twice"):
        reg.declare(Field("rho", VECTOR))
    with pytest.raises(ValueError, match="only a vector"):
        reg.declare(Field("x", shifted=True))


def test_permute_and_resize_follow_the_declaration(rng):
    n = 50
    p = Particles.from_arrays(rng.random((3, n)), rng.random((3, n)), np.ones(n), np.ones(n), np.ones(n),
                              np.full(n, 0.1), registry=Registry([*core_fields(), TRACER]))
    p.tracer[...] = _tag(p.ids)
    perm = rng.permutation(n)
    p.permute_local(perm)
    assert np.array_equal(p.tracer, _tag(p.ids)) and np.array_equal(p.ids, np.arange(1, n + 1)[perm])
    p.resize_ghosts(7)
    assert p.tracer.shape == (2, n + 7) and p.acc.shape == (3, n)   # rates have no ghost entries
    assert np.array_equal(p.tracer[:, :n], _tag(p.ids[:n]))


def test_a_declared_field_travels_through_a_run(tmp_path):
    scene = load_scene(RUNS / "hydro/sod_2d_conservative.toml",
                       ("particles.n=[60,4]", "time.t_end=0.03", "output.times=[]", "time.rebuild_every=4",
                        "checkpoint.every_steps=5"), problem_schema=problem_schema)
    sim = Simulation(scene, None, tmp_path, extra_fields=(TRACER,))
    p = sim.p
    p.tracer[:, : p.nloc] = _tag(p.ids[: p.nloc])
    p.refresh_ghosts(("tracer",))
    assert np.array_equal(p.tracer, _tag(p.ids))   # ghosts: their owners' values
    sim.run(progress=False)
    p = sim.p
    assert sim.counters.rebuilds > 3
    assert np.array_equal(p.tracer[:, : p.nloc], _tag(p.ids[: p.nloc]))
    snap = read_snapshot(tmp_path / "snap_001.hdf5")
    assert np.array_equal(snap.extra["Tracer"], _tag(snap.ids))
    last = checkpoint_sets(tmp_path)[-1][1]
    sim2 = Simulation.from_checkpoint(last, None, tmp_path, extra_fields=(TRACER,))
    assert np.array_equal(sim2.p.tracer[:, : sim2.p.nloc], _tag(sim2.p.ids[: sim2.p.nloc]))


def test_exact_sum_is_correctly_rounded_and_order_free(rng):
    x = rng.standard_normal(20000) * np.exp(rng.uniform(-30, 10, 20000))
    s = exact_sum(None, x)
    assert s == pytest.approx(math.fsum(x), rel=1e-15)
    for _ in range(3):
        assert exact_sum(None, x[rng.permutation(x.size)]) == s
    assert exact_sum(None, np.zeros(3)) == 0.0 and exact_sum(None, np.zeros(0)) == 0.0
    assert math.isnan(exact_sum(None, np.array([1.0, np.nan])))
    # cancellation that a float sum gets wrong
    y = np.array([1e16, 1.0, -1e16, 1.0])
    assert exact_sum(None, y) == 2.0 and float(np.sum(y)) != 2.0


def test_fortran_chunks_equal_the_numpy_reference(rng):
    """The Fortran chunk sums (fortran/reduce.f90) are the numpy reference's integers exactly:
    values across the exponent range, subnormal scalings, exact ties at every level (round half
    to even) and the extreme exponents of the column factor."""
    from gpmtree.parallel import reduce as R

    n = 3000
    scales = np.array([[1e-300], [1.0], [1e300], [1e-310], [1.0]])
    x = rng.standard_normal((5, n)) * scales
    x[:, : n // 3] *= 1e-17
    # ties: k + 1/2 at the first level's grid (2**-32 of 2**e), then at the second's
    x[4, : n // 2] = (rng.integers(-2**30, 2**30, n // 2) + 0.5) * 2.0**-32
    x[4, n // 2:] = (rng.integers(-2**30, 2**30, n - n // 2) * 2.0**32 + 0.5) * 2.0**-64
    x[4, 0] = 0.75  # the column's e = 0, so the grids above are the chunks' own
    e = np.array([np.frexp(np.max(np.abs(r)))[1] for r in x], dtype=np.int64)
    assert e[4] == 0
    assert np.array_equal(R._chunks(x, e), R._chunks_numpy(x, e))


def test_exact_grouped_sums_match_fsum_per_group(rng):
    from gpmtree.parallel.reduce import exact_grouped_sums

    x = rng.standard_normal(5000) * np.exp(rng.uniform(-20, 5, 5000))
    g = rng.integers(0, 7, 5000)
    got = exact_grouped_sums(None, g, x, 7)
    for k in range(7):
        assert got[k] == pytest.approx(math.fsum(x[g == k]), rel=1e-15, abs=1e-300)
    p = rng.permutation(x.size)
    assert np.array_equal(exact_grouped_sums(None, g[p], x[p], 7), got)
