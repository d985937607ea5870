"""Guards while running, the step limit and signals (issue "Run state, checkpoints and restart").

* an unstable run stops on every rank together with exit status 3 and one line naming the
  cause, the particles (smallest IDs), the time and the step, and writes a crash dump beside
  the checkpoints, never over them;
* time.max_steps reached before t_end warns and writes a final snapshot;
* SIGTERM writes a checkpoint and exits cleanly (status 128 + 15) with its path in the log,
  and the restart from it ends bit-identical to the uninterrupted run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import final_fields

from gpmtree.io.checkpoint import checkpoint_sets, read_index
from gpmtree.io.snapshot import read_snapshot

ENV = dict(os.environ, PYTHONSAFEPATH="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMP_NUM_THREADS="1")
# Sod on 100 x 4 particles with a fixed step 20x above its CFL limit: the density goes
# negative within a few steps
UNSTABLE = ("hydro/sod_2d.toml", "--set", "particles.n=[100,4]", "--set", "smoothing.h=0.06", "--set",
            "time.dt_fixed=0.02", "--set", "output.times=[]", "--quiet")


def _gpmtree(*args, n=None, **kw):
    cmd = [sys.executable, "-m", "gpmtree", "run", *args]
    if n is not None:
        cmd = ["mpirun", "-n", str(n), "--oversubscribe", *cmd]
    return subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300, **kw)


@pytest.mark.parametrize("n", [None, 2])
def test_instability_exits_3_with_a_crash_dump(tmp_path, n):
    if n and shutil.which("mpirun") is None:
        pytest.skip("mpirun not found")
    out = tmp_path / "out"
    r = _gpmtree(*UNSTABLE, "--set", "checkpoint.every_steps=1", "--out", str(out), n=n)
    assert r.returncode == 3, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("gpmtree:")]
    assert len(lines) == 1 and "Traceback" not in r.stderr
    msg = lines[0]
    assert "went unstable at t = 0.06, step 3" in msg and "non-positive density" in msg
    assert "IDs 52, 53, 54, 57, 94, ...)" in msg   # the smallest IDs: the same on any rank count
    dumps = checkpoint_sets(out, "crash")
    assert len(dumps) == 1 and f"crash dump {dumps[0][1]}" in msg
    good = checkpoint_sets(out)               # the last good checkpoints are intact and load
    assert [k for k, _ in good] == [0, 1]
    assert read_index(good[-1][1]).run_state["counters"]["steps"] == 2


def test_max_steps_warns_and_writes_a_final_snapshot(tmp_path):
    out = tmp_path / "out"
    r = _gpmtree("hydro/soundwave_2d.toml", "--set", "time.max_steps=10", "--set", "output.times=[]",
                 "--quiet", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "time.max_steps = 10 reached" in r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["stopped"] == "max_steps" and m["steps"] == 10 and m["t_end"] < 2.0
    s = read_snapshot(out / "snap_001.hdf5")
    assert s.time == pytest.approx(m["t_end"], rel=0, abs=0)


def test_sigterm_checkpoints_and_the_restart_is_exact(tmp_path):
    # t_end 3: the step loop takes ~1.7 s on a quiet machine, so the signal 0.3 s after the first
    # snapshot arrives inside it (at t_end 0.6 the 0.34-s loop could end first and the signal
    # then met the default handler of the run's shutdown: exit -15)
    args = ("hydro/soundwave_2d.toml", "--set", "time.t_end=3.0", "--set", "output.times=[]", "--quiet")
    ref = tmp_path / "ref"
    assert _gpmtree(*args, "--out", str(ref)).returncode == 0
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "gpmtree", "run", *args, "--out", str(out)], env=ENV,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "snap_000.hdf5").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=120)[1]
    if proc.returncode == 0:
        pytest.skip("the run finished before the signal arrived")
    assert proc.returncode == 128 + signal.SIGTERM, err
    line = [ln for ln in err.splitlines() if ln.startswith("gpmtree:")]
    assert len(line) == 1 and "SIGTERM" in line[0] and "checkpoint_0000.hdf5" in line[0]
    assert "Traceback" not in err
    r = _gpmtree("--restart", str(out / "checkpoint_0000.hdf5"), "--quiet")
    assert r.returncode == 0, r.stderr
    fields = ("pos", "vel", "rho", "u", "h")
    a, b = final_fields(ref, "snap_001.hdf5", fields), final_fields(out, "snap_001.hdf5", fields)
    for k in fields:
        assert np.array_equal(a[k], b[k]), k
