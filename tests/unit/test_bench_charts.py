"""The benchmark and chart commands run and report what they promise (no timing asserted)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys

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


def test_charts_quick_runs_every_method(tmp_path):
    # the command drives every scheme through the base scenes' overrides: a scene key the
    # schema rejects for one method (e.g. a GPM order for SPH) fails it here, not in a long run
    from gpmtree.analysis.charts import METHODS, wave_methods

    env = dict(os.environ, PYTHONSAFEPATH="1")
    r = subprocess.run([sys.executable, "-m", "gpmtree", "charts", "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True, env=env, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr
    for name, methods in (("soundwave", wave_methods()), ("sod", METHODS)):
        assert (tmp_path / f"{name}.png").stat().st_size > 0
        rows = list(csv.DictReader((tmp_path / f"{name}.csv").open()))
        assert {row["method"] for row in rows} == {m[0] for m in methods}
        assert all(float(row["error"]) > 0 for row in rows)
