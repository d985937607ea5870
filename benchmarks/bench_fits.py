"""GPM fit kernels: the fast kernels of fortran/gpm.f90 (module gpm_gpm) against the pre-issue-13
ones (module gpm_gpm_ref), or with --baseline against another build's gpm_gpm (the previous commit's
gpmtree/_kernels*.so copied aside: the fair test of one change), in one process, interleaved, on the
same particles (issue 13, target 2).

Set-up: a jittered lattice (each point displaced uniformly by up to +-0.4 dx per axis, seed 1) of
side+2*pad points in 3-D; the local particles are the ~side^3 interior ones, whose spheres lie
inside the cloud; h_i = (3 (k+1)/(4 pi))^(1/3) dx gives k neighbours inside h on average, and the
lists are gathered with a 10 % skin (radius 1.1 h; --skin) as in a run; --hvar spreads h.  For
order 1 and 2 it times
  * fit: gpm_fit with ndim+2 fields (gather, moments, factor, back-substitution),
  * hydro: the whole gradient-form kernel gpm_hydro (what a step spends 89 % of its time in),
  * operators: gpm_operators (the conservative form's fit: moments, factor, B),
  * conservative: gpm_hydro_conservative (the conservative form's pair loop, given B),
old and new alternately, `--repeats` times (thread CPU time), and prints medians with the
min-max spread and the speed-up of the medians and of the best times (on a shared machine the best
time is the least disturbed one; the DGEMM figure is its best of 5 likewise):
particle-updates/s, GFlop/s counted from the matrix sizes (gpmtree.bench.fit_flops, the count of
`gpmtree bench`: moments, Cholesky, solves for ndim+2 fields) and that as a % of this machine's
one-core DGEMM (numpy 2000^3 matmul with one BLAS thread, measured in a subprocess at the start),
and the largest relative difference between the two kernels' outputs (and whether they are
bit-identical).  --step times whole kdk steps of the `gpmtree bench` scene instead (wall time).

  OMP_NUM_THREADS=1 nice -n 10 python benchmarks/bench_fits.py [--side 30] [--repeats 7]
  ... --orders 1 --neighbours 113 --skin 0.3 --hvar 0.05 --parts operators,conservative  (the 3-D
      conservative Sod's kernels: order 1, 113 neighbours, skin 0.3, adaptive h)
  ... --step --form conservative --neighbours 113 --step-side 24 --step-set smoothing.skin=0.3
      --step-set scheme.weight=gaussian_c0  (its whole kdk step)
  ... --baseline /path/to/old/_kernels.cpython-311-x86_64-linux-gnu.so  (old = another build)
  ... --baseline OLD.so --check-steps 10 --step-side 16  (whole steps, old and new: same bits?)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from gpmtree import _kernels as _k
from gpmtree.bench import dgemm_rate, fit_flops
from gpmtree.kernels import RCOND_MIN, nbasis, weight_cut
from gpmtree.tree import build_tree, curve_order, neighbours


def particles(side: int, k: int, seed: int = 1, skin: float = 0.1, hvar: float = 0.0):
    """Jittered lattice, interior particles first; returns pos, h, nloc and the CSR lists (radius
    (1 + skin) h); hvar > 0 scales each h by a uniform factor in [1 - hvar, 1 + hvar] (seed 3), so
    that h_j differs from h_i as with adaptive h (the conservative form's second exp)."""
    h0 = (3.0 * (k + 1) / (4.0 * np.pi)) ** (1.0 / 3.0)
    # pad wide enough that the locals' lists lie inside the cloud
    pad = max(3, int(np.ceil((1.0 + skin) * (1.0 + hvar) * h0 + 0.4)))
    ns = side + 2 * pad
    g = (np.arange(ns) + 0.5)
    pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1)
    pos += 0.8 * (np.random.default_rng(seed).random(pos.shape) - 0.5)
    inner = np.all((pos > pad) & (pos < ns - pad), axis=0)
    pos = np.concatenate([pos[:, inner], pos[:, ~inner]], axis=1)
    nloc = int(inner.sum())
    # curve order within the local and the ghost parts (memory locality as in a run)
    o1 = curve_order(np.asfortranarray(pos[:, :nloc]))
    o2 = curve_order(np.asfortranarray(pos[:, nloc:])) + nloc
    pos = np.asfortranarray(pos[:, np.concatenate([o1, o2])])
    h = np.full(pos.shape[1], h0)
    if hvar > 0.0:
        h *= 1.0 + hvar * (2.0 * np.random.default_rng(3).random(h.size) - 1.0)
    rad = (1.0 + skin) * h
    tree = build_tree(pos, rad)
    off, idx = neighbours(tree, pos, rad, nloc)
    return pos, h, nloc, np.ascontiguousarray(off), np.ascontiguousarray(idx), tree


class _RefKernels:
    """gpmtree._kernels with the gradient-form hydro and the operators routed to the old kernels."""

    def __getattr__(self, name):
        if name in ("gpm_hydro_api", "gpm_operators_api", "gpm_hydro_conservative_api", "gpm_fit_api"):
            name = name.replace("_api", "_ref_api")
        return getattr(_k, name)


def step_rates(order: int, k: int, side: int, repeats: int, form: str = "gradient", old=None,
               extra: tuple = ()) -> tuple[list, list]:
    """Wall time per kdk step (16 steps with their rebuilds, as `gpmtree bench`), old and new
    kernels alternately on the same simulation (whose state advances: both see the same mix);
    old: the module whose kernels are the old ones (default: gpm_gpm_ref through _RefKernels)."""
    import gpmtree.kernels as kern
    from gpmtree.bench import _scene
    from gpmtree.driver import Simulation

    sim = Simulation(_scene(3, "gpm", order, k, side, [f"scheme.form={form}", *extra]))
    t = {False: [], True: []}
    for _ in range(repeats):
        for ref in (True, False):
            kern._k = (old if old is not None else _RefKernels()) if ref else _k
            t0 = time.perf_counter()
            for _ in range(16):
                sim.step(sim.timestep())
            t[ref].append((time.perf_counter() - t0) / 16)
    kern._k = _k
    return sim.p.nloc, t


def load_baseline(path: str):
    """Another build's extension module (e.g. the previous commit's gpmtree/_kernels*.so, copied
    aside), loaded beside gpmtree._kernels in this process; its gpm_gpm kernels then stand in for
    the gpm_gpm_ref ones, so that old and new are the same code but for the change being timed."""
    import importlib.machinery
    import importlib.util

    loader = importlib.machinery.ExtensionFileLoader("_kernels", path)
    spec = importlib.util.spec_from_file_location("_kernels", path, loader=loader)
    mod = importlib.util.module_from_spec(spec)
    loader.exec_module(mod)
    return mod


def same_steps(old, order: int, k: int, side: int, steps: int, extra: tuple) -> bool:
    """Step the same `gpmtree bench` scene with the old kernels (module old) and with this build's,
    and compare positions, velocities, internal energies and times exactly."""
    import gpmtree.kernels as kern
    from gpmtree.bench import _scene
    from gpmtree.driver import Simulation

    states = []
    for mod in (old, _k):
        kern._k = mod
        sim = Simulation(_scene(3, "gpm", order, k, side, list(extra)))
        for _ in range(steps):
            sim.step(sim.timestep())
        states.append([np.array(sim.p.pos), np.array(sim.p.vel), np.array(sim.p.u), np.array(sim.t)])
    kern._k = _k
    return all(np.array_equal(a, b) for a, b in zip(*states))


def reldiff(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    scale = np.max(np.abs(b)) if b.size else 1.0
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a - b)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--side", type=int, default=30, help="interior particles per side (30: 2.7e4)")
    ap.add_argument("--neighbours", type=int, default=45)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skin", type=float, default=0.1,
                    help="list radius (1 + skin) h (a run's smoothing.skin)")
    ap.add_argument("--hvar", type=float, default=0.0, help="relative spread of h (0: uniform h)")
    ap.add_argument("--orders", default="1,2")
    ap.add_argument("--step", action="store_true",
                    help="also the whole kdk step of `gpmtree bench` (32^3 pseudo-random, wall time)")
    ap.add_argument("--parts", default="fit,hydro,operators,conservative")
    ap.add_argument("--form", default="gradient", help="scheme.form of the --step runs")
    ap.add_argument("--step-side", type=int, default=32, help="particles per side of the --step runs")
    ap.add_argument("--step-set", action="append", default=[],
                    help="scene override of the --step runs (repeatable), e.g. smoothing.skin=0.3")
    ap.add_argument("--check-steps", type=int, default=0,
                    help="with --baseline: step the --step scene this many steps with either kernels "
                         "and report whether the states are bit-identical")
    ap.add_argument("--baseline", default="",
                    help="path of another build's _kernels*.so: its gpm_gpm kernels are the 'old' ones")
    args = ap.parse_args()

    dg = dgemm_rate()
    print(f"DGEMM 2000^3, one thread: {dg / 1e9:.1f} GFlop/s")
    pos, h, nloc, off, idx, tree = particles(args.side, args.neighbours, skin=args.skin, hvar=args.hvar)
    n = pos.shape[1]
    rng = np.random.default_rng(2)
    vel = np.asfortranarray(1e-2 * rng.standard_normal((3, n)))
    mass = 1.0 + 0.01 * rng.random(n)
    rho = 1.0 + 0.1 * rng.random(n)
    pres = 1.0 + 0.1 * rng.random(n)
    cs = np.sqrt(1.4 * pres / rho)
    fields = np.asfortranarray(np.vstack([pres, vel, rho]))   # ndim + 2 = 5 fields
    wc = weight_cut("gaussian_c0")
    alpha, beta, eps = 1.0, 2.0, 0.1

    # the conservative form: B of every particle (locals and the cloud around them, from the
    # old kernel, so both forms see the same B) and the symmetric lists of the locals
    bops, offs, idxs = {}, None, None
    if "conservative" in args.parts:
        offa, idxa = (np.ascontiguousarray(a) for a in neighbours(tree, pos, (1.0 + args.skin) * h, n))
        offs, idxs = (np.ascontiguousarray(a) for a in neighbours(tree, pos, (1.0 + args.skin) * h, nloc,
                                                                  mode="symmetric"))
        for o in map(int, args.orders.split(",")):
            bops[o] = _k.gpm_operators_ref_api(o, pos, mass, h, wc, offa, idxa, RCOND_MIN, nbasis(3, o))[0]
    nob = np.zeros((0, pos.shape[1]), order="F")  # no magnetic field (the kernels' nbf = 0)
    if args.baseline:
        kb = load_baseline(args.baseline)
        new_calls = _calls(_k, pos, vel, mass, rho, pres, cs, h, wc, bops, offs, idxs, off, idx, nloc, nob,
                           alpha, beta, eps, fields)
        old_calls = _calls(kb, pos, vel, mass, rho, pres, cs, h, wc, bops, offs, idxs, off, idx, nloc, nob,
                           alpha, beta, eps, fields)
        calls = {p: (lambda o, ref, p=p: (old_calls if ref else new_calls)[p](o)) for p in new_calls}
    else:
        calls = _ref_calls(pos, vel, mass, rho, pres, cs, h, wc, bops, offs, idxs, off, idx, nloc, nob,
                           alpha, beta, eps, fields)
    _time(calls, args, nloc, n, off, dg)
    if args.check_steps and args.baseline:
        for order in map(int, args.orders.split(",")):
            same = same_steps(load_baseline(args.baseline), order, args.neighbours, args.step_side,
                              args.check_steps, (f"scheme.form={args.form}", *args.step_set))
            print(f"3-D order {order} {args.form}: {args.check_steps} kdk steps "
                  f"{'bit-identical' if same else 'DIFFER'} with the old kernels", flush=True)
    if args.step:
        for order in map(int, args.orders.split(",")):
            n_, t = step_rates(order, args.neighbours, args.step_side, max(2, args.repeats // 2), args.form,
                               load_baseline(args.baseline) if args.baseline else None, tuple(args.step_set))
            old, new = (n_ / float(np.median(t[r])) for r in (True, False))
            bo, bn = (n_ / float(np.min(t[r])) for r in (True, False))
            print(f"3-D order {order} {args.form} kdk step (wall, {n_} particles, {args.neighbours} nb)  median old {old:.3g}/s new {new:.3g}/s "
                  f"speed-up {new / old:.2f}; best old {bo:.3g}/s new {bn:.3g}/s speed-up {bn / bo:.2f}", flush=True)


def _nomhd(out):  # the new kernels' outputs without db, divb: the old kernels' order
    return out[:4] + out[6:]


def _calls(km, pos, vel, mass, rho, pres, cs, h, wc, bops, offs, idxs, off, idx, nloc, nob, alpha, beta, eps,
           fields) -> dict:
    """The four timed calls of one build's gpm_gpm kernels (module km), by order."""
    # no field, no balance (and, in builds that have it, no reconstructed viscosity's gradv)
    none_cons = (nob,) * (3 if "gv" in (km.gpm_hydro_conservative_api.__doc__ or "") else 2)
    no_grad = (nob,) if "grad" in (km.gpm_operators_api.__doc__ or "") else ()   # no gradients
    return {
        "conservative": lambda o: _nomhd(km.gpm_hydro_conservative_api(
            o, pos, vel, mass, rho, pres, cs, h, wc, bops[o], *none_cons, offs, idxs, alpha, beta, eps, nloc=nloc)),
        "fit": lambda o: km.gpm_fit_api(o, pos, mass, h, wc, fields, off, idx, RCOND_MIN, nloc=nloc),
        "hydro": lambda o: _nomhd(km.gpm_hydro_api(o, pos, vel, mass, rho, pres, cs, h, wc, nob, off, idx, alpha,
                                                   beta, eps, RCOND_MIN, 0.0, 0.0, 0, 0.0, nloc=nloc)),
        "operators": lambda o: km.gpm_operators_api(o, pos, mass, h, wc, off, idx, RCOND_MIN, nbasis(3, o),
                                                    *no_grad, nloc=nloc)[:3],
    }


def _ref_calls(pos, vel, mass, rho, pres, cs, h, wc, bops, offs, idxs, off, idx, nloc, nob, alpha, beta, eps,
               fields) -> dict:
    """The four timed calls, new (gpm_gpm) or old (gpm_gpm_ref) by the flag ref."""
    return {
        "conservative": lambda o, ref: _k.gpm_hydro_conservative_ref_api(
            o, pos, vel, mass, rho, pres, cs, h, wc, bops[o], offs, idxs, alpha, beta, eps, nloc=nloc) if ref else
        _nomhd(_k.gpm_hydro_conservative_api(o, pos, vel, mass, rho, pres, cs, h, wc, bops[o], nob, nob, nob, offs, idxs,
                                             alpha, beta, eps, nloc=nloc)),
        "fit": lambda o, ref: (_k.gpm_fit_ref_api if ref else _k.gpm_fit_api)(
            o, pos, mass, h, wc, fields, off, idx, RCOND_MIN, nloc=nloc),
        "hydro": lambda o, ref: _k.gpm_hydro_ref_api(
            o, pos, vel, mass, rho, pres, cs, h, wc, off, idx, alpha, beta, eps, RCOND_MIN, nloc=nloc) if ref else
        _nomhd(_k.gpm_hydro_api(o, pos, vel, mass, rho, pres, cs, h, wc, nob, off, idx, alpha, beta, eps, RCOND_MIN,
                                0.0, 0.0, 0, 0.0, nloc=nloc)),
        "operators": lambda o, ref: _k.gpm_operators_ref_api(
            o, pos, mass, h, wc, off, idx, RCOND_MIN, nbasis(3, o), nloc=nloc) if ref else
        _k.gpm_operators_api(o, pos, mass, h, wc, off, idx, RCOND_MIN, nbasis(3, o), nob, nloc=nloc)[:3],
    }


def _time(calls: dict, args, nloc: int, n: int, off, dg: float) -> None:
    """Time the calls old and new alternately and print one line per order and part."""
    nn = None
    for order in map(int, args.orders.split(",")):
        for part in args.parts.split(","):
            f = calls[part]
            out_new, out_old = f(order, False), f(order, True)
            if nn is None:
                nn = float(np.mean(calls["hydro"](1, False)[6]))
                print(f"{nloc} local particles of {n}; mean neighbours inside h {nn:.1f} (self excluded); "
                      f"row length {np.mean(np.diff(off)):.1f}")
            diff = max(reldiff(a, b) for a, b in zip(out_new, out_old))
            same = all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(out_new, out_old))
            t = {False: [], True: []}
            for _ in range(args.repeats):
                for ref in (True, False):
                    t0 = time.thread_time()
                    f(order, ref)
                    t[ref].append(time.thread_time() - t0)
            flops = fit_flops(3, order, nn + 1) * nloc
            line = [f"3-D order {order} {part:12s}"]
            for ref, name in ((True, "old"), (False, "new")):
                ts = np.array(t[ref])
                tm = float(np.median(ts))
                line.append(f"{name} {nloc / tm:.3g}/s [{nloc / ts.max():.3g}-{nloc / ts.min():.3g}] "
                            f"{flops / tm / 1e9:.2f} GF/s {100 * flops / tm / dg:.1f}%")
            line.append(f"speed-up median {np.median(t[True]) / np.median(t[False]):.2f} "
                        f"best {np.min(t[True]) / np.min(t[False]):.2f}  max rel diff {diff:.1e}"
                        f" ({'bit-identical' if same else 'bits differ'})")
            print("  ".join(line), flush=True)


if __name__ == "__main__":
    main()
