"""The benchmark and chart commands run and report what they promise (no timing asserted)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from gpmtree.analysis.charts import fastest


def test_fastest_picks_the_cheapest_method_at_the_common_level():
    rows = [
        {"method": "a", "wall_s": 1.0, "error": 1e-1}, {"method": "a", "wall_s": 10.0, "error": 1e-2},
        {"method": "b", "wall_s": 0.5, "error": 1e-1}, {"method": "b", "wall_s": 2.0, "error": 2e-2},
        {"method": "c", "wall_s": 0.1, "error": 5.0}, {"method": "c", "wall_s": 1.0, "error": 4.0},  # never gets there
    ]
    target, who = fastest(rows)
    assert target == 2e-2 and who == "b"


def test_bench_quick_tree_and_dgemm(tmp_path):
    env = dict(os.environ, PYTHONSAFEPATH="1")
    r = subprocess.run([sys.executable, "-m", "gpmtree", "bench", "--quick", "--only", "dgemm,tree", "--out",
                        str(tmp_path)], capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads((tmp_path / "bench.json").read_text())
    assert res["dgemm_flops_per_core"] > 1e8
    assert set(res["tree"]["growth_exponent"]) == {"build", "search"}
    assert [row["particles"] for row in res["tree"]["rows"]] == [10000, 100000]


def run_charts(tmp_path, only: str) -> subprocess.CompletedProcess:
    """`gpmtree charts --quick --only ONLY` into tmp_path (the installed package); must succeed."""
    env = dict(os.environ, PYTHONSAFEPATH="1")
    r = subprocess.run([sys.executable, "-m", "gpmtree", "charts", "--quick", "--only", only, "--out", str(tmp_path)],
                       capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    return r


def test_charts_quick_runs_every_method(tmp_path):
    """The quick ladders (wave 16 and 32 particles per wavelength, Sod 100 and 200 across the
    tube): every method is there, its error falls as the resolution rises, its steps follow
    its CFL number and its wall time grows with the work; the named winner is the one the
    table implies.  Errors and steps are deterministic; wall times only where the work differs eightfold (Euler against kdk)."""
    # the command drives every scheme through the base scenes' overrides: a scene key the
    # schema rejects for one method (e.g. a GPM order for SPH) fails it here, not in a long run
    r = run_charts(tmp_path, "soundwave,sod")
    check_charts(tmp_path, r.stdout + r.stderr)


def test_charts_quick_vortex(tmp_path):
    """The vortex ladder (the MHD wave's quick ladder takes two minutes: SPMHD's steps shrink on
    the pseudo-random particles, so it is left to benchmarks/figures.py): every MHD method, two
    rungs, the field error falling with resolution for GPM (measured 0.19 -> 0.12)."""
    from gpmtree.analysis.charts import MHD_METHODS

    r = run_charts(tmp_path, "vortex")
    assert (tmp_path / "vortex.png").stat().st_size > 10_000
    rows = list(csv.DictReader((tmp_path / "vortex.csv").open()))
    assert {row["method"] for row in rows} == {m[0] for m in MHD_METHODS}
    for label, *_ in MHD_METHODS:
        lad = sorted((row for row in rows if row["method"] == label), key=lambda row: float(row["particles"]))
        assert len(lad) == 2
        if label.startswith("GPM"):
            assert float(lad[1]["error"]) < float(lad[0]["error"]), label
    assert "vortex: fastest to the common error level:" in r.stdout


def test_charts_quick_sod_3d(tmp_path):
    """The 3-D Sod ladder's quick rung (spacing 0.007, 5 across, under mpirun -n 2 where it
    exists): the rung's tube holds the measured region and its boundary layer, the error is
    the scene's own figure (bounded by the peer's coarsest point, 8.74e-3: measured 7.5e-3),
    and the chart carries the peer's points."""
    from gpmtree.analysis.charts import sod3d_overrides, sod3d_peers

    ov = sod3d_overrides(0.0025, 14)       # the scene's own rung: the overrides reproduce it
    assert ov == ["particles.n=[424,14,14]", "domain.box=[1.06,0.035,0.035]", "domain.origin=[-0.53,0,0]"]
    run_charts(tmp_path, "sod_3d")
    assert (tmp_path / "sod_3d.png").stat().st_size > 10_000
    rows = list(csv.DictReader((tmp_path / "sod_3d.csv").open()))
    assert len(rows) == 1
    row = rows[0]
    planes = -0.588 + (np.arange(168) + 0.5) * 0.007           # the rung's lattice planes along x
    assert int(row["particles"]) == 168 * 25
    assert int(row["measured"]) == np.count_nonzero(np.abs(planes) < 0.5) * 25
    assert 0.0 < float(row["error"]) < 8.74e-3 and float(row["error_volume"]) > 0.0
    peers = sod3d_peers()
    assert len(peers) == 6 and all("measured elsewhere" in p["method"] for p in peers)
    assert min(p["error"] for p in peers) == 3.28e-3


def test_charts_quick_soundwave_3d(tmp_path):
    """The 3-D wave ladder's quick rungs (16 and 32 per wavelength, 2 x 2 across): every method,
    order 3 at CFL 0.05 within the target's 1e-4 at 32 per wavelength (measured -1.2e-5 on
    12 x 12), order 1 an order of magnitude off (-1.2e-2), and the peers' six points."""
    from gpmtree.analysis.charts import WAVE3D_METHODS, wave3d_peers

    run_charts(tmp_path, "soundwave_3d")
    assert (tmp_path / "soundwave_3d.png").stat().st_size > 10_000
    rows = list(csv.DictReader((tmp_path / "soundwave_3d.csv").open()))
    assert {row["method"] for row in rows} == {m[0] for m in WAVE3D_METHODS} and len(rows) == 6
    at32 = {row["method"]: float(row["error"]) for row in rows if int(row["per_wavelength"]) == 32}
    assert at32["GPM-3, kdk CFL 0.05"] < 1e-4
    assert at32["GPM-1, kdk CFL 0.2"] > 10 * at32["GPM-3, kdk CFL 0.05"]
    assert len(wave3d_peers()) == 6


def check_charts(out, log: str) -> None:
    """The assertions of test_charts_quick_runs_every_method on a folder written by
    `gpmtree charts --quick` and its log."""
    from gpmtree.analysis.charts import METHODS, wave_methods

    tmp_path = out
    for name, methods in (("soundwave", wave_methods()), ("sod", METHODS)):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000          # a drawn chart, not an empty one
        rows = list(csv.DictReader((tmp_path / f"{name}.csv").open()))
        for row in rows:
            for key in ("particles", "wall_s", "error", "steps"):
                row[key] = float(row[key])
        assert {row["method"] for row in rows} == {m[0] for m in methods}
        assert all(row["error"] > 0 and row["wall_s"] > 0 for row in rows)
        by = {m[0]: sorted((row for row in rows if row["method"] == m[0]), key=lambda row: row["particles"])
              for m in methods}
        cfl = {m[0]: m[5] for m in methods}
        for label, ladder in by.items():
            if "Euler" not in label or name == "soundwave":                # Euler: one Sod rung (quick)
                assert len(ladder) == 2, label
            for lo, hi in zip(ladder, ladder[1:]):
                # more particles, smaller steps: more steps (deterministic; the wall times are
                # not compared: on a shared machine the small rung's 1.5 s can outlast the next)
                assert hi["steps"] > lo["steps"], label
                if name == "sod":
                    # a captured contact converges at least as h^(1/2) (test_sod requires h^0.25
                    # of the gradient form; measured h^0.7-1.1 on this ladder)
                    assert lo["error"] / hi["error"] > 2**0.25, (label, lo["error"], hi["error"])
                elif not label.startswith("SPH"):
                    # GPM on the jittered lattice: second order (measured ratio 3.9-4.0 per
                    # halving); at least first order required.  SPH is left out: its error here
                    # is the E0 noise of the disorder, 30-37 amplitudes at both rungs, which does
                    # not fall with h at a fixed h / spacing (sec. 2.1)
                    assert lo["error"] / hi["error"] > 2.0, (label, lo["error"], hi["error"])
        # Euler's CFL is 1/8 of kdk's: eight times the steps of the same method at the same
        # rung (to the O(A) variation of the signal speed), and more wall time
        for euler in (m[0] for m in methods if m[4] == "euler"):
            kdk = euler.replace("Euler", "kdk")
            for e_row, k_row in zip(by[euler], by[kdk]):
                assert e_row["particles"] == k_row["particles"]
                assert e_row["steps"] / k_row["steps"] == pytest.approx(cfl[kdk] / cfl[euler], rel=2e-2)
                assert e_row["wall_s"] > k_row["wall_s"]
        # the winner named in the log is the one the table gives
        target, who = fastest(rows)
        assert who in by
        assert f"{name}: fastest to the common error level: {who}" in log
