"""The command line: list, run, --set, --help, and one-line errors with exit status 2."""

from __future__ import annotations

import json
import logging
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
    # every scene validates in full (schema, counts, neighbours), not just its description
    assert not [ln for ln in lines if "(invalid" in ln], r.stdout


def test_list_marks_a_scene_that_would_not_run(tmp_path):
    good = (RUNS / "hydro/soundwave_2d.toml").read_text()
    (tmp_path / "mhd.toml").write_text(good.replace("[physics]", "[mhd]\ntensile_correction = 'borve'\n\n[physics]"))
    (tmp_path / "few.toml").write_text(good.replace("h = 0.0488496", "h = 0.01"))
    (tmp_path / "ok.toml").write_text(good)
    r = gpmtree("list", env={"GPMTREE_RUNS": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    rows = dict(ln.split(None, 1) for ln in r.stdout.strip().splitlines())
    assert rows["mhd.toml"].startswith("(invalid: ") and "no effect with physics.mhd = false" in rows["mhd.toml"]
    assert rows["few.toml"].startswith("(invalid: ") and "too few for scheme.order = 2" in rows["few.toml"]
    assert not rows["ok.toml"].startswith("(invalid")


@pytest.mark.parametrize("sub", [[], ["run"], ["list"]])
def test_help(sub):
    r = gpmtree(*sub, "--help")
    assert r.returncode == 0 and "usage:" in r.stdout
    if sub == ["run"]:
        assert all(opt in r.stdout for opt in ("--restart CHECKPOINT", "--overwrite", "--debug"))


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


# --------------------------------------------------------------------------------------------
# Errors -> one line and an exit status (in-process: the command raises what the driver would)
# --------------------------------------------------------------------------------------------


def _raising(exc: BaseException):
    def cmd(args):
        raise exc
    return cmd


@pytest.mark.parametrize(("exc", "status", "line"), [
    pytest.param(KeyboardInterrupt(), 130, "gpmtree: interrupted: Ctrl-C (SIGINT)", id="ctrl-c"),
    pytest.param("Interrupted", 143, "gpmtree: interrupted: SIGTERM: wrote out/checkpoint_0004.hdf5", id="sigterm"),
    pytest.param("InstabilityError", 3, "gpmtree: run failed: rho <= 0 at t = 0.3, step 12", id="instability"),
    pytest.param("CheckpointError", 2, "gpmtree: error: ck.hdf5: checksum of /PartType0/Density differs", id="checkpoint"),
    pytest.param(FloatingPointError("non-finite at t = 1"), 3, "gpmtree: run failed: non-finite at t = 1", id="fpe"),
    pytest.param("multiline", 2, "gpmtree: error: first second", id="one-line"),
])
def test_errors_map_to_one_line_and_status(exc, status, line, monkeypatch, capsys):
    from gpmtree import cli
    from gpmtree.errors import CheckpointError, InputError, InstabilityError, Interrupted

    made = {"Interrupted": lambda: Interrupted("SIGTERM: wrote out/checkpoint_0004.hdf5", 15),
            "InstabilityError": lambda: InstabilityError("rho <= 0 at t = 0.3, step 12"),
            "CheckpointError": lambda: CheckpointError("ck.hdf5: checksum of /PartType0/Density differs"),
            "multiline": lambda: InputError("first\nsecond")}
    exc = made[exc]() if isinstance(exc, str) else exc
    monkeypatch.setattr(cli, "cmd_list", _raising(exc))
    assert cli.main(["list"]) == status
    err = capsys.readouterr().err
    assert err.splitlines() == [line] and "Traceback" not in err


def test_only_rank_0_prints(monkeypatch, capsys):
    from gpmtree import cli
    from gpmtree.errors import InputError

    monkeypatch.setattr(cli, "cmd_list", _raising(InputError("x: bad")))
    monkeypatch.setenv("OMPI_COMM_WORLD_RANK", "1")
    assert cli.main(["list"]) == 2
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("OMPI_COMM_WORLD_RANK", "0")
    assert cli.main(["list"]) == 2
    assert capsys.readouterr().err == "gpmtree: error: x: bad\n"


def test_restart_calls_the_driver_with_the_checkpoints_folder(tmp_path, monkeypatch, capsys):
    """--restart CHECKPOINT: Simulation.from_checkpoint(path, comm=, outdir=, overrides=) with
    --out defaulting to the checkpoint's folder, whose run files are expected, not refused."""
    from types import SimpleNamespace

    from gpmtree import cli, driver
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    run = tmp_path / "run"
    run.mkdir()
    ck = run / "checkpoint_0002.hdf5"
    for name in ("snap_000.hdf5", "metrics.json", ck.name):
        (run / name).write_bytes(b"earlier part of this run")
    scene = load_scene(RUNS / "hydro/soundwave_2d.toml", problem_schema=problem_schema)
    calls = []

    class FakeSim:
        def __init__(self):
            self.scene = scene
            self.p = SimpleNamespace(nloc=512, nghost=0, ndim=2)
            self.scheme = SimpleNamespace(name="gpm", order=2)

        def run(self, progress):
            return {"errors": {}, "conservation": {}, "t_end": 2.0, "steps": 1, "wall_time_s": 0.1,
                    "particle_updates_per_s": 1.0}

        def finish(self, metrics):
            return []

    def from_checkpoint(path, comm=None, outdir=None, overrides=()):
        calls.append((path, outdir, overrides))
        return FakeSim()

    monkeypatch.setattr(driver.Simulation, "from_checkpoint", staticmethod(from_checkpoint), raising=False)
    logger = logging.getLogger("gpmtree")
    monkeypatch.setattr(logger, "handlers", [])          # main() adds a handler on capsys's stream
    assert cli.main(["run", "--restart", str(ck), "--quiet", "--set", "time.t_end=4"]) == 0, capsys.readouterr().err
    assert calls == [(ck, run, ("time.t_end=4",))]
    assert sorted(p.name for p in run.iterdir()) == sorted(["snap_000.hdf5", "metrics.json", ck.name])
    # --overwrite would delete the checkpoint being restarted from: refused, nothing removed
    assert cli.main(["run", "--restart", str(ck), "--quiet", "--overwrite"]) == 2
    assert "would delete the run being restarted" in capsys.readouterr().err
    assert (run / "snap_000.hdf5").read_bytes() == b"earlier part of this run"
