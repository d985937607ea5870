"""The command line: list, run, --set, --help, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import RUNS


def gpmtree(*args: str, cwd=None, env=None, check=False) -> subprocess.CompletedProcess:
    e = dict(os.environ, PYTHONSAFEPATH="1", **(env or {}))
    return subprocess.run([sys.executable, "-m", "gpmtree", *args], capture_output=True, text=True,
                          cwd=cwd, env=e, check=check, timeout=300)


def test_list_shows_scenes_with_descriptions():
    r = gpmtree("list", env={"GPMTREE_RUNS": str(RUNS)})
    assert r.returncode == 0
    lines = r.stdout.strip().splitlines()
    names = {ln.split()[0] for ln in lines}
    expected = {str(p.relative_to(RUNS)) for p in RUNS.rglob("*.toml")}
    assert names == expected
    assert all(len(ln.split(None, 1)) == 2 for ln in lines)


@pytest.mark.parametrize("sub", [[], ["run"], ["list"]])
def test_help(sub):
    r = gpmtree(*sub, "--help")
    assert r.returncode == 0 and "usage:" in r.stdout


def test_run_writes_outputs(tmp_path):
    out = tmp_path / "o"
    r = gpmtree("run", str(RUNS / "hydro/soundwave_2d.toml"), "--out", str(out), "--quiet",
                "--set", "time.t_end=0.1", "--set", "output.times=[0.05]")
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["t_end"] == pytest.approx(0.1) and m["steps"] > 0 and m["particle_updates_per_s"] > 0
    assert sorted(p.name for p in out.glob("snap_*.hdf5")) == ["snap_000.hdf5", "snap_001.hdf5", "snap_002.hdf5"]
    assert (out / "soundwave.png").stat().st_size > 0


def test_default_scene_resolves_from_any_folder(tmp_path):
    r = gpmtree("run", "--out", str(tmp_path / "d"), "--quiet", "--set", "time.t_end=0.01", "--set", "output.times=[]",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "d" / "metrics.json").exists()


def one_line_error(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    return lines[0]


def test_unknown_key_suggests(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((RUNS / "hydro/soundwave_2d.toml").read_text().replace("cfl = 0.1", "cfll = 0.1"))
    msg = one_line_error(gpmtree("run", str(bad), "--out", str(tmp_path / "o")))
    assert str(bad) in msg and "time.cfll" in msg and "did you mean 'time.cfl'" in msg


def test_bad_override_value(tmp_path):
    msg = one_line_error(gpmtree("run", "--set", "time.cfl=-1", "--out", str(tmp_path / "o")))
    assert "time.cfl" in msg and "-1" in msg


def test_bad_problem_key(tmp_path):
    msg = one_line_error(gpmtree("run", "--set", "problem.amplitud=0.1", "--out", str(tmp_path / "o")))
    assert "problem.amplitud" in msg and "amplitude" in msg


def test_missing_scene(tmp_path):
    msg = one_line_error(gpmtree("run", str(tmp_path / "nope.toml")))
    assert "nope.toml" in msg


def test_malformed_toml(tmp_path):
    bad = tmp_path / "broken.toml"
    bad.write_text("[meta\nproblem = 1\n")
    msg = one_line_error(gpmtree("run", str(bad), "--out", str(tmp_path / "o")))
    assert str(bad) in msg
