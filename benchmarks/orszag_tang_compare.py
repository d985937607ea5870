"""Compare a particle Orszag-Tang run with the stored grid reference (not part of CI).

    gpmtree run mhd/orszag_tang_2d.toml --set 'particles.n=[64,64]' \
        --set smoothing.h=0.046875 --out RUN
    python benchmarks/orszag_tang_compare.py RUN [--json OUT.json]

Reads RUN's last snapshot (it must be at t = 0.5, the reference's time) and RUN/conservation.csv
and prints:

* the density against the reference (gpmtree.analysis.orszag_tang.load_reference, a 2-D
  GLM-HLLD grid solution) interpolated bilinearly (periodic) to the particles: L1 / <rho> per
  particle and volume-weighted (V = m/rho), and the mean bias;
* the kinetic, magnetic and thermal ("internal") energy histories of conservation.csv against
  the reference's at the same times: the largest relative difference over t and the one at the
  end; and the particle run's own total-energy drift and its divb_mean/divb_max next to the
  grid's (different measures of the same |div b| h/|b|: the particles' GPM fit, the grid's
  centred differences);
* the reference's own convergence (its stored coarser run).

A thin 3-D slab works too (z ignored; energies divided by the slab's thickness).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from gpmtree.analysis import orszag_tang as ot
from gpmtree.io.snapshot import read_snapshot


def read_series(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="the run's output folder")
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--plot", help="write a PNG: reference map, particle density, energy histories")
    a = ap.parse_args()
    run = Path(a.run)
    snaps = sorted(run.glob("snap_*.hdf5"))
    if not snaps:
        print(f"{run}: no snap_*.hdf5", file=sys.stderr)
        return 2
    s = read_snapshot(snaps[-1])
    ref = ot.load_reference()
    if abs(s.time - float(ref["t"][-1])) > 1.0e-9:
        print(f"{snaps[-1]}: t = {s.time}, the reference is at t = {ref['t'][-1]}", file=sys.stderr)
        return 2
    box = np.asarray(s.box, dtype=float)
    side = float(box[0])
    measure = float(np.prod(box[: s.dim]))
    vol = s.mass / s.rho
    out: dict = {"run": str(run), "snapshot": str(snaps[-1]), "particles": int(s.npart),
                 "reference_n": int(ref["n"])}
    out["density"] = ot.compare_density(s.pos, s.rho, vol, side, ref=ref)
    d = out["density"]
    print(f"{s.npart} particles at t = {s.time:g} against the {int(ref['n'])}^2 grid reference:")
    print(f"  density L1/<rho>: per particle {d['L1_particle']:.4f}, volume-weighted "
          f"{d['L1_volume']:.4f}, bias {d['bias']:+.4f}")
    ser = read_series(run / "conservation.csv")
    t = ser["t"]
    keep = t <= float(ref["t"][-1]) * (1.0 + 1.0e-12)
    # per unit area (2-D) or volume (slab): the reference's energies are per unit area
    e = {"kinetic": ser["kinetic"][keep], "magnetic": ser["magnetic"][keep],
         "thermal": ser["internal"][keep]}
    out["energies"] = ot.compare_energies(t[keep], e, measure, ref)
    eref = ot.reference_energies(t[keep], measure, ref)
    print(f"  energies ({int(np.count_nonzero(keep))} times of conservation.csv), "
          "particles vs grid:")
    for k in ("kinetic", "magnetic", "thermal"):
        c = out["energies"]
        print(f"    {k:9s} end {e[k][-1]:.5f} vs {eref[k][-1]:.5f} ({c[k + '_end_rel']:+.2%}),"
              f" largest |rel. diff| over t {c[k + '_max_rel']:.2%}")
    out["energy_drift_rel"] = float((ser["energy"][keep][-1] - ser["energy"][0]) / ser["energy"][0])
    print(f"    particle total-energy drift {out['energy_drift_rel']:+.2e}")
    if "divb_mean" in ser:
        out["divb"] = {"particles_mean_max_over_t": float(np.max(ser["divb_mean"][keep])),
                       "particles_max_max_over_t": float(np.max(ser["divb_max"][keep])),
                       "grid_mean_max_over_t": float(np.max(ref["divb_mean"])),
                       "grid_max_max_over_t": float(np.max(ref["divb_max"]))}
        dv = out["divb"]
        print(f"  |div b| h/|b| (largest over t): particles mean "
              f"{dv['particles_mean_max_over_t']:.3g} max {dv['particles_max_max_over_t']:.3g}; "
              f"grid mean {dv['grid_mean_max_over_t']:.3g} max {dv['grid_max_max_over_t']:.3g}")
    conv = {k: float(v) for k, v in ref.items() if k.startswith("L1_rho_")}
    out["reference_convergence"] = conv
    for k, v in list(conv.items()):
        m = int(k.rsplit("_", 1)[1])
        de = max(float(np.max(np.abs(ref[f"{q}_{m}"] - ref[q]) / ref[q]))
                 for q in ("kinetic", "magnetic"))
        out["reference_convergence"][f"energy_max_rel_{m}"] = de
        print(f"  reference: {m}^2 vs {int(ref['n'])}^2 density L1/<rho> {v:.4f}; kinetic/magnetic "
              f"histories within {de:.2%}")
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2) + "\n")
    if a.plot:
        plot(a.plot, ref, s, t[keep], e, measure)
    return 0


def plot(path: str, ref: dict, s, t: np.ndarray, e: dict[str, np.ndarray], measure: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(15, 4.4))
    rho = np.asarray(ref["rho"], dtype=float)
    lo, hi = float(rho.min()), float(rho.max())
    im = a0.imshow(rho.T, origin="lower", extent=(0, 1, 0, 1), vmin=lo, vmax=hi, cmap="viridis")
    a0.set_title(f"grid reference {int(ref['n'])}$^2$, t = 0.5", fontsize=9)
    fig.colorbar(im, ax=a0, label="density")
    side = float(np.asarray(s.box)[0])
    sc = a1.scatter(s.pos[0] / side, s.pos[1] / side, c=s.rho, s=max(1.0, 3.0e4 / s.npart),
                    vmin=lo, vmax=hi, cmap="viridis", linewidths=0)
    a1.set_xlim(0, 1), a1.set_ylim(0, 1), a1.set_aspect("equal")
    a1.set_title(f"particles ({s.npart}), t = {s.time:g}", fontsize=9)
    fig.colorbar(sc, ax=a1, label="density")
    for k, c in (("kinetic", "C0"), ("magnetic", "C1"), ("thermal", "C2")):
        a2.plot(ref["t"], ref[k] * measure, "-", color=c, label=f"{k}, grid")
        a2.plot(t, e[k], "o", ms=3, color=c, label=f"{k}, particles")
    a2.set_xlabel("t")
    a2.set_ylabel("energy")
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
