"""The step loop: set-up, tree rebuilds, force evaluations, time steps, output.

Order of work in a run (all per-particle work is in the Fortran kernels):
  set-up      problem initial conditions -> Particles; optional smoothing of initial
              discontinuities (sec. 5); smoothing lengths (fixed, or for a target count)
  rebuild     every ``time.rebuild_every`` steps (16, sec. 3.4) or when the neighbour list's
              skin is used up: wrap into the box, sort along the space-filling curve, reset
              out-of-tolerance smoothing lengths, make the periodic ghosts, build tree and lists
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
from gpmtree.ghosts import periodic_images, wrap_positions
from gpmtree.integrate import INTEGRATORS
from gpmtree.io.snapshot import snapshot_filename, write_snapshot
from gpmtree.kernels import HydroRates
from gpmtree.log import get_logger
from gpmtree.neighbours import NeighbourList, build_neighbour_list, smoothing_for_count
from gpmtree.parallel import Comm, get_comm
from gpmtree.particles import Particles
from gpmtree.problems import get_problem
from gpmtree.problems.base import State
from gpmtree.scene import Scene
from gpmtree.schemes import Physics, make_scheme
from gpmtree.timestep import cfl_timestep
from gpmtree.tree import curve_order
from gpmtree.units import UNITS


@dataclass
class Counters:
    steps: int = 0
    evaluations: int = 0
    rebuilds: int = 0
    h_resets: int = 0
    fit_fallbacks: int = 0
    fit_failures: int = 0
    wall: dict = field(default_factory=lambda: {"rebuild": 0.0, "rates": 0.0, "step": 0.0, "output": 0.0})


def _permute_rates(r: HydroRates, perm: np.ndarray) -> HydroRates:
    return replace(
        r,
        acc=np.asfortranarray(r.acc[:, perm]),
        drho=None if r.drho is None else r.drho[perm],
        du=r.du[perm], snn=r.snn[perm], vrel=r.vrel[perm],
        nneigh=None if r.nneigh is None else r.nneigh[perm],
    )


class Simulation:
    """One run of one scene on this rank."""

    def __init__(self, scene: Scene, comm: Comm | None = None, outdir: str | Path | None = None):
        self.scene = scene
        self.comm = comm or get_comm()
        self.log = get_logger()
        self.outdir = Path(outdir) if outdir is not None else None
        self.problem = get_problem(scene["meta"]["problem"])
        sc, ph, sm, tm = scene["scheme"], scene["physics"], scene["smoothing"], scene["time"]
        self.scheme = make_scheme(sc["name"], sc["order"])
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
        self._setup_particles()
        self.rebuild(initial=True)
        self.rates = self.evaluate()
        self.conserved0 = self.conserved()

    # ---------------------------------------------------------------- set-up
    def _setup_particles(self) -> None:
        s = self.problem.initial_conditions(self.scene)
        sm = self.scene["smoothing"]
        n = s.pos.shape[1]
        h0 = sm["h"] if sm["mode"] == "fixed" else self._h_guess(s.vol)
        h = np.full(n, float(h0)) if np.isscalar(h0) else np.asarray(h0, dtype=float)
        mass = s.rho * s.vol
        self.p = Particles.from_arrays(s.pos, s.vel, mass, s.rho, s.u, h)
        self.volume0 = float(np.sum(s.vol))
        fsm = float(self.scene["problem"].get("smooth", 0.0) or 0.0)
        if fsm > 0.0:
            self._smooth_initial(fsm)

    def _h_guess(self, vol: np.ndarray) -> np.ndarray:
        d = self.p.ndim if hasattr(self, "p") else int(self.scene["domain"]["dim"])
        k = int(self.scene["smoothing"]["neighbours"])
        unit_ball = {1: 2.0, 2: np.pi, 3: 4.0 * np.pi / 3.0}[d]
        return ((k + 1) * vol / unit_ball) ** (1.0 / d)

    def _smooth_initial(self, fsm: float) -> None:
        """q_sm = q + f_sm (qbar - q), qbar the first-order GPM average (sec. 5), for rho, P, v."""
        p, g = self.p, self.phys.gamma
        self._make_ghosts()
        _, nl = build_neighbour_list(p, "gather", 0.0)
        fields = np.asfortranarray(np.vstack([p.rho, (g - 1.0) * p.rho * p.u, p.vel]))
        fit = kernels.gpm_fit(1, p.pos, p.mass, p.h, fields, nl.offsets, nl.indices)
        n = p.nloc
        new = fields[:, :n] + fsm * (fit.value - fields[:, :n])
        p.rho[:n] = new[0]
        p.u[:n] = new[1] / ((g - 1.0) * new[0])
        p.vel[:, :n] = new[2:]
        # keep the particle masses consistent with the smoothed densities
        p.mass[:n] = p.rho[:n] * (p.mass[:n] / fields[0, :n])

    # ---------------------------------------------------------------- tree rebuild
    def _make_ghosts(self, reach: float | None = None) -> float:
        p = self.p
        if reach is None:
            reach = float(np.max(p.h[: p.nloc])) * (1.0 + self.skin)
        src, shift = periodic_images(p.pos[:, : p.nloc], self.origin, self.box, self.periodic, reach)
        p.set_ghosts(src, shift)
        return reach

    def rebuild(self, initial: bool = False) -> None:
        t0 = _time.perf_counter()
        p = self.p
        n = p.nloc
        wrap_positions(p.pos[:, :n], self.origin, self.box, self.periodic)
        perm = curve_order(np.asfortranarray(p.pos[:, :n]))
        p.permute_local(perm)
        if not initial:
            self.rates = _permute_rates(self.rates, perm)
        changed = self._adapt_smoothing(initial)
        self._make_ghosts()
        tree, self.nl = build_neighbour_list(p, self.scheme.list_mode, self.skin)
        self.tree = tree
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
            cnt = self.rates.nneigh
            flag = np.abs(cnt - k) > sm["tolerance"] * k
        if not np.any(flag):
            return False
        reach = self._make_ghosts(float(np.max(p.h[:n])) * 2.0)
        while True:
            hnew = smoothing_for_count(p, k)
            if np.max(hnew) <= reach:
                break
            reach = self._make_ghosts(2.0 * reach)
        p.h[:n] = np.where(flag, hnew, p.h[:n])
        self.counters.h_resets += int(np.count_nonzero(flag))
        return True

    # ---------------------------------------------------------------- rates and steps
    def evaluate(self) -> HydroRates:
        t0 = _time.perf_counter()
        p = self.p
        p.refresh_ghosts()
        self.scheme.prepare(p, self.nl, self.phys)
        r = self.scheme.rates(p, self.nl, self.phys)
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
        # bound on any particle's displacement within the coming step, for every integrator:
        # |dx| <= dt (|v| + dt |a| / 2)
        n = self.p.nloc
        vmax = float(np.sqrt(np.max(np.sum(self.p.vel[:, :n] ** 2, axis=0))))
        amax = float(np.sqrt(np.max(np.sum(self.rates.acc**2, axis=0))))
        margin = dt * (vmax + 0.5 * dt * amax)
        if c.steps > 0 and (c.steps % tm["rebuild_every"] == 0 or not self.nl.valid(self.p, margin)):
            self.rebuild()
        t0 = _time.perf_counter()
        self.integrator.step(self, dt)
        c.wall["step"] += _time.perf_counter() - t0
        self.t += dt
        c.steps += 1
        if not np.all(np.isfinite(self.rates.acc)) or np.any(self.p.rho[: self.p.nloc] <= 0.0):
            raise FloatingPointError(f"the solution became non-finite or non-positive at t = {self.t:.6g}, step {c.steps}")

    # ---------------------------------------------------------------- diagnostics and output
    def conserved(self) -> dict[str, float]:
        p, n = self.p, self.p.nloc
        m, v = p.mass[:n], p.vel[:, :n]
        ekin = 0.5 * float(np.sum(m * np.sum(v * v, axis=0)))
        eint = float(np.sum(m * p.u[:n]))
        out = {"mass": float(np.sum(m)), "energy": ekin + eint, "kinetic": ekin, "internal": eint,
               "volume": float(np.sum(m / p.rho[:n]))}
        for d in range(p.ndim):
            out[f"momentum_{'xyz'[d]}"] = float(np.sum(m * v[d]))
        return out

    def conservation_errors(self) -> dict[str, float]:
        c0, c1 = self.conserved0, self.conserved()
        n = self.p.nloc
        # momentum scale: total mass times the largest sound speed at the start
        pscale = c0["mass"] * float(np.max(self.p.cs[:n]))
        out = {"energy_rel": (c1["energy"] - c0["energy"]) / c0["energy"],
               "mass_rel": (c1["mass"] - c0["mass"]) / c0["mass"],
               "volume_rel": (c1["volume"] - self.volume0) / self.volume0}
        for d in range(self.p.ndim):
            k = f"momentum_{'xyz'[d]}"
            out[k + "_rel"] = (c1[k] - c0[k]) / pscale
        return out

    def state(self) -> State:
        p, n = self.p, self.p.nloc
        p.eos(self.phys.gamma)
        order = np.argsort(p.ids[:n], kind="stable")
        return State(self.t, p.pos[:, :n][:, order].copy(), p.vel[:, :n][:, order].copy(),
                     p.rho[:n][order].copy(), p.u[:n][order].copy(), p.pres[:n][order].copy(),
                     p.mass[:n][order].copy(), p.h[:n][order].copy())

    def write_snapshot(self, number: int) -> None:
        if self.outdir is None:
            return
        p, n = self.p, self.p.nloc
        p.eos(self.phys.gamma)
        prefix = self.outdir / self.scene["output"]["prefix"]
        path = snapshot_filename(prefix, number)
        if self.comm.is_root:
            write_snapshot(path, time=self.t, dim=p.ndim, box=self.box, pos=p.pos[:, :n], vel=p.vel[:, :n],
                           mass=p.mass[:n], rho=p.rho[:n], u=p.u[:n], h=p.h[:n], ids=p.ids[:n],
                           pressure=p.pres[:n], scene_toml=self.scene.to_toml(),
                           code_version=__version__, units=UNITS)
        self.snapshots.append(str(path))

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
        errors = self.problem.errors(self.scene, final, final.t)
        return {
            "scene": self.scene.path, "problem": self.scene["meta"]["problem"],
            "scheme": self.scheme.name, "order": self.scheme.order,
            "integrator": self.scene["time"]["integrator"], "dim": self.p.ndim,
            "particles": int(n), "ranks": self.comm.size, "t_end": self.t,
            "errors": errors,
            "errors_at_outputs": [{"t": r.t, **self.problem.errors(self.scene, r, r.t)} for r in self.records],
            "conservation": self.conservation_errors(),
            "steps": c.steps, "force_evaluations": c.evaluations, "rebuilds": c.rebuilds,
            "h_resets": c.h_resets, "fit_fallbacks": c.fit_fallbacks, "fit_failures": c.fit_failures,
            "wall_time_s": wall, "wall_breakdown_s": dict(c.wall),
            "particle_updates_per_s": n * c.steps / wall if wall > 0 else 0.0,
            "mean_neighbours": float(np.mean(self.rates.nneigh)) if self.rates.nneigh is not None else None,
            "ghosts": int(self.p.nghost),
            "code_version": __version__,
        }

    def finish(self, metrics: dict) -> list[str]:
        """Write metrics.json and the problem's plot (rank 0)."""
        if self.outdir is None or not self.comm.is_root:
            return []
        self.outdir.mkdir(parents=True, exist_ok=True)
        mpath = self.outdir / "metrics.json"
        tmp = mpath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(metrics, indent=2, default=float) + "\n")
        tmp.replace(mpath)
        written = [str(mpath)]
        if self.scene["output"]["plots"]:
            ppath = self.outdir / f"{self.scene['meta']['problem']}.png"
            self.problem.plot(self.scene, self.records, ppath)
            written.append(str(ppath))
        return written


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
