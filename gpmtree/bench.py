"""``gpmtree bench``: the benchmark suite (issue "Speed against accuracy").

Measures, on this machine and in this run (numbers only from here, never from timed tests):
  * particle-updates per second per core for one force evaluation and for one full step
    (16 steps including one tree rebuild, amortised): GPM order 1 and 2 and reference SPH,
    2-D and 3-D, at 16, 32, 45 and 64 neighbours, on pseudo-random lattices;
  * tree build and neighbour search time against N, with the fitted growth exponent;
  * the share of a 3-D step at ~1e5 particles spent in the force kernel, the EOS/density
    pass, the ghost refresh, the rebuild (tree, lists, halo) and the rest (Python);
  * a yardstick: this machine's one-core DGEMM rate (numpy, 1000^3, one BLAS thread), and the
    GPM fits' floating-point rate as a fraction of it (flops counted from the fit sizes);
  * `-n 1` against `-n 2` on the same 3-D problem.
Medians over repeats with the min-max spread.  Writes bench.json and bench.csv into --out.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RUNS = Path(__file__).resolve().parent / "runs"


def _runs_dir() -> Path:
    here = Path.cwd() / "runs"
    return here if (here / "hydro").is_dir() else RUNS


def _median(ts: list[float]) -> dict:
    return {"median": float(np.median(ts)), "min": float(np.min(ts)), "max": float(np.max(ts))}


def _scene(dim: int, scheme: str, order: int, neighbours: int, n_side: int, extra=()):
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    base = "hydro/soundwave_2d.toml" if dim == 2 else "hydro/fig5_gpm.toml"
    box = ",".join(["1.0"] * dim)
    ns = ",".join([str(n_side)] * dim)
    ov = [f"domain.box=[{box}]", f"particles.n=[{ns}]", "particles.arrangement=pseudorandom",
          "smoothing.mode=neighbours", f"smoothing.neighbours={neighbours}", "smoothing.skin=0.1",
          f"scheme.name={scheme}", f"scheme.order={order if scheme == 'gpm' else 1}", "time.integrator=kdk",
          "time.cfl=0.1", "time.t_end=100.0", "output.times=[]", "output.plots=false",
          "physics.alpha=0.05", "physics.beta=0.1", *extra]
    return load_scene(_runs_dir() / base, ov, problem_schema=problem_schema)


def fit_flops(ndim: int, order: int, nn: float) -> float:
    """Floating-point operations of one GPM hydro fit (moments, factorisation, solves)."""
    from gpmtree.kernels import nbasis

    nb, nf = nbasis(ndim, order), ndim + 2
    return nn * (nb * (nb + 1) + 2 * nb * nf + 3 * nb) + nb**3 / 3 + 2 * nf * nb * nb


def kernel_rows(quick: bool) -> list[dict]:
    from gpmtree.driver import Simulation

    rows = []
    sides = {2: 64 if quick else 128, 3: 20 if quick else 32}
    for dim in (2, 3):
        for scheme, order, form in (("gpm", 1, "gradient"), ("gpm", 2, "gradient"), ("gpm", 1, "conservative"),
                                    ("sph", 1, "")):
            for k in (16, 32, 45, 64):
                extra = [f"scheme.form={form}"] if scheme == "gpm" else []
                sim = Simulation(_scene(dim, scheme, order, k, sides[dim], extra))
                n = sim.p.nloc
                reps = 3 if quick else 5
                t_eval = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    sim.evaluate()
                    t_eval.append(time.perf_counter() - t0)
                t_kern = []
                for _ in range(reps):
                    t0 = time.perf_counter()
                    sim.scheme.rates(sim.p, sim.nl, sim.phys)
                    t_kern.append(time.perf_counter() - t0)
                t_step = []
                for _ in range(2 if quick else 3):
                    t0 = time.perf_counter()
                    for _ in range(16):
                        sim.step(sim.timestep())
                    t_step.append((time.perf_counter() - t0) / 16)
                nn = float(np.mean(sim.rates.nneigh)) if sim.rates.nneigh is not None else float(k)
                # the conservative form's kernel excludes its operators (prepare); its evaluation includes them
                label = scheme if scheme == "sph" else f"gpm{order}" + ("c" if form == "conservative" else "")
                row = {"dim": dim, "scheme": label, "neighbours": k,
                       "measured_neighbours": nn, "particles": n,
                       "evaluation_updates_per_s": n / float(np.median(t_eval)),
                       "kernel_updates_per_s": n / float(np.median(t_kern)),
                       "step_updates_per_s": n / float(np.median(t_step)),
                       "evaluation_s": _median(t_eval), "kernel_s": _median(t_kern), "step_s": _median(t_step)}
                if scheme == "gpm" and form == "gradient":
                    row["fit_gflops"] = fit_flops(dim, order, nn + 1) * n / float(np.median(t_kern)) / 1e9
                rows.append(row)
                print(f"  {dim}-D {row['scheme']:5s} k={k:2d}: step {row['step_updates_per_s']:.3g}/s, "
                      f"evaluation {row['evaluation_updates_per_s']:.3g}/s", flush=True)
    return rows


def _mhd_scene(n_side: int, neighbours: int, scheme: str, form: str):
    """3-D pseudo-random uniform magnetized state (runs/mhd/uniform_field.toml in 3-D), as _scene."""
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    ns = ",".join([str(n_side)] * 3)
    ov = ["domain.dim=3", "domain.box=[1.0,1.0,1.0]", "domain.periodic=[true,true,true]", f"particles.n=[{ns}]",
          "particles.arrangement=pseudorandom", "smoothing.mode=neighbours", f"smoothing.neighbours={neighbours}",
          "smoothing.skin=0.1", f"scheme.name={scheme}", f"scheme.order={2 if scheme == 'gpm' else 1}",
          "time.integrator=kdk", "time.cfl=0.1", "time.t_end=100.0", "output.times=[]", "output.plots=false",
          "physics.alpha=0.05", "physics.beta=0.1", *([f"scheme.form={form}"] if scheme == "gpm" else [])]
    return load_scene(_runs_dir() / "mhd/uniform_field.toml", ov, problem_schema=problem_schema)


def _step_rate(sim, steps: int, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(steps):
            sim.step(sim.timestep())
        ts.append((time.perf_counter() - t0) / steps)
    return sim.p.nloc / float(np.median(ts))


def mhd_rows(quick: bool) -> list[dict]:
    """The MHD step against the hydro step of the same particles: 3-D, 45 neighbours, GPM
    order 2 in both forms and the reference SPH/SPMHD (issue "MHD": MHD >= 70 % of hydro)."""
    from gpmtree.driver import Simulation

    side = 20 if quick else 32
    rows = []
    for scheme, form in (("gpm", "gradient"), ("gpm", "conservative"), ("sph", "")):
        extra = [f"scheme.form={form}"] if scheme == "gpm" else []
        hyd = Simulation(_scene(3, scheme, 2, 45, side, extra))
        mhd = Simulation(_mhd_scene(side, 45, scheme, form))
        steps, reps = (8, 2) if quick else (16, 3)
        rh, rm = _step_rate(hyd, steps, reps), _step_rate(mhd, steps, reps)
        label = scheme if scheme == "sph" else f"gpm2{'c' if form == 'conservative' else ''}"
        rows.append({"scheme": label, "particles": mhd.p.nloc, "hydro_step_updates_per_s": rh,
                     "mhd_step_updates_per_s": rm, "mhd_over_hydro": rm / rh})
        print(f"  3-D {label:5s} k=45: hydro {rh:.3g}/s, MHD {rm:.3g}/s ({rm / rh:.0%})", flush=True)
    return rows


def tree_rows(quick: bool) -> tuple[list[dict], dict]:
    from gpmtree.tree import SearchBuffers, build_tree, curve_order, neighbours

    sizes = [1e4, 1e5] if quick else [1e4, 3e4, 1e5, 3e5, 1e6]
    rows = []
    rng = np.random.default_rng(0)
    for n in map(int, sizes):
        pos = rng.uniform(size=(3, n))
        pos = np.asfortranarray(pos[:, curve_order(np.asfortranarray(pos))])
        rad = np.full(n, (45 * 3 / (4 * np.pi * n)) ** (1 / 3))
        buf, tree = SearchBuffers(), None
        tb, ts = [], []
        for _ in range(3):
            t0 = time.perf_counter()
            tree = build_tree(pos, rad, reuse=tree)
            t1 = time.perf_counter()
            neighbours(tree, pos, rad, n, buffers=buf)
            ts.append(time.perf_counter() - t1)
            tb.append(t1 - t0)
        rows.append({"particles": n, "build_s": _median(tb), "search_s": _median(ts)})
    ln = np.log([r["particles"] for r in rows])
    fit = {k: float(np.polyfit(ln, np.log([r[f"{k}_s"]["median"] for r in rows]), 1)[0]) for k in ("build", "search")}
    return rows, fit


def step_shares(quick: bool) -> dict:
    from gpmtree.driver import Simulation

    sim = Simulation(_scene(3, "gpm", 1, 45, 30 if quick else 46))
    w0 = dict(sim.counters.wall)
    t0 = time.perf_counter()
    for _ in range(32):
        sim.step(sim.timestep())
    total = time.perf_counter() - t0
    w = {k: sim.counters.wall[k] - w0[k] for k in w0}
    parts = {"kernel": w["kernel"], "eos_density": w["prepare"], "halo_refresh": w["halo_refresh"],
             "rebuild": w["rebuild"]}
    parts["python_rest"] = total - sum(parts.values())
    return {"particles": sim.p.nloc, "steps": 32, "total_s": total, **{f"share_{k}": v / total for k, v in parts.items()}}


def dgemm_rate(n: int = 2000, repeats: int = 5) -> float:
    """One-core numpy DGEMM, flop/s: the best of ``repeats`` n^3 products in a subprocess with one
    BLAS thread (the peak, least disturbed on a shared machine; 2000^3 reads higher than 1000^3
    here: about 73 against 50 GFlop/s)."""
    code = ("import numpy as np, time\n"
            f"a = np.random.default_rng(0).random(({n}, {n})); b = a.copy(); a @ b\n"
            "ts = []\n"
            f"for _ in range({repeats}):\n"
            "    t = time.perf_counter(); a @ b; ts.append(time.perf_counter() - t)\n"
            f"print(2.0 * {n}**3 / np.min(ts))\n")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    return float(out.stdout.strip())


def lattice_for(n: float) -> list[int]:
    """Isotropic lattice of about n particles in the fig. 5 box 1 x 0.25 x 0.25."""
    nx = max(4, int(round((16 * n) ** (1 / 3))))
    nx -= nx % 4
    return [nx, nx // 4, nx // 4]


def run_scene_command(scene: Path, overrides: list[str], ranks: int = 1, mpirun: bool | None = None,
                      mpi_args: tuple[str, ...] = ()) -> tuple[dict, float]:
    """``python -m gpmtree run SCENE --set ...`` as a command in a temporary folder, under
    ``mpirun -n RANKS --oversubscribe MPI_ARGS`` (mpirun None: where mpirun exists and ranks > 1),
    one thread per rank, as root where need be: its metrics.json and the whole command's wall
    time (start-up and set-up included)."""
    import shutil

    if mpirun is None:
        mpirun = ranks > 1 and shutil.which("mpirun") is not None
    env = dict(os.environ, PYTHONSAFEPATH="1", OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMP_NUM_THREADS="1")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "gpmtree", "run", str(scene), "--quiet", "--out", tmp, "--overwrite",
               *[a for o in overrides for a in ("--set", o)]]
        if mpirun:
            cmd = ["mpirun", "-n", str(ranks), "--oversubscribe", *mpi_args, *cmd]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        return json.loads((Path(tmp) / "metrics.json").read_text()), wall


def mpi_rows(quick: bool, lattices: list[list[int]] | None = None, steps: int = 32) -> list[dict]:
    """Step-loop wall time (set-up excluded) of the fig. 5 scene on 1 and 2 ranks (mpirun), with
    the halo bytes per evaluation, bytes migrated per rebuild and the load imbalance."""
    import shutil

    if shutil.which("mpirun") is None:
        return []
    if lattices is None:
        lattices = [lattice_for(5e4)] if quick else [lattice_for(1e5), lattice_for(1e6)]
    rows = []
    for lat in lattices:
        sets = [f"particles.n=[{lat[0]},{lat[1]},{lat[2]}]", f"time.max_steps={steps}", "time.t_end=1.0",
                "output.times=[]", "output.plots=false", "time.integrator=kdk", "time.cfl=0.1"]
        m1, m2 = (run_scene_command(_runs_dir() / "hydro/fig5_gpm.toml", sets, np_, mpirun=True,
                                    mpi_args=("--bind-to", "core"))[0] for np_ in (1, 2))
        counts = m2["local_particles_per_rank"]
        rows.append({"particles": m1["particles"], "steps": m1["steps"], "wall_1_s": m1["wall_time_s"],
                     "wall_2_s": m2["wall_time_s"], "speedup": m1["wall_time_s"] / m2["wall_time_s"],
                     "updates_per_s_1": m1["particle_updates_per_s"], "updates_per_s_2": m2["particle_updates_per_s"],
                     "halo_bytes_per_evaluation": m2["halo_bytes_per_refresh"],
                     "migrated_bytes_per_rebuild": m2["migrated_bytes"] / max(m2["rebuilds"], 1),
                     "ghosts_1": m1["ghosts"], "ghosts_2": m2["ghosts"],
                     "imbalance": max(counts) / (sum(counts) / len(counts)),
                     "breakdown_1": m1["wall_breakdown_s"], "breakdown_2": m2["wall_breakdown_s"]})
        print(f"  -n 2 vs -n 1 at {m1['particles']}: speed-up {rows[-1]['speedup']:.2f}", flush=True)
    return rows


def run_bench(out: Path, quick: bool = False, only: str = "kernels,tree,shares,dgemm,mhd,mpi") -> dict:
    out.mkdir(parents=True, exist_ok=True)
    parts = set(only.split(","))
    res: dict = {"quick": quick}
    if "dgemm" in parts:
        res["dgemm_flops_per_core"] = dgemm_rate()
        print(f"DGEMM (1 core): {res['dgemm_flops_per_core'] / 1e9:.2f} GFlop/s", flush=True)
    if "kernels" in parts:
        print("kernels:", flush=True)
        res["kernels"] = kernel_rows(quick)
        if "dgemm_flops_per_core" in res:
            for r in res["kernels"]:
                if "fit_gflops" in r:
                    r["fit_fraction_of_dgemm"] = r["fit_gflops"] * 1e9 / res["dgemm_flops_per_core"]
        with (out / "bench.csv").open("w", newline="") as f:
            keys = [k for k in res["kernels"][0] if not isinstance(res["kernels"][0][k], dict)] + ["fit_gflops",
                                                                                                 "fit_fraction_of_dgemm"]
            w = csv.DictWriter(f, fieldnames=list(dict.fromkeys(keys)), extrasaction="ignore")
            w.writeheader()
            w.writerows(res["kernels"])
    if "tree" in parts:
        rows, fit = tree_rows(quick)
        res["tree"] = {"rows": rows, "growth_exponent": fit}
        print(f"tree: growth exponents build {fit['build']:.3f}, search {fit['search']:.3f}", flush=True)
    if "shares" in parts:
        res["step_shares"] = step_shares(quick)
        print("step shares: " + ", ".join(f"{k[6:]} {v:.1%}" for k, v in res["step_shares"].items()
                                          if k.startswith("share_")), flush=True)
    if "mhd" in parts:
        print("MHD step:", flush=True)
        res["mhd"] = mhd_rows(quick)
    if "mpi" in parts:
        res["mpi"] = mpi_rows(quick)
    (out / "bench.json").write_text(json.dumps(res, indent=2))
    return res
