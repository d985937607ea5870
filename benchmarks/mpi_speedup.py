"""Speed-up of 2 ranks over 1 on 3-D runs (issue "MPI"): a benchmark, not a test.
(`gpmtree bench --only mpi` runs the same measurement at 1e5 and 1e6 as part of the suite.)

    python benchmarks/mpi_speedup.py [--sizes 1e5,1e6] [--steps 32] [--out reports/mpi_speedup.json]

Runs runs/hydro/fig5_gpm.toml (3-D linear wave, GPM order 1, 32 neighbours, variable h) on an
isotropic lattice of about N particles for a fixed number of steps (two tree rebuilds at 32),
once with `mpirun -n 1` and once with `-n 2`, and reports the step-loop wall time (set-up
excluded), the speed-up, the halo bytes per force evaluation, the bytes migrated per rebuild
and the load imbalance (largest rank's particle count over the mean).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

SCENE = Path(__file__).resolve().parent.parent / "runs" / "hydro" / "fig5_gpm.toml"
ENV = dict(os.environ, PYTHONSAFEPATH="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMP_NUM_THREADS="1")


def lattice_for(n: float) -> list[int]:
    nx = max(4, int(round((16 * n) ** (1 / 3))))   # box 1 x 0.25 x 0.25: nx x nx/4 x nx/4
    nx -= nx % 4
    return [nx, nx // 4, nx // 4]


def run(np_: int, lat: list[int], steps: int, out: Path) -> dict:
    sets = [f"particles.n=[{lat[0]},{lat[1]},{lat[2]}]", f"time.max_steps={steps}", "time.t_end=1.0",
            "output.times=[]", "output.plots=false", "time.integrator=kdk", "time.cfl=0.1"]
    cmd = ["mpirun", "-n", str(np_), "--oversubscribe", "--bind-to", "core", sys.executable, "-m", "gpmtree",
           "run", str(SCENE), "--quiet", "--out", str(out), *[a for s in sets for a in ("--set", s)]]
    subprocess.run(cmd, check=True, env=ENV, capture_output=True, text=True)
    return json.loads((out / "metrics.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1e5,1e6")
    ap.add_argument("--steps", type=int, default=32)
    ap.add_argument("--out", default="reports/mpi_speedup.json")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (float(x) for x in a.sizes.split(",")):
            lat = lattice_for(n)
            res = {np_: run(np_, lat, a.steps, Path(tmp) / f"n{np_}_{int(n)}") for np_ in (1, 2)}
            m1, m2 = res[1], res[2]
            counts = m2["local_particles_per_rank"]
            row = {"particles": m1["particles"], "steps": m1["steps"], "wall_1": m1["wall_time_s"],
                   "wall_2": m2["wall_time_s"], "speedup": m1["wall_time_s"] / m2["wall_time_s"],
                   "updates_per_s_1": m1["particle_updates_per_s"], "updates_per_s_2": m2["particle_updates_per_s"],
                   "halo_bytes_per_evaluation_2": m2["halo_bytes_per_refresh"],
                   "migrated_bytes_per_rebuild_2": m2["migrated_bytes"] / max(m2["rebuilds"], 1),
                   "ghosts_1": m1["ghosts"], "ghosts_2": m2["ghosts"],
                   "imbalance_2": max(counts) / (sum(counts) / len(counts)),
                   "breakdown_1": m1["wall_breakdown_s"], "breakdown_2": m2["wall_breakdown_s"]}
            rows.append(row)
            print(json.dumps(row), flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
