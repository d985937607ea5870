"""Write the Orszag-Tang grid reference gpmtree/analysis/data/orszag_tang_reference.npz.

    python benchmarks/orszag_tang_reference.py [--cells 256 128 64] [--cfl 0.8] [--work DIR]

Runs the 2-D GLM-HLLD MUSCL-Hancock solver of gpmtree.analysis.mhd_grid2d on the Orszag-Tang
vortex (gpmtree.analysis.orszag_tang: unit periodic box, gamma = 5/3, Gaussian units at the
interface) to t = 0.5 at each --cells resolution (the first is the one stored), recording the
kinetic, magnetic and thermal energies, psi's energy and |div B| h/|B| at t = 0, 0.01, ..., 0.5.
Each run is kept in --work as ot_grid_N.npz and reused by a later call (delete to redo).

Stored: the first resolution's density and pressure maps at t = 0.5 (float32, cell centres
(i + 1/2)/n), its energy history and those of the other resolutions (keys "<name>_<n>"), and
the convergence figures: L1 of the density of each coarser run against the stored one
restricted to its grid (2 x 2 block means), relative to <rho>, and the largest difference of
the energy histories.  Prints the wall times, the conservation errors and those figures.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from gpmtree.analysis import mhd_grid2d as g2
from gpmtree.analysis import orszag_tang as ot

OUT = Path(__file__).resolve().parent.parent / "gpmtree" / "analysis" / "data" / ot.REFERENCE_FILE
TIMES = np.round(np.linspace(0.0, 0.5, 51), 12)
HIST = ("kinetic", "magnetic", "thermal", "energy", "psi_energy",
        "divb_max", "divb_mean", "divb_l1")


def solve(n: int, cfl: float, work: Path) -> dict[str, np.ndarray]:
    path = work / f"ot_grid_{n}.npz"
    if path.exists():
        with np.load(path) as z:
            print(f"{n}^2: reusing {path}")
            return {k: np.array(z[k]) for k in z.files}
    g = g2.orszag_tang(n)
    c0 = g2.totals(g)
    rows: list[dict] = []

    def record(gr: g2.Grid2D) -> None:
        rows.append({"t": gr.t, **g2.totals(gr), **g2.divergence(gr)})
        r = rows[-1]
        print(f"  {n}^2 t = {gr.t:.3f} step {gr.steps}: kinetic {r['kinetic']:.6f} "
              f"magnetic {r['magnetic']:.6f} divb_max {r['divb_max']:.3g}", flush=True)

    t0 = time.perf_counter()
    g2.run(g, 0.5, cfl, times=TIMES, record=record)
    wall = time.perf_counter() - t0
    c1 = g2.totals(g)
    f = g2.fields(g)
    out = {k: np.array([r[k] for r in rows]) for k in ("t", *HIST)}
    out.update(rho=f["rho"], P=f["P"], wall_seconds=np.float64(wall), steps=np.int64(g.steps),
               n=np.int64(n), cfl=np.float64(cfl))
    for k in ("mass", "momentum_x", "momentum_y", "energy"):
        out[f"drift_{k}"] = np.float64(c1[k] - c0[k])
    work.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)
    drifts = ", ".join(f"{k} {float(out['drift_' + k]):.2e}"
                       for k in ("mass", "momentum_x", "momentum_y", "energy"))
    print(f"{n}^2: {g.steps} steps, {wall:.0f} s wall; drifts {drifts}")
    return out


def restrict(rho: np.ndarray, m: int) -> np.ndarray:
    """Block means of an n x n map onto m x m (n a multiple of m)."""
    k = rho.shape[0] // m
    return rho.reshape(m, k, m, k).mean(axis=(1, 3))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", type=int, nargs="+", default=[256, 128, 64],
                    help="cells per side; the first is stored")
    ap.add_argument("--cfl", type=float, default=0.8)
    ap.add_argument("--work", default="/tmp/orszag_tang_reference")
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args()
    work = Path(a.work)
    runs = [solve(n, a.cfl, work) for n in a.cells]
    ref = runs[0]
    n = int(ref["n"])
    data = {"rho": ref["rho"].astype(np.float32), "P": ref["P"].astype(np.float32),
            "t": ref["t"], "n": np.int64(n), "cfl": np.float64(a.cfl),
            "wall_seconds": ref["wall_seconds"], "steps": ref["steps"]}
    data.update({k: ref[k] for k in HIST})
    mean_rho = float(np.mean(ref["rho"]))
    for r in runs[1:]:
        m = int(r["n"])
        l1 = float(np.mean(np.abs(r["rho"] - restrict(ref["rho"], m)))) / mean_rho
        data[f"L1_rho_{m}"] = np.float64(l1)
        data[f"wall_seconds_{m}"] = r["wall_seconds"]
        for k in HIST:
            data[f"{k}_{m}"] = r[k]
        de = {k: float(np.max(np.abs(r[k] - ref[k]))) for k in ("kinetic", "magnetic", "thermal")}
        print(f"{m}^2 vs {n}^2: L1(rho)/<rho> = {l1:.4f}; max |dE| over t: "
              + ", ".join(f"{k} {v:.2e} ({v / ot.initial_energies()[k]:.2%} of E0)"
                          for k, v in de.items()))
    np.savez_compressed(a.out, **data)
    print(f"wrote {a.out} ({Path(a.out).stat().st_size / 1024:.0f} KiB)")
    i = int(np.argmin(np.abs(ref["t"] - 0.5)))
    print(f"{n}^2 at t = 0.5: kinetic {ref['kinetic'][i]:.5f} magnetic {ref['magnetic'][i]:.5f} "
          f"thermal {ref['thermal'][i]:.5f}; divb max {ref['divb_max'].max():.3g}, mean "
          f"{ref['divb_mean'].max():.3g} (largest over t); "
          f"psi energy {ref['psi_energy'].max():.2e}")


if __name__ == "__main__":
    main()
