"""The step loop: set-up, tree rebuilds, force evaluations, time steps, output.

Order of work in a run (all per-particle work is in the Fortran kernels):
  set-up      problem initial conditions -> Particles; optional smoothing of initial
              discontinuities (sec. 5); smoothing lengths (fixed, or for a target count)
  rebuild     every ``time.rebuild_every`` steps (16, sec. 3.4) or when the neighbour list's
              skin is used up: wrap into the box, cut the space-filling curve into equal-cost
              ranges and migrate (MPI), sort along the curve, reset out-of-tolerance smoothing
              lengths, make the ghost halo (other ranks, periodic images), build tree and lists
  step        refresh ghosts -> scheme rates -> integrator -> CFL time step
  output      snapshots at ``output.times``, then metrics.json and the problem's plot
All state lives in ``Simulation`` (no hidden counters), so a run is deterministic.
"""

from __future__ import annotations

import json
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from gpmtree import __version__, kernels
from gpmtree.ghosts import wrap_positions
from gpmtree.integrate import INTEGRATORS
from gpmtree.io.snapshot import snapshot_filename, write_snapshot
from gpmtree.kernels import HydroRates
from gpmtree.log import get_logger
from gpmtree.neighbours import NeighbourList, build_neighbour_list, smoothing_for_count
from gpmtree.parallel import Comm, get_comm
from gpmtree.parallel.domain import Domain
from gpmtree.particles import Particles
from gpmtree.problems import get_problem
from gpmtree.problems.base import Reducer, State
from gpmtree.scene import Scene
from gpmtree.schemes import Physics, make_scheme
from gpmtree.timestep import cfl_timestep
from gpmtree.tree import SearchBuffers
from gpmtree.units import UNITS


@dataclass
class Counters:
    steps: int = 0
    evaluations: int = 0
    rebuilds: int = 0
    h_resets: int = 0
    fit_fallbacks: int = 0
    fit_failures: int = 0
    wall: dict = field(default_factory=lambda: {"rebuild": 0.0, "rates": 0.0, "step": 0.0, "output": 0.0,
                                                "halo_refresh": 0.0, "prepare": 0.0, "kernel": 0.0})


RATE_FIELDS = ("acc", "drho", "du", "snn", "vrel", "nneigh")


def _rate_columns(r: HydroRates) -> dict[str, np.ndarray]:
    cols = {k: getattr(r, k) for k in RATE_FIELDS if getattr(r, k) is not None}
    if "nneigh" in cols:
        cols["nneigh"] = cols["nneigh"].astype(np.float64)
    return cols


def _rates_from(r: HydroRates, cols: dict[str, np.ndarray]) -> HydroRates:
    out = {k: cols.get(k) for k in RATE_FIELDS}
    out["acc"] = np.asfortranarray(out["acc"])
    if out["nneigh"] is not None:
        out["nneigh"] = out["nneigh"].astype(np.int32)
    return replace(r, **out)


class Simulation:
    """One run of one scene on this rank."""

    def __init__(self, scene: Scene, comm: Comm | None = None, outdir: str | Path | None = None):
        self.scene = scene
        self.comm = comm or get_comm()
        self.log = get_logger()
        self.outdir = Path(outdir) if outdir is not None else None
        self.problem = get_problem(scene["meta"]["problem"])
        sc, ph, sm, tm = scene["scheme"], scene["physics"], scene["smoothing"], scene["time"]
        self.scheme = make_scheme(sc["name"], sc["order"], sc["form"], sc["weight"])
        self.phys = Physics(ph["gamma"], ph["alpha"], ph["beta"], ph["epsilon"])
        self.integrator = INTEGRATORS[tm["integrator"]]()
        dom = scene["domain"]
        self.origin = np.asarray(dom["origin"], dtype=float)
        self.box = np.asarray(dom["box"], dtype=float)
        self.periodic = np.asarray(dom["periodic"], dtype=bool)
        self.skin = float(sm["skin"])
        self.t = 0.0
        self.counters = Counters()
        self.records: list[State] = []
        self.snapshots: list[str] = []
        self.nl: NeighbourList | None = None
        self.domain = Domain(self.comm, self.origin, self.box, self.periodic)
        self.tree = None
        self.search_buffers = SearchBuffers()  # storage reused by every list build
        self.reducer = Reducer(self.comm)
        self._setup_particles()
        self.rebuild(initial=True)
        fsm = float(self.scene["problem"].get("smooth", 0.0) or 0.0)
        if fsm > 0.0:
            self._smooth_initial(fsm)
        self.rates = self.evaluate()
        self.conserved0 = self.conserved()

    # ---------------------------------------------------------------- set-up
    def _setup_particles(self) -> None:
        """Initial conditions: each rank generates only its contiguous share of the particle
        IDs (the first rebuild then decomposes along the curve)."""
        n = int(self.problem.count(self.scene))
        r, size = self.comm.rank, self.comm.size
        start, stop = r * n // size, (r + 1) * n // size
        s = self.problem.initial_conditions(self.scene, start, stop)
        sm = self.scene["smoothing"]
        h0 = sm["h"] if sm["mode"] == "fixed" else self._h_guess(s.vol)
        h = np.full(stop - start, float(h0)) if np.isscalar(h0) else np.asarray(h0, dtype=float)
        ids = np.arange(start + 1, stop + 1, dtype=np.uint64)
        self.p = Particles.from_arrays(s.pos, s.vel, s.rho * s.vol, s.rho, s.u, h, ids)
        self.p.halo = self.domain
        self.ntotal = n
        self.volume0 = float(self.comm.allreduce_sum(float(np.sum(s.vol))))

    def _h_guess(self, vol: np.ndarray) -> np.ndarray:
        d = self.p.ndim if hasattr(self, "p") else int(self.scene["domain"]["dim"])
        k = int(self.scene["smoothing"]["neighbours"])
        unit_ball = {1: 2.0, 2: np.pi, 3: 4.0 * np.pi / 3.0}[d]
        return ((k + 1) * vol / unit_ball) ** (1.0 / d)

    def _smooth_initial(self, fsm: float) -> None:
        """q_sm = q + f_sm (qbar - q), qbar the first-order GPM average (sec. 5), for rho, P, v."""
        p, g, n = self.p, self.phys.gamma, self.p.nloc
        p.refresh_ghosts(("pos", "vel", "rho", "u", "mass", "h"))
        fields = np.asfortranarray(np.vstack([p.rho, (g - 1.0) * p.rho * p.u, p.vel]))
        fit = kernels.gpm_fit(1, p.pos, p.mass, p.h, fields, self.nl.offsets, self.nl.indices,
                              weight=self.scene["scheme"]["weight"])
        new = fields[:, :n] + fsm * (fit.value - fields[:, :n])
        p.rho[:n] = new[0]
        p.u[:n] = new[1] / ((g - 1.0) * new[0])
        p.vel[:, :n] = new[2:]
        # keep the particle masses consistent with the smoothed densities
        p.mass[:n] = p.rho[:n] * (p.mass[:n] / fields[0, :n])
        p.refresh_ghosts(("pos", "vel", "rho", "u", "mass"))

    # ---------------------------------------------------------------- tree rebuild
    def _make_ghosts(self, reach: float | None = None) -> float:
        """Halo of ghosts within reach of the local particles (periodic images, other ranks)."""
        p = self.p
        if reach is None:
            reach = self.comm.allreduce_max(float(np.max(p.h[: p.nloc], initial=0.0))) * (1.0 + self.skin)
        plan = self.domain.make_plan(p.pos[:, : p.nloc], reach)
        p.resize_ghosts(plan.nrecv)
        p.refresh_ghosts(("pos", "vel", "mass", "rho", "u", "h", "ids"))
        return reach

    def _decompose(self, initial: bool) -> None:
        """Wrap, cut the curve into equal-cost key ranges, migrate, sort locals along the curve."""
        p = self.p
        n = p.nloc
        wrap_positions(p.pos[:, :n], self.origin, self.box, self.periodic)
        keys, perm = self.domain.curve(p.pos[:, :n])
        if self.comm.size == 1:
            p.permute_local(perm)
            if not initial:
                self.rates = _rates_from(self.rates, {k: v[..., perm] for k, v in _rate_columns(self.rates).items()})
            return
        cost = np.ones(n) if self.nl is None else np.diff(self.nl.offsets).astype(np.float64)
        split = self.domain.splitters(keys, cost[perm])
        dest = np.searchsorted(split, keys, side="right")[np.argsort(perm)]
        cols = p.local_columns()
        cols["ids"] = cols["ids"].view(np.float64)          # bit-exact through the float buffer
        if not initial:
            cols.update({f"rate_{k}": v for k, v in _rate_columns(self.rates).items()})
        got = self.domain.migrate(cols, dest)
        got["ids"] = got["ids"].view(np.uint64)
        k2, perm2 = self.domain.curve(got["pos"])
        got = {k: np.asfortranarray(v[..., perm2]) if v.ndim == 2 else np.ascontiguousarray(v[perm2])
               for k, v in got.items()}
        p.replace_local({k: got[k] for k in ("pos", "vel", "mass", "rho", "u", "h", "ids")})
        if not initial:
            self.rates = _rates_from(self.rates, {k[5:]: v for k, v in got.items() if k.startswith("rate_")})

    def rebuild(self, initial: bool = False) -> None:
        t0 = _time.perf_counter()
        p = self.p
        self._decompose(initial)
        changed = self._adapt_smoothing(initial)
        self._make_ghosts()
        self.tree, self.nl = build_neighbour_list(p, self.scheme.list_mode, self.skin, self.search_buffers,
                                                  self.tree)
        self.counters.rebuilds += 1
        self.counters.wall["rebuild"] += _time.perf_counter() - t0
        if changed and not initial:
            self.rates = self.evaluate()

    def _adapt_smoothing(self, initial: bool) -> bool:
        """Reset h_i to enclose the target count where the count left the tolerance band."""
        sm = self.scene["smoothing"]
        if sm["mode"] != "neighbours":
            return False
        p, n, k = self.p, self.p.nloc, int(sm["neighbours"])
        if initial:
            flag = np.ones(n, dtype=bool)
        else:
            flag = np.abs(self.rates.nneigh - k) > sm["tolerance"] * k
        if self.comm.allreduce_sum(float(np.count_nonzero(flag))) == 0:
            return False
        reach = self._make_ghosts(self.comm.allreduce_max(float(np.max(p.h[:n], initial=0.0))) * 2.0)
        while True:
            hnew = smoothing_for_count(p, k)
            if self.comm.allreduce_max(float(np.max(hnew, initial=0.0))) <= reach:
                break
            reach = self._make_ghosts(2.0 * reach)
        p.h[:n] = np.where(flag, hnew, p.h[:n])
        self.counters.h_resets += int(self.comm.allreduce_sum(float(np.count_nonzero(flag))))
        return True

    # ---------------------------------------------------------------- rates and steps
    def evaluate(self) -> HydroRates:
        t0 = _time.perf_counter()
        p = self.p
        p.refresh_ghosts()
        t1 = _time.perf_counter()
        self.scheme.prepare(p, self.nl, self.phys)
        t2 = _time.perf_counter()
        r = self.scheme.rates(p, self.nl, self.phys)
        w = self.counters.wall
        w["halo_refresh"] += t1 - t0
        w["prepare"] += t2 - t1          # EOS (and SPH's density kernel)
        w["kernel"] += _time.perf_counter() - t2
        self.counters.evaluations += 1
        self.counters.fit_fallbacks += r.nfall
        self.counters.fit_failures += r.nfail
        self.counters.wall["rates"] += _time.perf_counter() - t0
        return r

    def timestep(self) -> float:
        tm = self.scene["time"]
        if tm["dt_fixed"] > 0.0:
            return float(tm["dt_fixed"])
        n = self.p.nloc
        return cfl_timestep(tm["cfl_mode"], tm["cfl"], self.rates, self.p.cs[:n], self.p.vel[:, :n], self.comm)

    def step(self, dt: float) -> None:
        tm = self.scene["time"]
        c = self.counters
        # |dx| <= dt (|v| + dt |a| / 2), over all ranks: a symmetric list also holds pairs inside
        # a ghost's sphere, and the decision to rebuild is collective
        n = self.p.nloc
        vmax = float(np.sqrt(np.max(np.sum(self.p.vel[:, :n] ** 2, axis=0), initial=0.0)))
        amax = float(np.sqrt(np.max(np.sum(self.rates.acc**2, axis=0), initial=0.0)))
        margin = self.comm.allreduce_max(dt * (vmax + 0.5 * dt * amax))
        if c.steps > 0 and (c.steps % tm["rebuild_every"] == 0 or not self._lists_valid(margin)):
            self.rebuild()
        t0 = _time.perf_counter()
        self.integrator.step(self, dt)
        c.wall["step"] += _time.perf_counter() - t0
        self.t += dt
        c.steps += 1
        if not np.all(np.isfinite(self.rates.acc)) or np.any(self.p.rho[: self.p.nloc] <= 0.0):
            raise FloatingPointError(f"the solution became non-finite or non-positive at t = {self.t:.6g}, step {c.steps}")

    def _lists_valid(self, margin: float) -> bool:
        """The neighbour lists stay exact on every rank (one reduction): each particle's sphere,
        grown by twice the largest displacement anywhere plus the margin, fits its search radius."""
        dmax = self.comm.allreduce_max(self.nl.max_displacement(self.p))
        ok = self.nl.valid(self.p, margin, dmax)
        return self.comm.allreduce_max(0.0 if ok else 1.0) == 0.0

    # ---------------------------------------------------------------- diagnostics and output
    def conserved(self) -> dict[str, float]:
        p, n = self.p, self.p.nloc
        m, v = p.mass[:n], p.vel[:, :n]
        vals = [0.5 * float(np.sum(m * np.sum(v * v, axis=0))), float(np.sum(m * p.u[:n])), float(np.sum(m)),
                float(np.sum(m / p.rho[:n]))] + [float(np.sum(m * v[d])) for d in range(p.ndim)]
        tot = self.comm.allreduce_sum(np.asarray(vals))
        out = {"energy": float(tot[0] + tot[1]), "kinetic": float(tot[0]), "internal": float(tot[1]),
               "mass": float(tot[2]), "volume": float(tot[3])}
        for d in range(p.ndim):
            out[f"momentum_{'xyz'[d]}"] = float(tot[4 + d])
        return out

    def conservation_errors(self) -> dict[str, float]:
        c0, c1 = self.conserved0, self.conserved()
        n = self.p.nloc
        # momentum scale: total mass times the largest sound speed at the end
        pscale = c0["mass"] * self.comm.allreduce_max(float(np.max(self.p.cs[:n], initial=0.0)))
        out = {"energy_rel": (c1["energy"] - c0["energy"]) / c0["energy"],
               "mass_rel": (c1["mass"] - c0["mass"]) / c0["mass"],
               "volume_rel": (c1["volume"] - self.volume0) / self.volume0}
        for d in range(self.p.ndim):
            k = f"momentum_{'xyz'[d]}"
            out[k + "_rel"] = (c1[k] - c0[k]) / pscale
        return out

    def state(self) -> State:
        """Copy of this rank's local particles (errors reduce over ranks; see Reducer)."""
        p, n = self.p, self.p.nloc
        p.eos(self.phys.gamma)
        return State(self.t, p.pos[:, :n].copy(), p.vel[:, :n].copy(), p.rho[:n].copy(), p.u[:n].copy(),
                     p.pres[:n].copy(), p.mass[:n].copy(), p.h[:n].copy(), p.ids[:n].copy())

    def write_snapshot(self, number: int) -> None:
        """Each rank writes its own file (GADGET multi-file layout) when run on several ranks."""
        if self.outdir is None:
            return
        p, n = self.p, self.p.nloc
        p.eos(self.phys.gamma)
        prefix = self.outdir / self.scene["output"]["prefix"]
        size, rank = self.comm.size, self.comm.rank
        path = snapshot_filename(prefix, number, rank, size)
        write_snapshot(path, time=self.t, dim=p.ndim, box=self.box, pos=p.pos[:, :n], vel=p.vel[:, :n],
                       mass=p.mass[:n], rho=p.rho[:n], u=p.u[:n], h=p.h[:n], ids=p.ids[:n],
                       pressure=p.pres[:n], scene_toml=self.scene.to_toml(), code_version=__version__,
                       units=UNITS, file_index=rank, num_files=size, num_total=self.ntotal)
        self.snapshots.append(str(snapshot_filename(prefix, number) if size > 1 else path))

    def output_times(self) -> list[float]:
        t_end = float(self.scene["time"]["t_end"])
        times = sorted(set([0.0, *map(float, self.scene["output"]["times"]), t_end]))
        return times

    def run(self, progress: bool = True) -> dict:
        """Advance to time.t_end writing outputs; returns the metrics dictionary."""
        tm = self.scene["time"]
        t_end, max_steps = float(tm["t_end"]), int(tm["max_steps"])
        outs = self.output_times()
        nout = 0
        wall0 = _time.perf_counter()
        bar = _progress(t_end, progress and self.comm.is_root)
        while True:
            if nout < len(outs) and self.t >= outs[nout] * (1.0 - 1e-12) - 1e-300:
                t0 = _time.perf_counter()
                self.records.append(self.state())
                self.write_snapshot(nout)
                nout += 1
                self.counters.wall["output"] += _time.perf_counter() - t0
            if self.t >= t_end * (1.0 - 1e-12) or (max_steps and self.counters.steps >= max_steps):
                break
            dt = self.timestep()
            target = outs[nout] if nout < len(outs) else t_end
            if self.t + dt >= target * (1.0 - 1e-12):
                dt = target - self.t
            elif self.t + 2.0 * dt > target:
                dt = 0.5 * (target - self.t)   # avoid a sliver step before an output
            self.step(dt)
            if bar is not None:
                bar.update(dt)
                bar.set_postfix(step=self.counters.steps, dt=f"{dt:.3g}", refresh=False)
        if bar is not None:
            bar.close()
        if not self.records or self.records[-1].t != self.t:
            self.records.append(self.state())
        wall = _time.perf_counter() - wall0
        return self.metrics(wall)

    def metrics(self, wall: float) -> dict:
        c = self.counters
        n = self.p.nloc
        final = self.records[-1]
        errors = self.problem.errors(self.scene, final, final.t, self.reducer)
        return {
            "scene": self.scene.path, "problem": self.scene["meta"]["problem"],
            "scheme": self.scheme.name, "order": self.scheme.order,
            "integrator": self.scene["time"]["integrator"], "dim": self.p.ndim,
            "particles": int(self.ntotal), "ranks": self.comm.size, "t_end": self.t,
            "errors": errors,
            "errors_at_outputs": [{"t": r.t, **self.problem.errors(self.scene, r, r.t, self.reducer)}
                                  for r in self.records],
            "conservation": self.conservation_errors(),
            "steps": c.steps, "force_evaluations": c.evaluations, "rebuilds": c.rebuilds,
            "h_resets": c.h_resets, "fit_fallbacks": c.fit_fallbacks, "fit_failures": c.fit_failures,
            "wall_time_s": wall, "wall_breakdown_s": dict(c.wall), "wall_parallel_s": dict(self.domain.wall),
            "particle_updates_per_s": self.ntotal * c.steps / wall if wall > 0 else 0.0,
            "mean_neighbours": (self.comm.allreduce_sum(float(np.sum(self.rates.nneigh))) / self.ntotal
                                if self.rates.nneigh is not None else None),
            "ghosts": int(self.comm.allreduce_sum(float(self.p.nghost))),
            "local_particles_per_rank": [int(x) for x in self.comm.allgather_counts(n)],
            "halo_bytes_per_refresh": int(self.comm.allreduce_sum(float(self.domain.plan.bytes_per_refresh))),
            "migrated_bytes": int(self.comm.allreduce_sum(float(self.domain.bytes_migrated))),
            "code_version": __version__,
        }

    def finish(self, metrics: dict) -> list[str]:
        """Write metrics.json and the problem's plot (rank 0).  The plot gathers the output
        records' particles, subsampled to at most PLOT_MAX_PARTICLES."""
        if self.outdir is None:
            return []
        plots = self.scene["output"]["plots"]
        records = [gather_state(self.comm, r, PLOT_MAX_PARTICLES) for r in self.records] if plots else []
        if not self.comm.is_root:
            return []
        self.outdir.mkdir(parents=True, exist_ok=True)
        mpath = self.outdir / "metrics.json"
        tmp = mpath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(metrics, indent=2, default=float) + "\n")
        tmp.replace(mpath)
        written = [str(mpath)]
        if plots:
            ppath = self.outdir / f"{self.scene['meta']['problem']}.png"
            self.problem.plot(self.scene, records, ppath)
            written.append(str(ppath))
        return written


#: plots never gather more particles than this (a strided subsample of every rank beyond it)
PLOT_MAX_PARTICLES = 1_000_000


def gather_state(comm: Comm, s: State, max_total: int | None = None) -> State:
    """All ranks' particles of one record on every rank, sorted by ID (for plots and tests);
    with max_total, every rank contributes every k-th particle so that at most about
    max_total arrive."""
    if max_total is not None:
        total = int(comm.allreduce_sum(float(s.ids.size)))
        k = max(1, -(-total // max_total))
        if k > 1:
            sl = slice(None, None, k)
            s = State(s.t, s.pos[:, sl], s.vel[:, sl], s.rho[sl], s.u[sl], s.pres[sl], s.mass[sl], s.h[sl], s.ids[sl])
    if comm.size == 1:
        order = np.argsort(s.ids, kind="stable")
    else:
        cols = [s.pos, s.vel, s.rho[None], s.u[None], s.pres[None], s.mass[None], s.h[None],
                s.ids.view(np.float64)[None]]
        a = comm.allgatherv(np.vstack(cols))
        nd = s.pos.shape[0]
        s = State(s.t, a[:nd], a[nd:2 * nd], a[2 * nd], a[2 * nd + 1], a[2 * nd + 2], a[2 * nd + 3], a[2 * nd + 4],
                  np.ascontiguousarray(a[2 * nd + 5]).view(np.uint64))
        order = np.argsort(s.ids, kind="stable")
    return State(s.t, s.pos[:, order], s.vel[:, order], s.rho[order], s.u[order], s.pres[order], s.mass[order],
                 s.h[order], s.ids[order])


def _progress(total: float, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    # disable=None: quiet when stderr is not a terminal
    return tqdm(total=total, disable=None, unit="t", unit_scale=False, dynamic_ncols=True,
                bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]")


def run_scene(path: str | Path, overrides=(), outdir: str | Path | None = None, progress: bool = False,
              comm: Comm | None = None) -> tuple[Simulation, dict]:
    """Load a scene file with overrides, run it, write its outputs (if outdir); (sim, metrics)."""
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    scene = load_scene(path, tuple(overrides), problem_schema=problem_schema)
    sim = Simulation(scene, comm, outdir)
    metrics = sim.run(progress=progress)
    sim.finish(metrics)
    return sim, metrics
