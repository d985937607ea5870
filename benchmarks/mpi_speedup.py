"""Speed-up of 2 ranks over 1 on 3-D runs (issue "MPI"): a benchmark, not a test.

    python benchmarks/mpi_speedup.py [--sizes 1e5,1e6] [--steps 32] [--out reports/mpi_speedup.json]

Runs runs/hydro/fig5_gpm.toml (3-D linear wave, GPM order 1, 32 neighbours, variable h) on an
isotropic lattice of about N particles for a fixed number of steps (two tree rebuilds at 32),
with `mpirun -n 1` and `-n 2` (gpmtree.bench.mpi_rows, also `gpmtree bench --only mpi`), and
reports the step-loop wall time, the speed-up, the halo bytes per force evaluation, the bytes
migrated per rebuild and the load imbalance (largest rank's particle count over the mean).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gpmtree.bench import lattice_for, mpi_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1e5,1e6")
    ap.add_argument("--steps", type=int, default=32)
    ap.add_argument("--out", default="reports/mpi_speedup.json")
    a = ap.parse_args()
    rows = mpi_rows(False, [lattice_for(float(x)) for x in a.sizes.split(",")], a.steps)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
