"""Reference SPH against reference SPMHD: sph_forces vs sph_mhd_forces (fortran/sph.f90) on the
same particles and symmetric lists, particle-updates per second (one thread).

Set-up as benchmarks/bench_fits.py: a jittered lattice (each point displaced uniformly by up to
+-0.4 dx per axis, seed 1) of side+2*pad points in 3-D; the ~side^3 interior particles are the
local ones, whose spheres lie inside the cloud; H = (3 (k+1)/(4 pi))^(1/3) dx gives k
neighbours inside H on average, and the symmetric lists are gathered with a 10 % skin (radius
1.1 H, entries beyond H skipped by the kernels, as in a run).  Each kernel is timed `--repeats`
times, alternately (thread CPU time); printed are medians with the min-max spread, the ratio
of the medians and the neighbour-list length per particle.

  OMP_NUM_THREADS=1 nice -n 10 python benchmarks/bench_spmhd.py [--side 31] [--repeats 7]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gpmtree import kernels
from gpmtree.tree import build_tree, curve_order, neighbours


def particles(side: int, k: int, seed: int = 1):
    """Jittered lattice, interior particles first (curve-ordered); pos, H, nloc, symmetric CSR."""
    pad = 3
    ns = side + 2 * pad
    g = np.arange(ns) + 0.5
    pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1)
    pos += 0.8 * (np.random.default_rng(seed).random(pos.shape) - 0.5)
    inner = np.all((pos > pad) & (pos < ns - pad), axis=0)
    pos = np.concatenate([pos[:, inner], pos[:, ~inner]], axis=1)
    nloc = int(inner.sum())
    o1 = curve_order(np.asfortranarray(pos[:, :nloc]))
    o2 = curve_order(np.asfortranarray(pos[:, nloc:])) + nloc
    pos = np.asfortranarray(pos[:, np.concatenate([o1, o2])])
    h = np.full(pos.shape[1], (3.0 * (k + 1) / (4.0 * np.pi)) ** (1.0 / 3.0))
    tree = build_tree(pos, 1.1 * h)
    off, idx = neighbours(tree, pos, 1.1 * h, nloc, mode="symmetric")
    return pos, h, nloc, np.ascontiguousarray(off), np.ascontiguousarray(idx)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--side", type=int, default=31, help="interior particles per side (31: 3.0e4)")
    ap.add_argument("--neighbours", type=int, default=57)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()

    pos, h, nloc, off, idx = particles(args.side, args.neighbours)
    n = pos.shape[1]
    rng = np.random.default_rng(2)
    vel = np.asfortranarray(1e-2 * rng.standard_normal((3, n)))
    b = np.asfortranarray(0.3 + 0.1 * rng.standard_normal((3, n)))
    mass = 1.0 + 0.01 * rng.random(n)
    rho = 1.0 + 0.1 * rng.random(n)
    pres = 1.0 + 0.1 * rng.random(n)
    cs = np.sqrt(1.4 * pres / rho)
    alpha, beta = 1.0, 2.0
    runs = {
        "sph_forces": lambda: kernels.sph_forces(pos, vel, mass, rho, pres, cs, h, off, idx,
                                                 alpha, beta),
        "sph_mhd_forces": lambda: kernels.sph_mhd_forces(pos, vel, mass, rho, pres, cs, h, b, off,
                                                         idx, alpha, beta),
        "sph_mhd_forces borve": lambda: kernels.sph_mhd_forces(pos, vel, mass, rho, pres, cs, h,
                                                               b, off, idx, alpha, beta, borve=True),
    }
    t: dict[str, list[float]] = {k: [] for k in runs}
    for f in runs.values():
        f()                                                    # warm-up (first touch)
    for _ in range(args.repeats):
        for name, f in runs.items():
            t0 = time.thread_time()
            f()
            t[name].append(time.thread_time() - t0)
    print(f"{nloc} local particles of {n}; list entries per particle {off[-1] / nloc:.1f} "
          f"(radius 1.1 H, ~{args.neighbours} inside H); {args.repeats} repeats, thread CPU time")
    base = np.median(t["sph_forces"])
    for name, ts in t.items():
        med = np.median(ts)
        print(f"  {name:22s} {nloc / med / 1e6:6.2f} M updates/s  (median {1e3 * med:7.1f} ms, "
              f"min {1e3 * min(ts):7.1f}, max {1e3 * max(ts):7.1f})  x{med / base:4.2f} of SPH")


if __name__ == "__main__":
    main()
