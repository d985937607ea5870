"""Runs under mpirun.  Until the domain decomposition lands (issue "MPI"), every rank runs the
whole computation; the results must equal a serial run exactly and only rank 0 writes."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import RUNS

pytestmark = [pytest.mark.mpi, pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")]

ARGS = ["run", str(RUNS / "hydro/soundwave_2d.toml"), "--quiet", "--set", "time.max_steps=100",
        "--set", "time.t_end=1.0", "--set", "output.times=[]"]


def launch(np_: int | None, out, tmp_path):
    env = dict(os.environ, PYTHONSAFEPATH="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "gpmtree", *ARGS, "--out", str(out)]
    if np_ is not None:
        cmd = ["mpirun", "-n", str(np_), "--oversubscribe", *cmd]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads((out / "metrics.json").read_text())


def test_mpirun_matches_serial(tmp_path):
    serial = launch(None, tmp_path / "serial", tmp_path)
    one = launch(1, tmp_path / "one", tmp_path)
    two = launch(2, tmp_path / "two", tmp_path)
    assert serial["errors"] == one["errors"] == two["errors"]
    assert serial["conservation"] == two["conservation"]
    assert two["ranks"] == 2
    assert not list((tmp_path / "two").glob("*.tmp"))


def test_failure_on_a_rank_aborts_the_job(tmp_path):
    """An exception on any rank ends the whole job with the rank and the reason, no hang."""
    env = dict(os.environ, PYTHONSAFEPATH="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    code = ("from gpmtree.parallel import get_comm\n"
            "c = get_comm()\n"
            "def f():\n"
            "    if c.rank == 1: raise RuntimeError('boom on purpose')\n"
            "    c.barrier(); return 0\n"
            "c.abort_on_error(f)\n")
    r = subprocess.run(["mpirun", "-n", "2", "--oversubscribe", sys.executable, "-c", code], capture_output=True,
                       text=True, env=env, cwd=tmp_path, timeout=120)
    assert r.returncode != 0
    assert "rank 1" in r.stderr and "boom on purpose" in r.stderr
