"""Deep halo (communicate only at rebuilds) against refreshing ghosts every step.

    mpirun -n 2 python benchmarks/deep_halo.py [--n 128,32,32] [--steps 16]

To evolve its particles for k steps without communication, a rank needs ghosts k+1 neighbour
spheres deep (each force evaluation needs correct neighbours, which themselves need correct
neighbours one step earlier), and it must evolve all but the outermost layer redundantly.
This script builds the real per-step halo (depth = reach) and the halo of depth (k+1) reach
on the fig. 5 scene, measures one force evaluation of the local particles and one ghost
refresh, and compares the time per step of the two designs:
  per-step refresh:  t_eval(N_loc) + t_refresh
  deep halo:         t_eval(N_loc) * (N_loc + N_deep_ghosts) / N_loc + t_refresh / k
(the deep halo's redundant particles cost what local particles cost per evaluation).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from gpmtree.driver import Simulation
from gpmtree.parallel import get_comm
from gpmtree.problems import problem_schema
from gpmtree.scene import load_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", default="128,32,32")
    ap.add_argument("--steps", type=int, default=16)
    a = ap.parse_args()
    comm = get_comm()
    scene = load_scene("runs/hydro/fig5_gpm.toml", [f"particles.n=[{a.n}]", "time.t_end=1", "output.times=[]"],
                       problem_schema=problem_schema)
    sim = Simulation(scene, comm)
    p, dom = sim.p, sim.domain
    reach = comm.allreduce_max(float(np.max(p.h[: p.nloc]))) * (1.0 + sim.skin)
    t0 = time.perf_counter()
    for _ in range(5):
        sim.evaluate()
    t_eval = comm.allreduce_max((time.perf_counter() - t0) / 5)
    t0 = time.perf_counter()
    for _ in range(5):
        p.refresh_ghosts()
    t_ref = comm.allreduce_max((time.perf_counter() - t0) / 5)
    ghosts = comm.allreduce_sum(float(dom.plan.nrecv))
    deep = dom.make_plan(p.pos[:, : p.nloc], (a.steps + 1) * reach)
    deep_ghosts = comm.allreduce_sum(float(deep.nrecv))
    nloc = comm.allreduce_sum(float(p.nloc))
    per_step = t_eval + t_ref
    deep_step = t_eval * (nloc + deep_ghosts) / nloc + t_ref / a.steps
    if comm.is_root:
        print(json.dumps({"ranks": comm.size, "particles": int(nloc), "reach": reach, "ghosts_per_step_halo": int(ghosts),
                          "ghosts_deep_halo": int(deep_ghosts), "t_eval_s": t_eval, "t_refresh_s": t_ref,
                          "time_per_step_refresh_s": per_step, "time_per_step_deep_halo_s": deep_step,
                          "deep_over_refresh": deep_step / per_step}, indent=2))


if __name__ == "__main__":
    main()
