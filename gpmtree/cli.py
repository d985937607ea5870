"""Command line: ``python -m gpmtree {run,list,bench,charts} ...`` (also the ``gpmtree`` script).

Every error that ends a run (:class:`gpmtree.errors.GpmtreeError`, the scene's SceneError
included) is one line on stderr and its exit status: ``gpmtree: error: ...`` for bad input
(scene, override, output folder, checkpoint; 2), ``gpmtree: run failed: ...`` for an
instability (3), ``gpmtree: interrupted: ...`` for SIGTERM / SIGINT (128 + signal).  Ctrl-C
outside the run loop: one line, 130.  ``--debug`` adds the traceback.  Under ``mpirun`` only
rank 0 prints, and every rank exits with the same status after MPI is finalised (no
``MPI_Abort`` for these errors; Open MPI's mpirun still adds its own note that a process
"returned a non-zero exit code", which no program can suppress without also losing the
status).  Any other exception on a multi-rank job aborts it (one rank could not tell the
others).
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import traceback
from pathlib import Path

from gpmtree import __version__
from gpmtree.errors import CheckpointError, GpmtreeError, InputError, InstabilityError, Interrupted

RUNS_ENV = "GPMTREE_RUNS"
DEFAULT_SCENE = "hydro/soundwave_2d.toml"


class UsageError(InputError):
    """A problem with the command line: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as one-line UsageErrors (argparse prints the usage, then the
    error, on several lines)."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")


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
    """Each scene with its description, or "(invalid: reason)" when it would not run: the scene
    is validated in full, with the pre-run checks that need no particles (counts, memory,
    neighbours; not the initial state)."""
    from gpmtree.checks import check_counts, check_neighbours
    from gpmtree.problems import get_problem, problem_schema
    from gpmtree.scene import describe, load_scene

    root = runs_dir()
    files = sorted(root.rglob("*.toml"))
    if not files:
        raise UsageError(f"{root}: no scene files found")
    width = max(len(str(f.relative_to(root))) for f in files)
    for f in files:
        try:
            desc = describe(f)
            scene = load_scene(f, problem_schema=problem_schema)
            n = check_counts(scene, 1, int(get_problem(scene["meta"]["problem"]).count(scene)))
            check_neighbours(scene, n)
        except InputError as e:
            desc = f"(invalid: {e})"
        print(f"{str(f.relative_to(root)):<{width}}  {desc}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from gpmtree.log import setup_logging
    from gpmtree.parallel import get_comm

    if args.restart is not None and args.scene is not None:
        raise UsageError(f"run {args.scene} --restart {args.restart}: give a scene or --restart "
                         f"CHECKPOINT, not both (a restart takes its scene from the checkpoint; "
                         f"change keys with --set)")
    comm = get_comm()
    log = setup_logging(comm.rank, comm.size, args.verbose)
    return _collective(comm, lambda: _run(args, comm, log))


def _run(args: argparse.Namespace, comm, log) -> int:
    """The run on every rank: checks, output folder, simulation, outputs."""
    from gpmtree.checks import check_run, on_root
    from gpmtree.io.rundir import check_restart_overwrite, prepare_outdir
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    overrides = tuple(args.set or ())
    if args.restart is not None:
        ckpt = Path(args.restart)
        if ckpt.is_dir():
            raise CheckpointError(f"--restart {ckpt}: is a folder, not a checkpoint file")
        if not ckpt.exists() and not any(ckpt.parent.glob(f"{glob.escape(ckpt.name)}.*")):
            # (a checkpoint written one file per rank may be named by its common stem)
            raise CheckpointError(f"--restart {ckpt}: no such checkpoint file")
        out = Path(args.out) if args.out else ckpt.parent
        check_restart_overwrite(out, args.overwrite, ckpt)
        from gpmtree.driver import Simulation

        if not hasattr(Simulation, "from_checkpoint"):
            raise CheckpointError(f"--restart {ckpt}: this build of gpmtree cannot restart yet")
        # reads (and checks) the checkpoint before the folder is touched: a bad checkpoint
        # never costs the files --overwrite would remove
        sim = Simulation.from_checkpoint(ckpt, comm=comm, outdir=out, overrides=overrides)
        scene = sim.scene
        plot = f"{scene['meta']['problem']}.png"
        prepared = on_root(comm, lambda: prepare_outdir(out, args.overwrite, restart_from=ckpt,
                                                        plot_name=plot))
        log.info("gpmtree %s: restart from %s -> %s (%d rank%s)", __version__, ckpt, out, comm.size,
                 "s" if comm.size > 1 else "")
    else:
        path = resolve_scene(args.scene)
        scene = load_scene(path, overrides, problem_schema=problem_schema)
        out = Path(args.out) if args.out else Path("out") / path.stem
        check_run(scene, comm)
        plot = f"{scene['meta']['problem']}.png"
        prepared = on_root(comm, lambda: prepare_outdir(out, args.overwrite, plot_name=plot))
        log.info("gpmtree %s: scene %s -> %s (%d rank%s)", __version__, path, out, comm.size,
                 "s" if comm.size > 1 else "")
        sim = None
    if prepared.removed:
        log.info("--overwrite: removed %d file(s) of an earlier run from %s: %s",
                 len(prepared.removed), out, ", ".join(prepared.removed))
    if sim is None:
        from gpmtree.driver import Simulation    # after the checks: a refusal needs no kernels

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


def _collective(comm, fn) -> int:
    """Run fn on every rank.  A GpmtreeError is raised by every rank together (the checks and
    the driver agree before raising), so it propagates to main() on each rank and the job ends
    with its status; anything else on a multi-rank job aborts all ranks (Comm.abort_on_error),
    since the other ranks may be waiting in a collective."""
    caught: list[GpmtreeError] = []

    def guarded() -> int:
        try:
            return fn()
        except GpmtreeError as exc:
            caught.append(exc)
            return 0

    status = comm.abort_on_error(guarded)
    if caught:
        raise caught[0]
    return status


def cmd_bench(args: argparse.Namespace) -> int:
    from gpmtree.bench import run_bench

    run_bench(Path(args.out), quick=args.quick, only=args.only)
    print(f"wrote {Path(args.out) / 'bench.json'} and bench.csv")
    return 0


def cmd_charts(args: argparse.Namespace) -> int:
    from gpmtree.analysis.charts import make_charts

    res = make_charts(Path(args.out), quick=args.quick, only=args.only)
    for name, who in res.items():
        print(f"{name}: fastest to the common error level: {who}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="gpmtree", description="Gradient Particle MHD on a Barnes-Hut tree")
    ap.add_argument("--version", action="version", version=f"gpmtree {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scene file", description="Run a scene (default: the 2-D linear sound wave).")
    r.add_argument("scene", nargs="?", help=f"scene file or name under runs/ (default: {DEFAULT_SCENE})")
    r.add_argument("--out", help="output folder (default: out/<scene name>)")
    r.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE", help="override a scene key (repeatable)")
    r.add_argument("--restart", metavar="CHECKPOINT",
                   help="continue from an HDF5 checkpoint (no SCENE then: the scene is the checkpoint's; "
                        "--out defaults to the checkpoint's folder)")
    r.add_argument("--overwrite", action="store_true",
                   help="remove an earlier run's outputs from --out first (snapshots, checkpoints, metrics.json, "
                        "conservation.csv, crash dumps, the plot); without it such a folder is refused")
    r.add_argument("--debug", action="store_true", help="print the traceback of an error as well")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    r.set_defaults(func=cmd_run)
    b = sub.add_parser("bench", help="run the benchmark suite",
                       description="Kernel, step, tree, share, DGEMM and MPI benchmarks (issue 'Speed against accuracy').")
    b.add_argument("--out", default="reports/bench", help="output folder (default: reports/bench)")
    b.add_argument("--quick", action="store_true", help="small sizes, few repeats (smoke run)")
    b.add_argument("--only", default="kernels,tree,shares,dgemm,mhd,mpi", help="comma-separated parts to run")
    b.set_defaults(func=cmd_bench)
    c = sub.add_parser("charts", help="work-precision charts",
                       description="Error against wall time and particle count over resolution ladders.")
    c.add_argument("--out", default="reports/charts", help="output folder (default: reports/charts)")
    c.add_argument("--quick", action="store_true", help="two rungs per ladder (smoke run)")
    c.add_argument("--only", default="soundwave,sod,sod_3d,soundwave_3d,mhd_wave,vortex,collapse",
                   help="comma-separated charts to draw")
    c.set_defaults(func=cmd_charts)
    ls = sub.add_parser("list", help="list the scenes in runs/", description="List scene files and their descriptions.")
    ls.set_defaults(func=cmd_list)
    return ap


def _rank_from_env() -> int:
    """This process's MPI rank from the launcher's environment (0 when not under mpirun), known
    before (and without) initialising MPI."""
    for key in ("OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK"):
        value = os.environ.get(key, "")
        if value.isdigit():
            return int(value)
    return 0


def _one_line(text: str) -> str:
    return " ".join(str(text).split("\n")).strip()


def _fail(kind: str, message: str, status: int, debug: bool) -> int:
    """Print ``gpmtree: kind: message`` (rank 0 only), with the traceback under --debug."""
    if _rank_from_env() == 0:
        if debug:
            traceback.print_exc()
        print(f"gpmtree: {kind}: {_one_line(message)}", file=sys.stderr)
        sys.stderr.flush()
    return status


def main(argv: list[str] | None = None) -> int:
    debug = "--debug" in (sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
        debug = bool(getattr(args, "debug", False))
        return int(args.func(args))
    except InstabilityError as e:
        return _fail("run failed", str(e), e.exit_status, debug)
    except Interrupted as e:
        return _fail("interrupted", str(e), e.exit_status, debug)
    except GpmtreeError as e:  # InputError, CheckpointError, SceneError, UsageError
        return _fail("error", str(e), e.exit_status, debug)
    except FloatingPointError as e:  # the run went unstable: say where, keep what was written
        return _fail("run failed", str(e), InstabilityError.exit_status, debug)
    except KeyboardInterrupt:
        return _fail("interrupted", "Ctrl-C (SIGINT)", 130, debug)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
