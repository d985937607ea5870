"""The 3-D Orszag-Tang cleaning histories (issue "Divergence cleaning and individual timesteps"):
mean h|div b|/|b| and the magnetic energy against time for finished runs of
runs/mhd/orszag_tang_3d.toml, from their conservation.csv, with Phantom's figure on this kind of
machine (../shared/anchors/README.md: mean h|div b|/|b| up to 8.7e-3 over its run) and the
issue's target (half of it).

    python benchmarks/orszag_tang_cleaning.py none=RUN tree16=RUN tree0=RUN discrete=RUN \
        --out reports/cleaning/orszag_tang_3d_cleaning

writes OUT.png and OUT.json (per run: t, divb_mean, magnetic/magnetic(0), the run's wall time,
steps, cleaning seconds and share, and the largest mean divergence over the run).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

PHANTOM_DIVB_MEAN_MAX = 8.7e-3


def series(run: Path) -> dict:
    rows = list(csv.DictReader(open(run / "conservation.csv")))
    t = [float(r["t"]) for r in rows]
    d = [float(r["divb_mean"]) for r in rows]
    e = [float(r["magnetic"]) for r in rows]
    out = {"t": t, "divb_mean": d, "magnetic_over_initial": [x / e[0] for x in e], "divb_mean_max": max(d)}
    mfile = run / "metrics.json"
    if mfile.exists():
        m = json.loads(mfile.read_text())
        w = m["wall_breakdown_s"]
        out.update({"wall_s": m["wall_time_s"], "steps": m["steps"], "cleaning_s": w.get("cleaning", 0.0),
                    "cleaning_share": w.get("cleaning", 0.0) / m["wall_time_s"], "ranks": m["ranks"]})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", help="LABEL=RUN_FOLDER")
    ap.add_argument("--out", required=True, help="output path without suffix")
    a = ap.parse_args(argv)
    data = {}
    for item in a.runs:
        label, _, folder = item.partition("=")
        if not folder:
            ap.error(f"{item}: expected LABEL=RUN_FOLDER")
        data[label] = series(Path(folder))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(data, indent=1))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for label, s in data.items():
        a1.semilogy(s["t"], s["divb_mean"], label=label)
        a2.plot(s["t"], s["magnetic_over_initial"], label=label)
    a1.axhline(PHANTOM_DIVB_MEAN_MAX, color="k", ls="--", lw=0.8, label="Phantom, max over its run")
    a1.axhline(0.5 * PHANTOM_DIVB_MEAN_MAX, color="k", ls=":", lw=0.8, label="target (half)")
    a1.set_xlabel("t")
    a1.set_ylabel("mean h|div b|/|b|")
    a1.legend(fontsize=7)
    a2.set_xlabel("t")
    a2.set_ylabel("E_mag / E_mag(0)")
    a2.legend(fontsize=7)
    fig.suptitle("3-D Orszag-Tang 96^2 x 4, conservative GPM order 2", fontsize=9)
    fig.tight_layout()
    fig.savefig(out.with_suffix(".png"), dpi=110)
    for label, s in data.items():
        print(f"{label}: max divb_mean {s['divb_mean_max']:.3e}, final {s['divb_mean'][-1]:.3e}, "
              f"E_mag/E_mag(0) {s['magnetic_over_initial'][-1]:.4f}"
              + (f", wall {s['wall_s']:.0f} s, cleaning {100 * s['cleaning_share']:.1f} %" if "wall_s" in s else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
