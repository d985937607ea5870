"""Checkpoints and restart, in one process (issue "Run state, checkpoints and restart").

A restart from any checkpoint of a run continues it bit for bit: the final state equals the
uninterrupted run's exactly (np.array_equal, not a tolerance: the design makes every sum's
order independent of storage, see gpmtree.neighbours and gpmtree.parallel.reduce).  Damaged,
foreign or incompatible checkpoints are refused with one line and CheckpointError (exit 2).
"""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
from conftest import RUNS

from gpmtree.driver import Simulation
from gpmtree.errors import CheckpointError, InputError
from gpmtree.io.checkpoint import checkpoint_sets, part_path, read_index
from gpmtree.io.snapshot import read_snapshot
from gpmtree.problems import problem_schema
from gpmtree.scene import load_scene

# each scene: a few hundred particles, 40-200 steps with rebuilds every 16 and outputs between
CASES = {
    # gradient-form GPM order 2, fixed h, kdk, an output in the middle
    "wave": ("hydro/soundwave_2d.toml", "time.t_end=0.3", "output.times=[0.1]"),
    # conservative GPM, adaptive h (h resets at rebuilds), symmetric lists, operators exchanged
    "sod_conservative": ("hydro/sod_2d_conservative.toml", "particles.n=[100,4]", "time.t_end=0.05",
                         "output.times=[0.02]"),
    # boundary particles (the store's "fixed" field comes back), CFL 0.3, h from the lists, the
    # relative drift bound's list reference and no evaluation after h resets (sod_3d_fast's options)
    "sod_fixed": ("hydro/sod_2d_conservative.toml", "particles.n=[56,4]", "domain.box=[1.12,0.08]",
                  "domain.origin=[-0.56,0]", "domain.periodic=[false,true]", "problem.fixed=0.5", "time.cfl=0.3",
                  "smoothing.reevaluate=false", "time.t_end=0.15", "output.times=[0.05]"),
    # individual time steps: a restart inside a segment (sub-ticks, bins and the start-of-step
    # values come back), a shock into cold gas (the limiter wakes particles)
    "individual": ("hydro/sod_2d.toml", "particles.n=[100,4]", "smoothing.h=0.06", "time.cfl_mode=strict",
                   "time.stepping=individual", "problem.p_right=1e-3", "time.t_end=0.05", "output.times=[0.02]"),
    # reference SPH, 3-D random particles, variable h, summed density
    "sph": ("hydro/fig6_sph.toml", "particles.n=[10,10,10]", "time.t_end=0.05", "output.times=[]"),
    # paper's Euler integrator, steepening wave on 16 neighbours
    "euler": ("hydro/steepening.toml", "time.t_end=0.02", "output.times=[]"),
    # MHD in the balanced conservative form: b and the balance's lambda (the warm start of its
    # solve) come back from the checkpoint
    "mhd_balanced": ("mhd/vortex.toml", "particles.n=[16,16]", "smoothing.h=0.246", "scheme.form=conservative",
                     "scheme.balance=true", "time.t_end=0.15", "output.times=[0.05]"),
    # divergence cleaning (tree + discrete projection, 3-D slab): its counters come back with the
    # run state (the monitors in conservation, compared below, sum over the whole run)
    "mhd_cleaning": ("mhd/vortex.toml", "domain.dim=3", "domain.box=[1.0,1.0,0.125]",
                     "domain.periodic=[true,true,true]", "particles.n=[16,16,2]", "smoothing.h=0.18",
                     "scheme.form=conservative", "physics.cleaning=poisson", "cleaning.every=5",
                     "cleaning.discrete_iterations=4", "time.t_end=0.15", "output.times=[0.05]"),
}


def _scene(name, *extra):
    path, *ovr = CASES[name]
    return load_scene(RUNS / path, (*ovr, *extra), problem_schema=problem_schema)


def _final(sim) -> dict[str, np.ndarray]:
    p = sim.p
    o = np.argsort(p.ids[: p.nloc])
    names = ("pos", "vel", "rho", "u", "h", "ids") + tuple(k for k in ("b", "lam") if k in sim.registry)
    return {k: p.local(k)[..., o].copy() for k in names}


def _equal(a, b) -> bool:
    return all(np.array_equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Per case: the uninterrupted run and the same run writing a checkpoint every 7 steps."""
    out = {}
    for name in CASES:
        ref = Simulation(_scene(name), None, None)
        mref = ref.run(progress=False)
        d = tmp_path_factory.mktemp(name)
        ck = Simulation(_scene(name, "checkpoint.every_steps=7", "checkpoint.keep=100"), None, d)
        mck = ck.run(progress=False)
        ck.finish(mck)
        out[name] = (_final(ref), mref, d, _final(ck), mck)
    return out


@pytest.mark.parametrize("name", list(CASES))
def test_checkpoints_do_not_change_the_run(runs, name):
    ref, mref, d, withck, mck = runs[name]
    assert _equal(ref, withck)
    assert mref["steps"] == mck["steps"] and mref["errors"] == mck["errors"]
    assert len(checkpoint_sets(d)) >= 3


@pytest.mark.parametrize("name", list(CASES))
def test_restart_is_bit_identical(runs, name, tmp_path):
    ref, mref, d, _, _ = runs[name]
    sets = checkpoint_sets(d)
    for num, idx in (sets[0], sets[len(sets) // 2]):   # early (before the first rebuild) and mid-run
        run_dir = tmp_path / f"r{num}"
        shutil.copytree(d, run_dir)
        sim = Simulation.from_checkpoint(run_dir / idx.name, None, run_dir, ("checkpoint.every_steps=0",))
        assert sim.counters.steps == 7 * (num + 1)
        m = sim.run(progress=False)
        assert _equal(ref, _final(sim)), f"{name}: restart from checkpoint {num} differs"
        assert m["steps"] == mref["steps"] and m["restarts"] == 1
        assert m["errors"] == mref["errors"]
        assert m["conservation"] == mref["conservation"]
        assert m["monitors"] == mref["monitors"]   # e.g. the cleaning's counters over the whole run


def test_keep_prunes_old_sets(tmp_path):
    sim = Simulation(_scene("wave", "checkpoint.every_steps=20", "checkpoint.keep=2"), None, tmp_path)
    sim.run(progress=False)
    nums = [n for n, _ in checkpoint_sets(tmp_path)]
    assert len(nums) == 2 and nums == sorted(nums) and nums[-1] == sim.rs.ncheck - 1
    assert sorted(p.name for p in tmp_path.glob("checkpoint_*.part-*.hdf5")) == \
        sorted(part_path(i, 0).name for _, i in checkpoint_sets(tmp_path))


@pytest.fixture
def one_checkpoint(runs, tmp_path):
    _, _, d, _, _ = runs["wave"]
    shutil.copytree(d, tmp_path / "run")
    return tmp_path / "run" / checkpoint_sets(d)[1][1].name


def _refused(path, match, **kw):
    with pytest.raises(CheckpointError, match=match) as e:
        Simulation.from_checkpoint(path, None, path.parent, **kw)
    assert "\n" not in str(e.value)
    return str(e.value)


def test_truncated_part_is_refused(one_checkpoint):
    part = part_path(one_checkpoint, 0)
    data = part.read_bytes()
    part.write_bytes(data[: len(data) // 2])
    _refused(one_checkpoint, "unreadable|truncated")


def test_truncated_index_is_refused(one_checkpoint):
    data = one_checkpoint.read_bytes()
    one_checkpoint.write_bytes(data[:100])
    _refused(one_checkpoint, "not a readable HDF5")


def test_altered_dataset_is_refused(one_checkpoint):
    part = part_path(one_checkpoint, 0)
    with h5py.File(part, "r+") as f:
        ds = f["Particles/u"]
        a = ds[...]
        a[3] *= 1.0 + 1e-15   # one bit of one particle's energy
        ds[...] = a
    _refused(one_checkpoint, "checksum mismatch in 'u'")


def test_altered_run_state_is_refused(one_checkpoint):
    with h5py.File(one_checkpoint, "r+") as f:
        st = json.loads(f.attrs["run_state"])
        st["ti"] = str(int(st["ti"]) + 1)
        f.attrs["run_state"] = json.dumps(st, sort_keys=True)
    _refused(one_checkpoint, "checksum mismatch in the index")


def test_part_of_another_set_is_refused(runs, one_checkpoint):
    other = checkpoint_sets(one_checkpoint.parent)[-1][1]
    shutil.copy(part_path(other, 0), part_path(one_checkpoint, 0))
    _refused(one_checkpoint, "does not belong")


def test_other_format_version_is_refused(one_checkpoint):
    with h5py.File(one_checkpoint, "r+") as f:
        f.attrs["format_version"] = 99
    _refused(one_checkpoint, "format version 99")


def test_not_a_checkpoint_is_refused(tmp_path):
    p = tmp_path / "x.hdf5"
    with h5py.File(p, "w") as f:
        f.attrs["a"] = 1
    _refused(p, "not a gpmtree checkpoint")
    _refused(tmp_path / "missing.hdf5", "no such checkpoint")


def test_checkpoint_of_another_scene_is_refused(one_checkpoint):
    other = _scene("sod_conservative")
    _refused(one_checkpoint, "another scene", scene=other)
    same = _scene("wave")   # the same scene is accepted
    sim = Simulation.from_checkpoint(one_checkpoint, None, one_checkpoint.parent, scene=same)
    assert sim.counters.steps > 0


def test_physics_cannot_change_on_restart(one_checkpoint):
    with pytest.raises(InputError, match="physics.gamma cannot change on restart"):
        Simulation.from_checkpoint(one_checkpoint, None, one_checkpoint.parent, ("physics.gamma=1.4",))


def test_restart_may_extend_the_run(runs, one_checkpoint):
    ref, mref, _, _, _ = runs["wave"]
    run = one_checkpoint.parent
    sim = Simulation.from_checkpoint(one_checkpoint, None, run, ("time.t_end=0.4",))
    m = sim.run(progress=False)
    assert m["t_end"] == pytest.approx(0.4, abs=1e-15) and m["steps"] > mref["steps"]
    # the original end (0.3) stays an output with its number; the new end comes after it
    times = [read_snapshot(run / f"snap_00{k}.hdf5").time for k in range(4)]
    assert times == pytest.approx([0.0, 0.1, 0.3, 0.4], abs=1e-15)
    last = checkpoint_sets(run)[-1][1]   # t > 0.2
    with pytest.raises(InputError, match="before the checkpoint's time"):
        Simulation.from_checkpoint(last, None, run, ("time.t_end=0.2",))
    with pytest.raises(InputError, match="output.times = \\[0.1\\] has 0.1 after time.t_end = 0.01"):
        Simulation.from_checkpoint(one_checkpoint, None, run, ("time.t_end=0.01",))


def test_cadence_in_simulated_time_and_wall_clock(tmp_path):
    sim = Simulation(_scene("wave", "checkpoint.every_time=0.1", "checkpoint.keep=100"), None, tmp_path / "t")
    sim.run(progress=False)
    times = [read_index(p).run_state for _, p in checkpoint_sets(tmp_path / "t")]
    tl = sim.rs.timeline
    got = [tl.time(int(s["ti"])) for s in times]
    # one checkpoint at the first step at or past each multiple of 0.1 (0.3 is the end: a step
    # there too), each within one step of the multiple
    assert len(got) == 3 and all(-1e-12 <= g - 0.1 * (k + 1) < 2e-3 for k, g in enumerate(got))
    sim = Simulation(_scene("wave", "checkpoint.every_minutes=1e-5", "checkpoint.keep=1000"), None,
                     tmp_path / "w")
    sim.run(progress=False)
    assert len(checkpoint_sets(tmp_path / "w")) >= 10   # 0.6 ms of wall clock between them
