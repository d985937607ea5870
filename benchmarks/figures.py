"""Regenerate the paper's hydro figures (Maron & Howes 2003 figs. 2-6, 11) into a report folder.

    python benchmarks/figures.py [--out reports/figures] [--only fig3,fig5] [--quick]

Each figure runs the scene files of runs/hydro/ (with overrides only where a sweep needs them),
writes its PNG and a CSV/JSON of the measured figures next to it.  --quick shortens every run
(smoke test, not the paper's figures).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from gpmtree.driver import run_scene  # noqa: E402
from gpmtree.problems import soundwave, steepening  # noqa: E402

RUNS = Path(__file__).resolve().parent.parent / "runs" / "hydro"


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _single(out: Path, name: str, scene: str, overrides: list[str]) -> dict:
    t0 = time.perf_counter()
    _, m = run_scene(RUNS / scene, overrides, outdir=out / name)
    src = next((out / name).glob("*.png"))
    shutil.copy(src, out / f"{name}.png")
    m["figure_wall_s"] = time.perf_counter() - t0
    (out / f"{name}.json").write_text(json.dumps(m, indent=2, default=float))
    return m


def fig2(out: Path, quick: bool) -> dict:
    ov = ["time.t_end=1.0", "output.times=[0.5]"] if quick else []
    return _single(out, "fig2_soundwave", "soundwave_fig2.toml", ov)


def fig4(out: Path, quick: bool) -> dict:
    ov = ["time.integrator=kdk", "time.cfl=0.1"] if quick else []
    return _single(out, "fig4_steepening", "steepening.toml", ov)


def fig11(out: Path, quick: bool) -> dict:
    ov = ["particles.n=[400,10]", "smoothing.h=0.015", "output.times=[]"] if quick else []
    return _single(out, "fig11_sod_2d", "sod_2d.toml", ov)


def fig3(out: Path, quick: bool) -> dict:
    """Phase speed against particles per wavelength: omega from the unwrapped phase history."""
    spacing = 1.0 / 64.0
    ppws = [4, 8, 16, 32, 64] if quick else [4, 6, 8, 12, 16, 24, 32, 48, 64]
    rows = []
    for ppw in ppws:
        length = ppw * spacing
        t_end = 2.0 * length
        times = ",".join(f"{t_end * i / 16:.10g}" for i in range(1, 16))
        sim, m = run_scene(RUNS / "dispersion.toml",
                           [f"domain.box=[{length},0.125,0.015625]", f"particles.n=[{ppw},8,1]",
                            f"time.t_end={t_end}", f"output.times=[{times}]"])
        k = 2.0 * np.pi / length
        ts = np.array([r.t for r in sim.records])
        phases = np.unwrap([soundwave.fit_sinusoid(r.pos[0], r.vel[0], k)[1] for r in sim.records])
        omega = np.polyfit(ts, phases, 1)[0]
        rows.append({"particles_per_wavelength": ppw, "k": k, "omega_over_k": omega / k,
                     "phase_speed_rel": omega / k - 1.0, "amplitude_rel": m["errors"]["amplitude_rel"],
                     "mean_neighbours": m["mean_neighbours"], "fit_fallbacks": m["fit_fallbacks"]})
    _write_csv(out / "fig3_dispersion.csv", rows)
    fig, ax = plt.subplots(figsize=(6, 4))
    kk = np.array([r["k"] for r in rows])
    ax.plot(kk, [r["omega_over_k"] for r in rows], "s-", mfc="none", label="GPM order 2, 16 neighbours")
    ax.axhline(1.0, color="k", lw=1, label="analytic c_s")
    for r in rows:
        ax.annotate(str(r["particles_per_wavelength"]), (r["k"], r["omega_over_k"]), fontsize=7,
                    textcoords="offset points", xytext=(3, 4))
    ax.set_xscale("log")
    ax.set_xlabel("k (labels: particles per wavelength)")
    ax.set_ylabel("omega / k")
    ax.set_title("Dispersion of linear sound waves (Maron & Howes 2003 fig. 3)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig3_dispersion.png", dpi=120)
    plt.close(fig)
    return {"rows": rows}


def _pair(out: Path, name: str, gpm_scene: str, sph_scene: str, quick: bool, module) -> dict:
    ov = ["time.t_end=0.2", "output.times=[]"] if quick else []
    res = {}
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for scheme, scene, style in (("sph", sph_scene, dict(marker=".", ms=1, ls="none", color="C1", alpha=0.3)),
                                 ("gpm", gpm_scene, dict(marker="s", ms=3, ls="none", mfc="none", color="C0"))):
        sim, m = run_scene(RUNS / scene, ov)
        final = sim.records[-1]
        res[scheme] = {"errors": m["errors"], "particles": m["particles"], "wall_time_s": m["wall_time_s"],
                       "particle_updates_per_s": m["particle_updates_per_s"], "conservation": m["conservation"]}
        ax.plot(final.pos[0], final.vel[0] / sim.scene["problem"]["cs"], label=f"{scheme.upper()} all {final.pos.shape[1]}",
                **style)
        if scheme == "sph":
            nb = 100
            b = np.clip((final.pos[0] * nb).astype(int), 0, nb - 1)
            cnt = np.bincount(b, minlength=nb)
            mean = np.bincount(b, weights=final.vel[0], minlength=nb) / np.maximum(cnt, 1)
            full = cnt > 0
            ax.plot(((np.arange(nb) + 0.5) / nb)[full], mean[full], "o", ms=3, color="C3", label="SPH bin averages (dx = 0.01)")
        scene_obj = sim.scene
    xs = np.linspace(0, 1, 500)
    ref = module.reference(scene_obj, np.vstack([xs, np.zeros_like(xs), np.zeros_like(xs)]), final.t)
    ax.plot(xs, ref["vx"], "k-", lw=1.2, label="analytic")
    ax.set_xlabel("x")
    ax.set_ylabel("v_x / c_s")
    sg, ss = res["gpm"]["errors"]["scatter_redundant"], res["sph"]["errors"]["scatter_redundant"]
    ax.set_title(f"{name}, t = {final.t:.3g}: redundant-direction scatter GPM {sg:.2e}, SPH {ss:.2e} "
                 "(units of the amplitude)", fontsize=8)
    ax.legend(fontsize=7, markerscale=2)
    fig.tight_layout()
    fig.savefig(out / f"{name}.png", dpi=120)
    plt.close(fig)
    (out / f"{name}.json").write_text(json.dumps(res, indent=2, default=float))
    return res


def fig5(out: Path, quick: bool) -> dict:
    return _pair(out, "fig5_gpm_vs_sph_linear", "fig5_gpm.toml", "fig5_sph.toml", quick, soundwave)


def fig6(out: Path, quick: bool) -> dict:
    return _pair(out, "fig6_gpm_vs_sph_nonlinear", "fig6_gpm.toml", "fig6_sph.toml", quick, steepening)


FIGURES = {"fig2": fig2, "fig3": fig3, "fig4": fig4, "fig5": fig5, "fig6": fig6, "fig11": fig11}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="reports/figures")
    ap.add_argument("--only", default=",".join(FIGURES))
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in a.only.split(","):
        t0 = time.perf_counter()
        FIGURES[name](out, a.quick)
        print(f"{name}: {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
