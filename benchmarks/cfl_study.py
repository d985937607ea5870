"""Largest stable CFL fraction of each integrator on the linear sound wave (issue item 4).

    python benchmarks/cfl_study.py [--periods 100] [--out reports/cfl_study.json]

Runs the default 2-D wave (runs/hydro/soundwave_2d.toml: 64 x 8, GPM order 2, h = 0.0488)
without artificial viscosity (alpha = beta = 0, so the only amplitude change is the scheme's
own) for --periods wave periods at a ladder of CFL fractions, for kdk, rk2 and Euler, and
records the amplitude drift against the analytic wave (which keeps its amplitude).  A run is
stable when it finishes with |drift| < 1 %.  Section 5 of the paper found Euler needs 0.0125
(0.025 grew by a few percent over ~100 periods).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gpmtree.driver import run_scene

SCENE = Path(__file__).resolve().parent.parent / "runs" / "hydro" / "soundwave_2d.toml"
LADDER = {"kdk": [0.1, 0.2, 0.3, 0.4, 0.6, 0.8], "rk2": [0.2, 0.4, 0.6], "euler": [0.0125, 0.025]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--periods", type=float, default=100.0)
    ap.add_argument("--out", default="reports/cfl_study.json")
    ap.add_argument("--only", default="kdk,rk2,euler")
    a = ap.parse_args()
    rows = []
    for integ in a.only.split(","):
        for cfl in LADDER[integ]:
            t0 = time.perf_counter()
            ov = [f"time.integrator={integ}", f"time.cfl={cfl}", f"time.t_end={a.periods}", "output.times=[]",
                  "physics.alpha=0", "physics.beta=0", "output.plots=false"]
            try:
                _, m = run_scene(SCENE, ov)
                row = {"integrator": integ, "cfl": cfl, "amplitude_rel": m["errors"]["amplitude_rel"],
                       "phase_speed_rel": m["errors"]["phase_speed_rel"], "steps": m["steps"],
                       "energy_rel": m["conservation"]["energy_rel"], "finished": True}
            except FloatingPointError as e:
                row = {"integrator": integ, "cfl": cfl, "finished": False, "reason": str(e)}
            row["stable"] = bool(row["finished"] and abs(row["amplitude_rel"]) < 0.01)
            row["wall_s"] = time.perf_counter() - t0
            rows.append(row)
            print(json.dumps(row), flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps({"periods": a.periods, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
