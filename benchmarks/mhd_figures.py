"""MHD figures of Maron & Howes (2003) and the stability plot (issue "MHD"), into a report folder.

    python benchmarks/mhd_figures.py [--out reports/mhd] [--only fig7,fig10,stability,...] [--quick]

* fig7: the polar plot of the measured slow / Alfven / fast phase speeds at 0, 15, ..., 90 degrees
  (runs/mhd/linear_wave.toml, 32 x 5 x 5 lattice, kdk at CFL 0.1, three box crossings of each wave
  or t = 1 for the zero-speed modes), with the eigenvector errors; --set-like variants:
  fig7_64 (64 x 10 x 10, h halved), fig7_random (pseudo-random lattice, one crossing), fig7_euler (the paper's
  Euler at CFL 0.0125, at 45 degrees, one crossing), fig7_random_damped (pseudo-random, all
  angles, scheme.fit_damping = 2, one crossing), fig7_damped (the lattice with it, 45 degrees);
* fig10: the vortex to t = 10 (runs/mhd/vortex.toml) for GPM and the reference SPMHD, with the
  paper's alpha = 0.05 and without viscosity;
* stability: a uniform field at rest on pseudo-random particles (runs/mhd/uniform_field.toml),
  beta = 10, 1, 0.1, GPM gradient, conservative and balanced conservative forms, SPMHD without
  and with the Borve term,
  to t = --stability-t sound crossings of the box (default 100, the issue's; --quick: t = 2):
  |b - b0|/b0 and E_kin/E_th against time; stability_random: the same on uniformly random
  particles (the scene's strict CFL on each particle's volume side, time.cfl_length = "volume":
  the nearest separation of a random set, or of particles an unstable method pairs, would
  shrink every step).
* diffusion: the decaying shear wave of v (runs/mhd/diffusion.toml, ten e-folds) on the lattice
  and on pseudo-random particles at 32 x 8, 64 x 16 and 128 x 16 (h = 3.2 spacings, k h = 0.63,
  0.31, 0.16), with the default dissipation.residual_rate = 1, the paper's Laplacian alone
  (residual_rate = 0, capped at 20 000 steps: its growing noise shrinks the step), and b at
  128 x 16; diffusion_cfl 0.5.
Each writes a PNG and a JSON of the measured figures.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpmtree.analysis import mhd_waves as mw  # noqa: E402
from gpmtree.driver import run_scene  # noqa: E402

RUNS = Path(__file__).resolve().parent.parent / "runs"
ANGLES = (0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0)
MODES = ("slow", "alfven", "fast")


def _wave(mode: str, angle: float, extra: list[str], crossings: float = 3.0) -> dict:
    u = mw.phase_speed(mode, 1.0, 2.0, angle)
    t_end = crossings / u if u > 1e-6 else 1.0
    ov = [f"problem.mode={mode}", f"problem.angle={angle}", f"time.t_end={t_end:.6g}", "output.times=[]",
          "output.plots=false", *extra]
    t0 = time.perf_counter()
    _, m = run_scene(RUNS / "mhd/linear_wave.toml", ov)
    e = m["errors"]
    return {"mode": mode, "angle": angle, "u_theory": e["u_theory"], "u": e["u"], "u_rel": e["u_rel"],
            "ratio_err_max": e["ratio_err_max"], "amplitude_rel": e["amplitude_rel"], "t_end": t_end,
            "steps": m["steps"], "wall_s": time.perf_counter() - t0}


def fig7(out: Path, quick: bool, name: str = "fig7", extra: tuple[str, ...] = (), angles=ANGLES,
         crossings: float = 3.0) -> dict:
    rows = []
    for mode in MODES:
        for a in (angles if not quick else (0.0, 45.0, 90.0)):
            r = _wave(mode, a, list(extra), 0.5 if quick else crossings)
            rows.append(r)
            print(f"  {name} {mode:6s} {a:4.0f} deg: u {r['u']:.4f} (theory {r['u_theory']:.4f}, "
                  f"{r['u_rel']:+.2e}), ratios {r['ratio_err_max']:.2e}, {r['wall_s']:.0f} s", flush=True)
    fig = plt.figure(figsize=(5.5, 5.5))
    ax = fig.add_subplot(111)
    th = np.radians(np.linspace(0.0, 90.0, 200))
    for mode, c in zip(MODES, ("C0", "C1", "C2")):
        us = np.array([mw.phase_speed(mode, 1.0, 2.0, float(np.degrees(t))) for t in th])
        ax.plot(us * np.sin(th), us * np.cos(th), "-", color=c, label=f"{mode} (theory)")
        rs = [r for r in rows if r["mode"] == mode]
        tt = np.radians([r["angle"] for r in rs])
        uu = np.array([r["u"] for r in rs])
        ax.plot(uu * np.sin(tt), uu * np.cos(tt), "s", mfc="none", color=c)
    ax.set_aspect("equal")
    ax.set_xlabel("u sin(theta)  (across b)")
    ax.set_ylabel("u cos(theta)  (along b)")
    worst = max(abs(r["u_rel"]) for r in rows if r["u_theory"] > 0)
    ax.set_title(f"{name}: phase speeds, c_s = 1, v_A = 2; worst |u_rel| {worst:.2e}", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / f"{name}.png", dpi=120)
    plt.close(fig)
    res = {"rows": rows, "worst_u_rel": worst, "worst_ratio_err": max(r["ratio_err_max"] for r in rows)}
    (out / f"{name}.json").write_text(json.dumps(res, indent=2))
    return res


def fig10(out: Path, quick: bool) -> dict:
    res = {}
    for label, ov in (("GPM order 2", []), ("GPM order 2, no viscosity", ["physics.alpha=0", "physics.beta=0"]),
                      ("GPM order 2, Balsara switch", ["physics.viscosity_switch=balsara"]),
                      ("SPMHD", ["scheme.name=sph", "scheme.order=1", "smoothing.mode=neighbours",
                                 "smoothing.neighbours=48"])):
        t_end = 1.0 if quick else 10.0
        _, m = run_scene(RUNS / "mhd/vortex.toml", [f"time.t_end={t_end}", "output.times=[]", *ov],
                         outdir=out / f"fig10_{label.replace(' ', '_').replace(',', '')}")
        res[label] = {k: m["errors"][k] for k in ("b_err_rms", "b_err_max", "kinetic_energy_left",
                                                  "angular_momentum_left")}
        res[label]["wall_s"] = m["wall_time_s"]
        print(f"  fig10 {label}: {res[label]}", flush=True)
    (out / "fig10.json").write_text(json.dumps(res, indent=2))
    return res


STABILITY_T = [100.0]
RESUME = [False]
PLOT_ONLY = [False]
#: a run whose step collapses (particles pairing: SPMHD's tensile instability) stops here, at the
#: t it reached (recorded as t_reached, stopped = "max_steps"); a stable run needs 36 000-52 000
MAX_STEPS = 200_000


def stability(out: Path, quick: bool, name: str = "stability", extra: tuple[str, ...] = (),
              particles: str = "pseudo-random") -> dict:
    methods = (("GPM gradient", []), ("GPM conservative", ["scheme.form=conservative"]),
               ("GPM balanced", ["scheme.form=conservative", "scheme.balance=true"]),
               ("SPMHD", ["scheme.name=sph", "scheme.order=1"]),
               ("SPMHD + Borve", ["scheme.name=sph", "scheme.order=1", "mhd.tensile_correction=borve"]))
    t_end = 2.0 if quick else STABILITY_T[0]
    times = [t for t in (0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0) if t < t_end]
    methods = tuple((label, [*extra, *ov]) for label, ov in methods)
    path = out / f"{name}.json"
    res: dict = json.loads(path.read_text()) if RESUME[0] and path.exists() else {}
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), sharex=True)
    for j, beta in enumerate((10.0, 1.0, 0.1)):
        for im, (label, ov) in enumerate(methods):
            key = f"{label}, beta {beta:g}"
            if key not in res and PLOT_ONLY[0]:
                continue
            if key not in res:
                try:
                    sim, m = run_scene(RUNS / "mhd/uniform_field.toml",
                                       [f"problem.beta={beta}", f"time.t_end={t_end}", f"time.max_steps={MAX_STEPS}",
                                        f"output.times=[{','.join(map(str, times))}]", "output.plots=false", *ov])
                except Exception as e:   # an unstable run stops with InstabilityError: record it
                    res[key] = {"failed": str(e)}
                    print(f"  stability {key}: failed ({e})", flush=True)
                    path.write_text(json.dumps(res, indent=2))
                    continue
                errs = m["errors_at_outputs"]
                res[key] = {"t": [r["t"] for r in errs], "db_rms": [r["db_rms"] for r in errs],
                            "ekin_over_eth": [r["ekin_over_eth"] for r in errs], "wall_s": m["wall_time_s"],
                            "steps": m["steps"], "t_reached": sim.t, "stopped": sim.rs.stopped}
            elif "failed" in res[key]:   # marked where it stopped
                axes[0, j].axvline(float(res[key]["failed"].split("t = ")[1].split(",")[0]), color=f"C{im}",
                                   ls="--", lw=1.0, label=f"{label}: unstable here")
                continue
            ts = res[key]["t"]
            axes[0, j].semilogy(ts, np.maximum(res[key]["db_rms"], 1e-17), "o-", color=f"C{im}", label=label)
            axes[1, j].semilogy(ts, np.maximum(res[key]["ekin_over_eth"], 1e-34), "o-", color=f"C{im}", label=label)
            print(f"  stability {key}: final db_rms {res[key]['db_rms'][-1]:.3e}, "
                  f"E_kin/E_th {res[key]['ekin_over_eth'][-1]:.3e}", flush=True)
            path.write_text(json.dumps(res, indent=2))   # kept if the session stops
        axes[0, j].set_title(f"beta = {beta:g}", fontsize=9)
        axes[1, j].set_xlabel("t (sound crossings of the box)")
        for ax in axes[:, j]:
            ax.set_xscale("log")
    axes[0, 0].set_ylabel("|b - b0| / b0 (rms)")
    axes[1, 0].set_ylabel("E_kin / E_th")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"uniform field at rest, 24^2 {particles} particles (exact: 0; GPM gradient "
                 "form: exactly 0, drawn at 1e-17)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / f"{name}.png", dpi=120)
    plt.close(fig)
    (out / f"{name}.json").write_text(json.dumps(res, indent=2))
    return res


def diffusion(out: Path, quick: bool) -> dict:
    ladder = {32: ["particles.n=[32,8]"],
              64: ["particles.n=[64,16]", "smoothing.h=0.05"],
              128: ["particles.n=[128,16]", "domain.box=[1.0,0.125]", "smoothing.h=0.025"]}
    cases = [(f"{arr} {n}", arr, n, []) for arr in ("lattice", "pseudorandom") for n in (32, 64, 128)
             if not quick or n < 128]
    cases += [(f"{arr} {n}, residual_rate 0", arr, n, ["dissipation.residual_rate=0", "time.max_steps=20000"])
              for arr in ("lattice", "pseudorandom") for n in ((32, 64) if not quick else (32,))]
    if not quick:
        cases += [("lattice 128, field b", "lattice", 128, ["problem.field=b"])]
    res: dict = {}
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, arr, n, ov in cases:
        sim, m = run_scene(RUNS / "mhd/diffusion.toml",
                           [f"particles.arrangement={arr}", "dissipation.diffusion_cfl=0.5", "output.plots=false",
                            *ladder[n], *ov])
        errs = m["errors_at_outputs"]
        res[label] = {"efolds": [r["efolds"] for r in errs], "decay_rel": [r["decay_rel"] for r in errs],
                      "steps": m["steps"], "wall_s": m["wall_time_s"], "t_reached": sim.t}
        ax.semilogy(res[label]["efolds"], np.maximum(np.abs(res[label]["decay_rel"]), 1e-6),
                    "o-" if not ov else "x--", label=label)
        print(f"  diffusion {label}: decay_rel at {res[label]['efolds'][-1]:.2f} e-folds "
              f"{res[label]['decay_rel'][-1]:+.4f}, {m['steps']} steps, {m['wall_time_s']:.0f} s", flush=True)
        (out / "diffusion.json").write_text(json.dumps(res, indent=2))
    ax.axhline(0.02, color="k", lw=0.8, ls=":")
    ax.set_xlabel("e-folds D k^2 t")
    ax.set_ylabel("|amplitude / exp(-D k^2 t) - 1|")
    ax.legend(fontsize=7)
    ax.set_title("decaying shear wave, GPM order 2 explicit viscosity (target: 2 % at 10 e-folds)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out / "diffusion.png", dpi=120)
    plt.close(fig)
    return res


FIGURES = {
    "fig7": lambda out, q: fig7(out, q),
    "fig7_64": lambda out, q: fig7(out, q, "fig7_64", ("particles.n=[64,10,10]", "smoothing.h=0.0254"),
                                   angles=(45.0,)),
    "fig7_random": lambda out, q: fig7(out, q, "fig7_random", ("particles.arrangement=pseudorandom",),
                                       angles=(45.0,), crossings=1.0),
    # one crossing: the linear operator keeps growing modes of rate ~0.4 with the damping (README)
    "fig7_random_damped": lambda out, q: fig7(out, q, "fig7_random_damped",
                                              ("particles.arrangement=pseudorandom", "scheme.fit_damping=2"),
                                              crossings=1.0),
    "fig7_damped": lambda out, q: fig7(out, q, "fig7_damped", ("scheme.fit_damping=2",), angles=(45.0,)),
    "fig7_euler": lambda out, q: fig7(out, q, "fig7_euler", ("time.integrator=euler", "time.cfl=0.0125"),
                                      angles=(45.0,), crossings=1.0),
    "fig10": fig10,
    "stability": stability,
    "diffusion": diffusion,
    "stability_random": lambda out, q: stability(out, q, "stability_random", ("particles.arrangement=random",),
                                                 "uniformly random"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="reports/mhd")
    ap.add_argument("--only", default=",".join(FIGURES))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--stability-t", type=float, default=100.0)
    ap.add_argument("--resume", action="store_true", help="stability: keep the runs already in the JSON")
    ap.add_argument("--plot-only", action="store_true", help="stability: draw the JSON's runs, run none")
    args = ap.parse_args()
    STABILITY_T[0] = args.stability_t
    RESUME[0] = args.resume or args.plot_only
    PLOT_ONLY[0] = args.plot_only
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in args.only.split(","):
        print(f"{name}:", flush=True)
        FIGURES[name](out, args.quick)


if __name__ == "__main__":
    main()
