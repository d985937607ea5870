"""Command line: ``python -m gpmtree {run,list} ...`` (also the ``gpmtree`` console script).

Errors in the user's input are one line on stderr naming the file, key and value, exit 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from gpmtree import __version__

RUNS_ENV = "GPMTREE_RUNS"
DEFAULT_SCENE = "hydro/soundwave_2d.toml"


class UsageError(Exception):
    """A problem with the user's input: printed as one line, exit status 2."""


def runs_dir() -> Path:
    """Scenes folder: $GPMTREE_RUNS, else ./runs, else the copy installed with the package."""
    env = os.environ.get(RUNS_ENV)
    if env:
        return Path(env)
    here = Path.cwd() / "runs"
    if here.is_dir():
        return here
    return Path(__file__).resolve().parent / "runs"


def resolve_scene(name: str | None) -> Path:
    if name is None:
        return runs_dir() / DEFAULT_SCENE
    p = Path(name)
    if p.exists():
        return p
    for cand in (runs_dir() / name, runs_dir() / f"{name}.toml"):
        if cand.exists():
            return cand
    raise UsageError(f"{name}: no such scene file (looked here and in {runs_dir()})")


def cmd_list(args: argparse.Namespace) -> int:
    from gpmtree.scene import SceneError, describe

    root = runs_dir()
    files = sorted(root.rglob("*.toml"))
    if not files:
        raise UsageError(f"{root}: no scene files found")
    width = max(len(str(f.relative_to(root))) for f in files)
    for f in files:
        try:
            desc = describe(f)
        except SceneError as e:
            desc = f"(invalid: {e})"
        print(f"{str(f.relative_to(root)):<{width}}  {desc}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from gpmtree.driver import Simulation
    from gpmtree.log import setup_logging
    from gpmtree.parallel import get_comm
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    if args.restart is not None:
        raise UsageError(f"--restart {args.restart}: checkpoint/restart is not implemented in this version")
    comm = get_comm()
    log = setup_logging(comm.rank, comm.size, args.verbose)
    path = resolve_scene(args.scene)
    scene = load_scene(path, args.set or (), problem_schema=problem_schema)
    out = Path(args.out) if args.out else Path("out") / path.stem
    if comm.is_root:
        out.mkdir(parents=True, exist_ok=True)
    comm.barrier()
    log.info("gpmtree %s: scene %s -> %s (%d rank%s)", __version__, path, out, comm.size, "s" if comm.size > 1 else "")

    def _go() -> int:
        sim = Simulation(scene, comm, out)
        log.info("%d particles (%d ghosts), %s order %d, %s, %d-D", sim.p.nloc, sim.p.nghost, sim.scheme.name,
                 sim.scheme.order, scene["time"]["integrator"], sim.p.ndim)
        metrics = sim.run(progress=not args.quiet)
        written = sim.finish(metrics)
        errs = ", ".join(f"{k} = {v:.4g}" for k, v in metrics["errors"].items())
        log.info("done: t = %.6g in %d steps, %.2f s, %.3g particle-updates/s", metrics["t_end"], metrics["steps"],
                 metrics["wall_time_s"], metrics["particle_updates_per_s"])
        log.info("errors: %s", errs)
        cons = ", ".join(f"{k} = {v:.3g}" for k, v in metrics["conservation"].items())
        log.info("conservation: %s", cons)
        for w in written:
            log.info("wrote %s", w)
        return 0

    return comm.abort_on_error(_go)


def cmd_bench(args: argparse.Namespace) -> int:
    from gpmtree.bench import run_bench

    run_bench(Path(args.out), quick=args.quick, only=args.only)
    print(f"wrote {Path(args.out) / 'bench.json'} and bench.csv")
    return 0


def cmd_charts(args: argparse.Namespace) -> int:
    from gpmtree.analysis.charts import make_charts

    res = make_charts(Path(args.out), quick=args.quick)
    for name, who in res.items():
        print(f"{name}: fastest to the common error level: {who}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="gpmtree", description="Gradient Particle MHD on a Barnes-Hut tree")
    ap.add_argument("--version", action="version", version=f"gpmtree {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scene file", description="Run a scene (default: the 2-D linear sound wave).")
    r.add_argument("scene", nargs="?", help=f"scene file or name under runs/ (default: {DEFAULT_SCENE})")
    r.add_argument("--out", help="output folder (default: out/<scene name>)")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a scene key (repeatable)")
    r.add_argument("--restart", metavar="CHECKPOINT", help="restart from an HDF5 checkpoint (not yet available)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    r.set_defaults(func=cmd_run)
    b = sub.add_parser("bench", help="run the benchmark suite",
                       description="Kernel, step, tree, share, DGEMM and MPI benchmarks (issue 'Speed against accuracy').")
    b.add_argument("--out", default="reports/bench", help="output folder (default: reports/bench)")
    b.add_argument("--quick", action="store_true", help="small sizes, few repeats (smoke run)")
    b.add_argument("--only", default="kernels,tree,shares,dgemm,mpi", help="comma-separated parts to run")
    b.set_defaults(func=cmd_bench)
    c = sub.add_parser("charts", help="work-precision charts",
                       description="Error against wall time and particle count over resolution ladders.")
    c.add_argument("--out", default="reports/charts", help="output folder (default: reports/charts)")
    c.add_argument("--quick", action="store_true", help="two rungs per ladder (smoke run)")
    c.set_defaults(func=cmd_charts)
    ls = sub.add_parser("list", help="list the scenes in runs/", description="List scene files and their descriptions.")
    ls.set_defaults(func=cmd_list)
    return ap


def main(argv: list[str] | None = None) -> int:
    from gpmtree.scene import SceneError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (UsageError, SceneError) as e:
        print(f"gpmtree: error: {e}", file=sys.stderr)
        return 2
    except FloatingPointError as e:  # the run went unstable: say where, keep what was written
        print(f"gpmtree: run failed: {e}", file=sys.stderr)
        return 3


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
