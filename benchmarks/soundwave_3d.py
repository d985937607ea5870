"""3-D linear sound wave, phase speed against wall time (issue "Time to accuracy", target 3).

    python benchmarks/soundwave_3d.py [--out reports/soundwave_3d] [--only accuracy,ladder,stability,chart]
                                      [--stability 16,32,64,128,256] [--stability-cfl 0.2]

Base scene runs/hydro/soundwave_3d.toml (32 particles per wavelength, 12x12 across, amplitude
1e-4, t = 1 = one period, no viscosity).  Error: (omega/k - c_s)/c_s = phase_speed_rel of
gpmtree/problems/soundwave.py, the phase of a least-squares sinusoid fitted to v_x at t_end
divided by k c_s t_end.  Parts (each writes a CSV; `chart` redraws from the CSVs):

* accuracy: the options at 32 per wavelength, 12x12 across (the peers' set-up): GPM order 1
  and 3, 32 / 58 / 113 neighbours, kdk at CFL 0.2 to 0.05, rk2, the two fit weights, lattice and
  pseudo-random particles; error and wall time of each run (accuracy.csv);
* ladder: 16 to 256 particles per wavelength to t = 1 on a 2x2 cross-section (on the lattice the
  wave is the same in every column, so a 2x2 periodic cross-section gives the 12x12 result to
  round-off: 1e-15 absolute at 32 per wavelength), h for 58 neighbours (ladder.csv);
* stability: 10 periods at 16 to 256 per wavelength, 2x2 cross-section, GPM order 3 at kdk CFL
  --stability-cfl (0.2, the largest step of the ladder, by default), the error at every period
  (stability.csv): "no growth" means the phase-speed error, the amplitude and the transverse
  velocities stay flat (at CFL 0.2 the 256 rung goes unstable after t = 7, see the README);
* chart: soundwave_3d.png (error against wall time at 32 per wavelength, and against particles
  per wavelength, with the peers' points from gpmtree/analysis/data/peers_sound_wave_3d.csv, measured
  elsewhere; they have no wall time, so they are horizontal lines on the wall-time panel) and
  stability.png.

The kdk integrator kicks density and energy as well as velocity (predictor-corrector, see
gpmtree/integrate.py), so for the GPM wave (density evolved, not summed) its phase error is
not the leapfrog's (omega dt)^2/24 but that of the recurrence y* = y0 + dt f0, f1 = f(y*),
y1 = y0 + dt (f0 + f1)/2: omega_num/omega - 1 = (5/12)(omega dt)^2 (phase_error_kdk below;
tests/regression/test_soundwave_3d.py checks it against the runs).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "runs" / "hydro" / "soundwave_3d.toml"
#: the peers' points (a copy of ../shared/anchors/sound_wave_3d.csv installed with the package)
ANCHORS = Path(str(__import__("importlib.resources").resources.files("gpmtree.analysis") / "data"
                   / "peers_sound_wave_3d.csv"))

#: h for the neighbour counts (initial guesses, in lattice spacings; h then adapts)
H_SPACINGS = {32: 1.9, 58: 2.4, 113: 3.0}

#: options at 32 per wavelength: label, order, neighbours, integrator, weight, arrangement, CFLs
OPTIONS = [
    ("GPM-1, 58 nb, kdk", 1, 58, "kdk", "gaussian", "lattice", (0.2, 0.05)),
    ("GPM-1, 113 nb, kdk", 1, 113, "kdk", "gaussian", "lattice", (0.2,)),
    ("GPM-1, 32 nb, kdk", 1, 32, "kdk", "gaussian", "lattice", (0.2,)),
    ("GPM-3, 58 nb, kdk", 3, 58, "kdk", "gaussian", "lattice", (0.2, 0.14, 0.1, 0.07, 0.05)),
    ("GPM-3, 113 nb, kdk", 3, 113, "kdk", "gaussian", "lattice", (0.2, 0.1, 0.05)),
    ("GPM-3, 32 nb, kdk", 3, 32, "kdk", "gaussian", "lattice", (0.2, 0.1, 0.05)),
    ("GPM-3, 58 nb, kdk, C0 weight", 3, 58, "kdk", "gaussian_c0", "lattice", (0.2, 0.05)),
    ("GPM-3, 58 nb, rk2", 3, 58, "rk2", "gaussian", "lattice", (0.2, 0.1)),
    ("GPM-3, 58 nb, kdk, pseudo-random", 3, 58, "kdk", "gaussian", "pseudorandom", (0.2, 0.1, 0.05)),
    ("GPM-3, 113 nb, kdk, pseudo-random", 3, 113, "kdk", "gaussian", "pseudorandom", (0.1,)),
    ("GPM-1, 58 nb, kdk, pseudo-random", 1, 58, "kdk", "gaussian", "pseudorandom", (0.2,)),
]

#: ladder: label, order, CFL (58 neighbours, kdk, lattice)
LADDER = [("GPM-1, 58 nb, kdk CFL 0.2", 1, 0.2), ("GPM-3, 58 nb, kdk CFL 0.2", 3, 0.2),
          ("GPM-3, 58 nb, kdk CFL 0.05", 3, 0.05)]
PER_WAVELENGTH = (16, 32, 64, 128, 256)


def phase_error_kdk(omega_dt: float) -> float:
    """omega_num/omega - 1 of gpmtree's kdk on y' = i omega y (every field kicked): the phase of
    the growing eigenvalue of the step's two-level recurrence (state y, last rate f)."""
    z = 1j * omega_dt
    m = np.array([[1 + z / 2, (1 + z) / 2], [z, z]])   # rows: y1, dt f1 in terms of y0, dt f0
    ev = np.linalg.eigvals(m)
    return float(np.angle(ev[np.argmax(np.abs(ev))]) / omega_dt - 1.0)


def amplification_kdk(omega_dt: float) -> float:
    """|g| of the same recurrence: 1 + (omega dt)^4/4 to leading order, a weak growth per step
    (the amplitude's drift over the 10-period runs)."""
    z = 1j * omega_dt
    return float(np.max(np.abs(np.linalg.eigvals(np.array([[1 + z / 2, (1 + z) / 2], [z, z]])))))


def overrides(order: int, nb: int, per_wl: int, across: int, integ: str = "kdk", cfl: float = 0.2,
              weight: str = "gaussian", arrangement: str = "lattice", t_end: float = 1.0,
              times: str = "[]") -> list[str]:
    dx = 1.0 / per_wl
    return [f"scheme.order={order}", f"smoothing.neighbours={nb}", f"smoothing.h={H_SPACINGS[nb] * dx}",
            f"particles.n=[{per_wl},{across},{across}]", f"domain.box=[1.0,{across * dx},{across * dx}]",
            f"time.integrator={integ}", f"time.cfl={cfl}", f"scheme.weight={weight}",
            f"particles.arrangement={arrangement}", f"time.t_end={t_end}", f"output.times={times}",
            "output.plots=false"]


def _run(ov: list[str]) -> dict:
    from gpmtree.driver import run_scene

    t0 = time.perf_counter()
    _, m = run_scene(SCENE, ov)
    m["_wall_outer"] = time.perf_counter() - t0
    return m


def _write(path: Path, rows: list[dict]) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _read(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        lines = [line for line in f if not line.startswith("#")]
        return [{k: (v if k in ("method", "code", "integrator", "weight", "arrangement", "kernel") else
                     float(v) if v not in ("", None) else math.nan) for k, v in r.items()}
                for r in csv.DictReader(lines)]


def accuracy(out: Path) -> None:
    rows = []
    for label, order, nb, integ, weight, arr, cfls in OPTIONS:
        for cfl in cfls:
            m = _run(overrides(order, nb, 32, 12, integ, cfl, weight, arr))
            e = m["errors"]
            rows.append({"method": label, "order": order, "neighbours": nb, "integrator": integ, "cfl": cfl,
                         "weight": weight, "arrangement": arr, "per_wavelength": 32, "particles": m["particles"],
                         "dc_over_c": e["phase_speed_rel"], "amplitude_rel": e["amplitude_rel"],
                         "L1_vx_over_A": e["v_L1"], "v_transverse_rms": e["v_transverse_rms"],
                         "mean_neighbours": m["mean_neighbours"], "steps": m["steps"],
                         "wall_s": m["wall_time_s"], "updates_per_s": m["particle_updates_per_s"]})
            print(f"  32/wl {label:36s} CFL {cfl:<5} dc/c {e['phase_speed_rel']:+.3e}  {m['wall_time_s']:.1f} s",
                  flush=True)
            _write(out / "accuracy.csv", rows)


def ladder(out: Path) -> None:
    rows = []
    for label, order, cfl in LADDER:
        for n in PER_WAVELENGTH:
            m = _run(overrides(order, 58, n, 2, cfl=cfl))
            e = m["errors"]
            rows.append({"method": label, "order": order, "cfl": cfl, "per_wavelength": n,
                         "particles": m["particles"], "dc_over_c": e["phase_speed_rel"],
                         "kdk_phase_error_model": phase_error_kdk(2 * np.pi * cfl / n),
                         "amplitude_rel": e["amplitude_rel"], "steps": m["steps"], "wall_s": m["wall_time_s"]})
            print(f"  ladder {label:28s} {n:4d}/wl dc/c {e['phase_speed_rel']:+.3e}  {m['wall_time_s']:.1f} s",
                  flush=True)
            _write(out / "ladder.csv", rows)


def stability(out: Path, resolutions: list[int], cfl: float) -> None:
    """The 10-period runs at the given resolutions and CFL; rows of other runs already in
    stability.csv are kept (so the top rung can be run on its own)."""
    label = f"GPM-3, 58 nb, kdk CFL {cfl:g}"
    rows = [r for r in _read(out / "stability.csv")
            if not (int(r["per_wavelength"]) in resolutions and r["method"] == label)]
    times = "[" + ",".join(f"{t:.1f}" for t in range(1, 10)) + "]"
    for n in resolutions:
        m = _run(overrides(3, 58, n, 2, cfl=cfl, t_end=10.0, times=times))
        for e in m["errors_at_outputs"]:
            if e["t"] <= 0:
                continue
            rows.append({"method": label, "cfl": cfl, "per_wavelength": n, "t": e["t"], "v_L1": e["v_L1"],
                         "dc_over_c": e["phase_speed_rel"], "amplitude_rel": e["amplitude_rel"],
                         "v_transverse_rms": e["v_transverse_rms"], "wall_s": m["wall_time_s"]})
        last = rows[-1]
        print(f"  10 periods {n:4d}/wl dc/c {last['dc_over_c']:+.3e} amp {last['amplitude_rel']:+.2e} "
              f"vT {last['v_transverse_rms']:.1e}  {m['wall_time_s']:.1f} s", flush=True)
        _write(out / "stability.csv", sorted(rows, key=lambda r: (-r["cfl"], r["per_wavelength"], r["t"])))


def chart(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    acc, lad, stab, peers = (_read(out / "accuracy.csv"), _read(out / "ladder.csv"), _read(out / "stability.csv"),
                             _read(ANCHORS))
    fig, axes = plt.subplots(1, 3, figsize=(17, 5.2))
    peer32 = [p for p in peers if p["per_wavelength"] == 32]
    for ax, key in ((axes[0], "wall_s"), (axes[1], "updates")):
        for i, name in enumerate(dict.fromkeys(r["method"] for r in acc)):
            # along each option's line the CFL falls (wall times on the shared machine are noisy)
            rs = sorted((r for r in acc if r["method"] == name), key=lambda r: -r["cfl"])
            evals = [r["steps"] * (2 if r["integrator"] == "rk2" else 1) * r["particles"] for r in rs]
            xs = [r["wall_s"] for r in rs] if key == "wall_s" else evals
            mk = "s--" if "pseudo" in name else "o-"
            ax.loglog(xs, [abs(r["dc_over_c"]) for r in rs], mk, color=f"C{i % 10}", ms=4,
                      label=name + " (CFL " + ", ".join(f"{r['cfl']:g}" for r in rs) + ")")
        for j, p in enumerate(peer32):
            ax.axhline(abs(p["dc_over_c"]), color=("k", "grey", "saddlebrown")[j % 3], lw=1.0,
                       ls=("--", "-.", ":")[j % 3],
                       label=f"{p['code']} {p['method']}, 32/wl (measured elsewhere, no wall time)")
        ax.axhline(1e-4, color="red", lw=0.7, ls="-", label="target 1e-4 (lattice)")
        ax.set_ylabel("|omega/k - c_s| / c_s")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_xlabel("wall time [s], one core (machine shared: 1.3-3x the unloaded time)")
    axes[1].set_xlabel("particle-updates = particles x force evaluations (rk2: 2 per step)")
    axes[0].set_title("32 per wavelength, 12x12 across (4608 particles), A = 1e-4, t = 1", fontsize=9)
    axes[1].set_title("the same runs against their work", fontsize=9)
    axes[0].legend(fontsize=6)
    ax = axes[2]
    for i, name in enumerate(dict.fromkeys(r["method"] for r in lad)):
        rs = sorted((r for r in lad if r["method"] == name), key=lambda r: r["per_wavelength"])
        ax.loglog([r["per_wavelength"] for r in rs], [max(abs(r["dc_over_c"]), 1e-9) for r in rs], "o-",
                  color=f"C{i}", label=name)
        ax.loglog([r["per_wavelength"] for r in rs], [abs(r["kdk_phase_error_model"]) for r in rs], ":",
                  color=f"C{i}", lw=0.8)
    for code in ("phantom", "gizmo"):
        for meth in dict.fromkeys(p["method"] for p in peers if p["code"] == code):
            mk = {"quintic": "^", "cubic": "<"}.get(meth, "v")
            ps = sorted((p for p in peers if p["code"] == code and p["method"] == meth),
                        key=lambda p: p["per_wavelength"])
            ax.loglog([p["per_wavelength"] for p in ps], [abs(p["dc_over_c"]) for p in ps], mk + "--", color="k",
                      mfc="none", label=f"{code} {meth} (measured elsewhere)")
    ax.axhline(1e-4, color="red", lw=0.7, ls="-")
    ax.set_xlabel("particles per wavelength (lattice; ours on a 2x2 periodic cross-section)")
    ax.set_ylabel("|omega/k - c_s| / c_s")
    ax.set_title("dotted: kdk's own phase error (5/12)(omega dt)^2 at that CFL", fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "soundwave_3d.png", dpi=120)
    plt.close(fig)
    if stab:
        fig, axes = plt.subplots(1, 3, figsize=(13, 4))
        for i, (n, cfl) in enumerate(dict.fromkeys((r["per_wavelength"], r["cfl"]) for r in stab)):
            rs = sorted((r for r in stab if r["per_wavelength"] == n and r["cfl"] == cfl), key=lambda r: r["t"])
            t = [r["t"] for r in rs]
            axes[0].plot(t, [r["dc_over_c"] for r in rs], "o-", ms=3, color=f"C{i}", label=f"{n:g}/wavelength, CFL {cfl:g}")
            axes[1].plot(t, [r["amplitude_rel"] for r in rs], "o-", ms=3, color=f"C{i}")
            g = amplification_kdk(2 * np.pi * cfl / n)
            axes[1].plot(t, [g ** (tt * n / cfl) - 1.0 for tt in t], ":", color=f"C{i}", lw=1)
            axes[2].semilogy(t, [max(r["v_transverse_rms"], 1e-20) for r in rs], "o-", ms=3, color=f"C{i}")
        axes[0].set_yscale("symlog", linthresh=1e-5)
        axes[0].set_ylabel("(omega/k - c_s)/c_s from the phase at t")
        axes[1].set_ylabel("fitted amplitude / A - 1 (dotted: kdk's |g|^steps - 1)")
        axes[1].set_yscale("symlog", linthresh=1e-6)
        axes[2].set_ylabel("rms transverse velocity / A")
        for ax in axes:
            ax.set_xlabel("t (periods)")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle("GPM-3, 58 neighbours, kdk, lattice, 2x2 periodic cross-section, 10 periods", fontsize=9)
        fig.tight_layout()
        fig.savefig(out / "stability.png", dpi=120)
        plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="reports/soundwave_3d")
    ap.add_argument("--only", default="accuracy,ladder,stability,chart")
    ap.add_argument("--stability", default="16,32,64,128,256", help="resolutions of the 10-period sweep")
    ap.add_argument("--stability-cfl", type=float, default=0.2, help="kdk CFL of the 10-period sweep")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for part in a.only.split(","):
        if part == "stability":
            stability(out, [int(n) for n in a.stability.split(",")], a.stability_cfl)
        elif part in ("accuracy", "ladder", "chart"):
            globals()[part](out)
        else:
            raise SystemExit(f"soundwave_3d.py: unknown part {part!r}")


if __name__ == "__main__":
    main()
