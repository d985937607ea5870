"""MPI against serial (issues "MPI", "Run state ..."): fixed-step runs on 2 ranks equal one rank
bit for bit in every field; a single rank under mpirun is bit-identical to a plain run; an
exception on one rank aborts the job with the rank and the reason."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import CLI_ENV as ENV
from conftest import launch_scene

from gpmtree.io.snapshot import read_snapshot

pytestmark = [pytest.mark.mpi, pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")]


CASES = {
    # linear wave, 100 fixed steps
    "wave": ("hydro/soundwave_2d.toml", "time.dt_fixed=1e-3", "time.t_end=0.1", "output.times=[]"),
    # Sod tube to t = 0.1 (coarse), fixed steps
    "sod": ("hydro/sod_2d.toml", "particles.n=[200,5]", "smoothing.h=0.03", "time.dt_fixed=2e-4",
            "time.t_end=0.1", "output.times=[]"),
    # 3-D random particles with variable h (45 neighbours), 100 fixed steps
    "random3d": ("hydro/fig6_gpm.toml", "time.integrator=kdk", "time.dt_fixed=1e-3", "time.t_end=0.1",
                 "output.times=[]"),
    # conservative GPM (symmetric lists, operators exchanged with the ghosts), adaptive h
    "sod_conservative": ("hydro/sod_2d_conservative.toml", "particles.n=[200,5]", "time.dt_fixed=2e-4",
                         "time.t_end=0.1", "output.times=[]"),
    # the open tube closed by boundary particles (a migrating int field), CFL 0.3, h from the
    # lists at rebuilds, no evaluation after an h reset (the time-to-accuracy set-up)
    "sod_fixed": ("hydro/sod_2d_conservative.toml", "particles.n=[112,5]", "domain.box=[1.12,0.05]",
                  "domain.origin=[-0.56,0]", "domain.periodic=[false,true]", "problem.fixed=0.5", "time.cfl=0.3",
                  "smoothing.reevaluate=false", "time.t_end=0.1", "output.times=[]"),
    # individual time steps: bins, the limiter's ghost exchange, active rows, a shock into cold gas
    "individual": ("hydro/sod_2d.toml", "particles.n=[200,5]", "smoothing.h=0.03", "time.cfl_mode=strict",
                   "time.stepping=individual", "problem.p_right=1e-3", "time.t_end=0.05", "output.times=[]"),
    # individual time steps in the conservative form (active pair sums, operators where read)
    # on the Sedov blast into cold gas (the limiter and the neighbours' signal speed at work)
    "individual_sedov": ("hydro/sedov_2d.toml", "particles.n=[48,48]", "smoothing.h=0.0625", "problem.deposit=4",
                         "time.cfl_mode=strict", "time.stepping=individual", "time.t_end=0.02", "output.times=[]"),
    # the reconstructed viscosity (velocity gradients exchanged with the ghosts) with individual
    # steps (every particle's slopes made, active pair sums)
    "reconstruct_sedov": ("hydro/sedov_2d.toml", "particles.n=[48,48]", "smoothing.h=0.0625", "problem.deposit=4",
                          "time.cfl_mode=strict", "time.stepping=individual", "physics.viscosity_switch=reconstruct",
                          "time.t_end=0.02", "output.times=[]"),
    # individual time steps with an external potential (the active-rows gravity) and variable h
    "individual_gravity": ("gravity/collapse_isothermal.toml", "particles.n=[10,10,10]",
                           "time.cfl_mode=strict", "time.stepping=individual", "time.t_end=0.2",
                           "output.times=[]"),
    # the adiabatic collapse in the eq.-19 well (external gravity, the drag, variable h), fixed steps
    "collapse_adiabatic": ("gravity/collapse_adiabatic.toml", "particles.n=[10,10,10]", "time.dt_fixed=2e-3",
                           "time.t_end=0.04", "output.times=[]"),
    # ideal MHD, gradient form: the field in the fits, the halo and the snapshot
    "mhd_wave": ("mhd/linear_wave.toml", "time.dt_fixed=1e-3", "time.t_end=0.05", "output.times=[]"),
    # ideal MHD, conservative form on pseudo-random particles (Maxwell stress through the adjoint)
    "mhd_vortex_conservative": ("mhd/vortex.toml", "scheme.form=conservative", "time.dt_fixed=2e-3",
                                "time.t_end=0.1", "output.times=[]"),
    # balanced conservative form: the graph-Laplacian solve across ranks (reproducible dots)
    "balanced": ("mhd/vortex.toml", "scheme.form=conservative", "scheme.balance=true", "time.dt_fixed=2e-3",
                 "time.t_end=0.05", "output.times=[]"),
    # reference SPH (summed density, symmetric lists) on random particles, variable h
    "sph": ("hydro/fig6_sph.toml", "particles.n=[12,12,12]", "time.integrator=kdk", "time.dt_fixed=1e-3",
            "time.t_end=0.05", "output.times=[]"),
}


def launch(case: str, np_: int | None, out) -> dict:
    scene, *ov = CASES[case]
    return launch_scene(scene, ov + ["output.plots=false"], np_, out)


def final_snapshot(out):
    s = read_snapshot(out / "snap_001") if (out / "snap_001.0.hdf5").exists() else read_snapshot(out / "snap_001.hdf5")
    o = np.argsort(s.ids)
    return s, o


FIELDS = ("pos", "vel", "rho", "u", "h", "mass", "pressure")


@pytest.mark.parametrize("case", sorted(CASES))
def test_two_ranks_agree_with_one(case, tmp_path):
    m1 = launch(case, None, tmp_path / "serial")
    m2 = launch(case, 2, tmp_path / "two")
    assert m1["steps"] == m2["steps"] and m2["ranks"] == 2
    assert min(m2["local_particles_per_rank"]) > 0            # both ranks own particles
    assert len(list((tmp_path / "two").glob("snap_001.*.hdf5"))) == 2   # one file per rank
    a, oa = final_snapshot(tmp_path / "serial")
    b, ob = final_snapshot(tmp_path / "two")
    assert np.array_equal(a.ids[oa], b.ids[ob])
    fields = FIELDS + (("bfield",) if a.bfield is not None else ())
    assert (a.bfield is None) == (b.bfield is None)
    for f in fields:   # bit for bit: sums ordered by particle ID, reproducible reductions
        x, y = getattr(a, f)[..., oa], getattr(b, f)[..., ob]
        assert np.array_equal(x, y), (f, float(np.max(np.abs(x - y))))
    assert m1["conservation"] == m2["conservation"]
    assert m1["monitors"] == m2["monitors"] and m1["errors"] == m2["errors"]


def test_one_rank_under_mpirun_is_bit_identical(tmp_path):
    launch("wave", None, tmp_path / "plain")
    launch("wave", 1, tmp_path / "one")
    a, oa = final_snapshot(tmp_path / "plain")
    b, ob = final_snapshot(tmp_path / "one")
    for f in FIELDS:
        assert np.array_equal(getattr(a, f), getattr(b, f)), f


def test_two_rank_snapshot_loads_in_yt_as_one(tmp_path):
    yt = pytest.importorskip("yt", reason="yt is not installed (optional test dependency)")
    m = launch("wave", 2, tmp_path / "two")
    ds = yt.load(str(tmp_path / "two" / "snap_001.0.hdf5"))
    assert ds.all_data()[("PartType0", "Coordinates")].shape[0] == m["particles"]


def test_failure_on_a_rank_aborts_the_job(tmp_path):
    code = ("from gpmtree.parallel import get_comm\n"
            "c = get_comm()\n"
            "def f():\n"
            "    if c.rank == 1: raise RuntimeError('boom on purpose')\n"
            "    c.barrier(); return 0\n"
            "c.abort_on_error(f)\n")
    r = subprocess.run(["mpirun", "-n", "2", "--oversubscribe", sys.executable, "-c", code], capture_output=True,
                       text=True, env=ENV, cwd=tmp_path, timeout=120)
    assert r.returncode != 0
    assert "rank 1" in r.stderr and "boom on purpose" in r.stderr
