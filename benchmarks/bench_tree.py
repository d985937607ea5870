"""Scaling of the tree build and the gather neighbour search (gpmtree.tree).

    python benchmarks/bench_tree.py [--sizes 1e4,3e4,1e5,3e5,1e6] [--repeats 3]
                                    [--leafsize 16] [--order random,curve] [--kth]
                                    [--out reports/bench_tree.json]

Uniform random particles in the unit cube (3-D), all of them queries, with the radius that
holds ~45 neighbours on average, rad = (45 * 3 / (4 pi N))**(1/3).  For each N: one untimed
warm-up (first-touch page faults of fresh memory are expensive on some VMs), then the
median of --repeats timed runs of build_tree and of neighbours(mode="gather"), each once
with its storage reused from call to call (build_tree(reuse=previous tree), a SearchBuffers:
the driver's steady state, the main columns) and once with fresh arrays per call ("fresh",
which adds first-touch page faults; expensive on VMs).  us/part = microseconds per
particle.  Storage order "random" is the particles as drawn; "curve" is the same set sorted
along the Morton curve first, as the driver keeps its local particles.  Prints a table and the log-log
least-squares growth exponent of time vs N for build and for search: O(N log N) over
1e4..1e6 has an effective exponent of about 1.1, O(N) 1.0.  Single thread.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")     # keep numpy's BLAS threads quiet

import numpy as np

from gpmtree import tree as T

NNEIGH = 45


def _time(fn, repeats):
    ts = []
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)), out


def bench(n: int, order: str, leafsize: int, repeats: int, kth: bool, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    pos = np.asfortranarray(rng.random((3, n)))
    if order == "curve":
        pos = np.asfortranarray(pos[:, T.curve_order(pos)])
    rad = np.full(n, (NNEIGH * 3.0 / (4.0 * np.pi * n)) ** (1.0 / 3.0))
    bufs = T.SearchBuffers()
    state = {"tree": T.build_tree(pos, rad, leafsize=leafsize)}   # warm-up
    T.neighbours(state["tree"], pos, rad, n, buffers=bufs)

    def rebuild():
        state["tree"] = T.build_tree(pos, rad, leafsize=leafsize, reuse=state["tree"])
        return state["tree"]

    t_build, tree = _time(rebuild, repeats)
    t_bfresh, _ = _time(lambda: T.build_tree(pos, rad, leafsize=leafsize), repeats)
    t_search, (off, _) = _time(lambda: T.neighbours(tree, pos, rad, n, buffers=bufs), repeats)
    t_fresh, _ = _time(lambda: T.neighbours(tree, pos, rad, n), repeats)
    row = {"n": n, "order": order, "leafsize": leafsize, "nnodes": tree.nnodes,
           "t_build": t_build, "t_build_fresh": t_bfresh, "t_search": t_search,
           "t_search_fresh": t_fresh, "nnz_per_particle": float(off[-1]) / n}
    if kth:
        guess = 1.15 * rad
        T.kth_distances(tree, pos, n, NNEIGH, guess)
        row["t_kth"], _ = _time(lambda: T.kth_distances(tree, pos, n, NNEIGH, guess), repeats)
    return row


def exponent(ns, ts) -> float:
    return float(np.polyfit(np.log(ns), np.log(ts), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1e4,3e4,1e5,3e5,1e6")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--leafsize", type=int, default=T.DEFAULT_LEAFSIZE)
    ap.add_argument("--order", default="random,curve", help="storage orders: random, curve")
    ap.add_argument("--kth", action="store_true", help="also time kth_distances(k=45)")
    ap.add_argument("--out", default="", help="write the rows as JSON here")
    a = ap.parse_args()
    sizes = [int(float(s)) for s in a.sizes.split(",")]
    rows = []
    for order in a.order.split(","):
        print(f"\nstorage order: {order}   (leafsize {a.leafsize}, median of {a.repeats})")
        hdr = (f"{'N':>9} {'nodes/N':>8} {'nnz/N':>6} {'build s':>9} {'us/part':>8} {'fresh':>7} "
               f"{'search s':>9} {'us/part':>8} {'fresh':>7}")
        print(hdr + (f" {'kth s':>8} {'us/part':>8}" if a.kth else ""))
        sub = []
        for n in sizes:
            r = bench(n, order, a.leafsize, a.repeats, a.kth)
            sub.append(r)
            line = (f"{n:>9d} {r['nnodes'] / n:>8.3f} {r['nnz_per_particle']:>6.1f} "
                    f"{r['t_build']:>9.4f} {1e6 * r['t_build'] / n:>8.3f} "
                    f"{1e6 * r['t_build_fresh'] / n:>7.3f} "
                    f"{r['t_search']:>9.4f} {1e6 * r['t_search'] / n:>8.3f} "
                    f"{1e6 * r['t_search_fresh'] / n:>7.3f}")
            if a.kth:
                line += f" {r['t_kth']:>8.4f} {1e6 * r['t_kth'] / n:>8.3f}"
            print(line, flush=True)
        ns = [r["n"] for r in sub]
        ex = {k: exponent(ns, [r[k] for r in sub])
              for k in ("t_build", "t_build_fresh", "t_search", "t_search_fresh")}
        nlogn = exponent(ns, [n * np.log(n) for n in ns])
        print(f"growth exponent (log-log fit): build {ex['t_build']:.3f}"
              f" (fresh {ex['t_build_fresh']:.3f}),"
              f" search {ex['t_search']:.3f} (fresh {ex['t_search_fresh']:.3f})"
              f"   [N log N over this range: {nlogn:.3f}, N: 1.000]")
        rows += sub
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
