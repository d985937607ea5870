"""The balanced conservative form (scheme.balance) against the plain one and the gradient form,
scene by scene: accuracy, wall time, and the solve's iterations (issue "MHD", item 1: "test it
on fig. 6, on Sod, and on the MHD scenes; report what it costs").

    python benchmarks/balance_scenes.py [--out reports/balance] [--only fig6,sod_2d,brio_wu_2d,orszag_tang_2d]

Each case runs in one process (one core), its errors from the scene's own problem module (exact
or stored reference answers); the JSON holds every figure and the table is printed.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gpmtree.driver import run_scene

RUNS = Path(__file__).resolve().parent.parent / "runs"

#: scene file, overrides of every variant, the errors reported
SCENES = {
    "fig6": ("hydro/fig6_gpm.toml", ["output.times=[]"], ("v_L1", "scatter_redundant", "rho_L1")),
    "sod_2d": ("hydro/sod_2d_conservative.toml", ["particles.n=[400,10]", "output.times=[]"],
               ("rho_L1", "p_L1", "v_L1", "rho_L1_volume")),
    "brio_wu_2d": ("mhd/brio_wu_2d.toml", ["particles.n=[400,10]", "smoothing.h=0.02", "output.times=[]"],
                   ("rho_L1", "by_L1", "vx_L1", "plateau_rel_max")),
    "orszag_tang_2d": ("mhd/orszag_tang_2d.toml", ["particles.n=[64,64]", "smoothing.h=0.046875", "output.times=[]"],
                       ("total_rel", "kinetic_over_initial", "magnetic_over_initial", "density_symmetry")),
}
FORMS = {"gradient": ["scheme.form=gradient", "scheme.balance=false"],
         "conservative": ["scheme.form=conservative", "scheme.balance=false"],
         "balanced": ["scheme.form=conservative", "scheme.balance=true"]}
#: the forms each scene is run in (the shock scenes' gradient form is unstable: README "MHD")
RUN_FORMS = {"fig6": ("gradient", "conservative", "balanced"), "sod_2d": ("conservative", "balanced"),
             "brio_wu_2d": ("conservative", "balanced"), "orszag_tang_2d": ("conservative", "balanced")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="reports/balance")
    ap.add_argument("--only", default=",".join(SCENES))
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "balance_scenes.json"
    res: dict = json.loads(path.read_text()) if path.exists() else {}
    for name in args.only.split(","):
        scene, ov, keys = SCENES[name]
        for form in RUN_FORMS[name]:
            t0 = time.perf_counter()
            try:
                _, m = run_scene(RUNS / scene, [*ov, *FORMS[form], "output.plots=false"])
            except Exception as e:   # an unstable run stops with InstabilityError: record it
                res[f"{name} {form}"] = {"failed": str(e), "wall_s": time.perf_counter() - t0}
                print(f"{name:16s} {form:13s} failed: {e}", flush=True)
                path.write_text(json.dumps(res, indent=2))
                continue
            e = m["errors"]
            row = {"errors": {k: e[k] for k in keys if k in e}, "steps": m["steps"],
                   "wall_s": m["wall_time_s"], "balance": m.get("balance", {})}
            res[f"{name} {form}"] = row
            its = row["balance"].get("iterations_mean")
            print(f"{name:16s} {form:13s} {m['steps']:6d} steps {m['wall_time_s']:8.1f} s "
                  + " ".join(f"{k} {v:.3e}" for k, v in row["errors"].items())
                  + (f"  CG {its:.1f} it/solve" if its is not None else ""), flush=True)
            path.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
