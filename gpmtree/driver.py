"""The step loop: set-up, tree rebuilds, force evaluations, time steps, output, checkpoints.

Order of work in a run (all per-particle work is in the Fortran kernels):
  set-up      problem initial conditions -> the particle store; optional smoothing of initial
              discontinuities (sec. 5); smoothing lengths (fixed, or for a target count)
  rebuild     every ``time.rebuild_every`` steps (16, sec. 3.4) or when the neighbour list's
              skin is used up: wrap into the box, cut the space-filling curve into equal-cost
              ranges and migrate (MPI), sort along the curve, reset out-of-tolerance smoothing
              lengths, make the ghost halo (other ranks, periodic images), build tree and lists
  step        refresh ghosts -> scheme rates -> integrator -> CFL time step, on the integer
              time line of gpmtree.runstate; guards on every rank together
  output      snapshots at ``output.times``, the conservation series, checkpoints at the
              scene's cadence and on SIGTERM / SIGINT, then metrics.json and the problem's plot

State: the particle store (gpmtree.particles, every per-particle field, rates included) and
the run state (gpmtree.runstate: time line, counters, reference totals, schedules) are all
a run continues from; both go into checkpoints.  Everything else here (tree, lists, halo) is
derived and rebuilt.

Bit-for-bit: every neighbour sum runs over rows sorted by particle ID (gpmtree.neighbours),
every global sum that feeds the state is reproducible (gpmtree.parallel.reduce) and the
others are minima and maxima, so a run gives the same bits for any number of ranks, and a
restart from a checkpoint continues exactly as the uninterrupted run (see ``from_checkpoint``).
"""

from __future__ import annotations

import json
import math
import signal
import time as _time
from pathlib import Path

import numpy as np

from gpmtree import __version__, kernels
from gpmtree.diagnostics import core_terms, totals
from gpmtree.errors import CheckpointError, InputError, InstabilityError, Interrupted
from gpmtree.ghosts import wrap_positions
from gpmtree.integrate import INTEGRATORS
from gpmtree.io.checkpoint import index_path, load_checkpoint, prune, write_checkpoint
from gpmtree.io.snapshot import read_snapshot, snapshot_filename, write_snapshot
from gpmtree.kernels import HydroRates
from gpmtree.log import get_logger
from gpmtree.neighbours import (NeighbourList, build_neighbour_list, drift_bounds, smoothing_for_count,
                                smoothing_from_lists)
from gpmtree.parallel import Comm, get_comm
from gpmtree.parallel.domain import Domain
from gpmtree.parallel.reduce import exact_sum
from gpmtree.particles import FIXED, Field, Particles, Registry, core_fields
from gpmtree.physics import select as select_physics
from gpmtree.problems import get_problem, has_fixed_particles
from gpmtree.problems.base import Reducer, State
from gpmtree.refine import RefineConfig, refine
from gpmtree.runstate import Counters, RunState, Timeline
from gpmtree.scene import Scene
from gpmtree.schemes import Physics, make_scheme
from gpmtree.timebins import TimeBins
from gpmtree.timestep import cfl_timestep
from gpmtree.tree import SearchBuffers
from gpmtree.units import UNITS

#: snapshot dataset names that write_snapshot takes as named arguments
_SNAPSHOT_ARGS = {"Coordinates": "pos", "Velocities": "vel", "Masses": "mass", "Density": "rho",
                  "InternalEnergy": "u", "SmoothingLength": "h", "ParticleIDs": "ids", "Pressure": "pressure",
                  "MagneticField": "bfield"}

#: a time step below this fraction of t_end stops the run (InstabilityError)
DT_FLOOR = 1e-12
#: more than this fraction of the particles without a usable fit in one evaluation stops the run
FIT_FAILURE_MAX = 0.1
#: scene keys a restart may change: they steer the continuation, not the physics
RESTART_KEYS = ("time.t_end", "time.max_steps", "output.plots", "checkpoint.")



class Simulation:
    """One run of one scene on this rank."""

    def __init__(self, scene: Scene, comm: Comm | None = None, outdir: str | Path | None = None,
                 extra_fields: tuple[Field, ...] = (), _restart=None):
        self.scene = scene
        self.comm = comm or get_comm()
        self.log = get_logger()
        self.outdir = Path(outdir) if outdir is not None else None
        self.problem = get_problem(scene["meta"]["problem"])
        sc, ph, sm, tm = scene["scheme"], scene["physics"], scene["smoothing"], scene["time"]
        self.scheme = make_scheme(sc["name"], sc["order"], sc["form"], sc["weight"], sc["balance"],
                                  sc["fit_damping"], reconstruct=ph["viscosity_switch"] == "reconstruct")
        self.physics = select_physics(scene)  # one module per kind (MHD, gravity), "none" when off
        self.mhd = next(m for m in self.physics if m.kind == "mhd")
        ds = (scene["dissipation"] if ph["dissipation"] == "explicit"
              else {"viscosity": 0.0, "resistivity": 0.0, "residual_rate": 0.0})
        self.phys = Physics(ph["gamma"], ph["alpha"], ph["beta"], ph["epsilon"], mhd=self.mhd.active,
                            tensile_correction=str(scene["mhd"]["tensile_correction"]),
                            nu=float(ds["viscosity"]), eta=float(ds["resistivity"]),
                            residual_rate=float(ds["residual_rate"]),
                            viscosity_switch=str(ph["viscosity_switch"]),
                            isothermal=ph["eos"] == "isothermal")
        #: isothermal: the specific energy every particle holds, u = c^2/(gamma - 1) (P = rho c^2)
        self.u_isothermal = (float(ph["cs"]) ** 2 / (float(ph["gamma"]) - 1.0)
                             if ph["eos"] == "isothermal" else None)
        self.integrator = INTEGRATORS[tm["integrator"]]()
        dom = scene["domain"]
        self.ndim = int(dom["dim"])
        self.origin = np.asarray(dom["origin"], dtype=float)
        self.box = np.asarray(dom["box"], dtype=float)
        self.periodic = np.asarray(dom["periodic"], dtype=bool)
        self.skin = float(sm["skin"])
        self.refine = RefineConfig.from_scene(scene)
        #: boundary particles held in their initial state (the problem's optional hook)
        self.has_fixed = has_fixed_particles(self.problem, scene)
        self.registry = Registry([*core_fields(self.scheme.evolves_density), *self.scheme.fields(self.ndim),
                                  *(f for m in self.physics for f in m.fields(self.ndim)), *self.refine.fields(),
                                  *([FIXED] if self.has_fixed else []), *extra_fields])
        #: individual time steps (time.stepping = "individual"), None: one global step
        self.bins = TimeBins(scene, self.registry) if tm["stepping"] == "individual" else None
        for f in self.bins.fields() if self.bins is not None else ():
            self.registry.declare(f)
        self.eval_rows: np.ndarray | None = None  # the rows of the evaluation under way (None: all)
        #: individual steps' wall time per step against its active particles: sums of 1, n, t,
        #: n^2, n t over this session's steps without a rebuild (metrics: the fitted line)
        self._step_cost = [0.0] * 5
        self.global_limits: dict[str, float] = {}  # the physics' step limits of the coming step
        self.terms = core_terms(self.ndim, self.periodic) + [t for m in self.physics
                                                              for t in m.terms(self.ndim, self.periodic)]
        self.records: list[State] = []
        self.nl: NeighbourList | None = None
        self.domain = Domain(self.comm, self.origin, self.box, self.periodic)
        self.tree = None
        self.search_buffers = SearchBuffers()  # storage reused by every list build
        self.reducer = Reducer(self.comm)
        self._signal = 0
        self._last_failures = 0
        self._steps0 = 0  # steps done before this session's run() (a restart)
        self._wall_check = _time.monotonic()
        self._earlier_records: list[State] = []  # outputs of earlier sessions of a restarted run
        if _restart is None:
            self.rs = RunState(Timeline.for_end(float(tm["t_end"])).time_base)
            self.rs.outputs = sorted({self.rs.timeline.ticks(t) for t in self.output_times()})
            self._setup_particles()
            self.rebuild(initial=True)
            fsm = float(self.scene["problem"].get("smooth", 0.0) or 0.0)
            if fsm > 0.0:
                self._smooth_initial(fsm)
            self.evaluate()
            self.rs.conserved0 = self.conserved()
        else:
            self._resume(*_restart)

    # ---------------------------------------------------------------- views of the state
    @property
    def p(self) -> Particles:
        return self._p

    @property
    def t(self) -> float:
        return self.rs.t

    @property
    def counters(self) -> Counters:
        return self.rs.counters

    @property
    def ntotal(self) -> int:
        return self.rs.ntotal

    @property
    def evaluated(self) -> slice | np.ndarray:
        """The local entries the evaluation under way writes: all (a slice) or ``eval_rows``."""
        return slice(0, self.p.nloc) if self.eval_rows is None else self.eval_rows

    @property
    def rates(self) -> HydroRates:
        """The right-hand sides at the current state (views of the store's rate fields)."""
        p = self.p
        return HydroRates(p.acc, p.drho if "drho" in self.registry else None, p.du, p.snn, p.vrel, p.nneigh,
                          db=p.db if "db" in self.registry else None,
                          divb=p.divb if "divb" in self.registry else None)

    # ---------------------------------------------------------------- set-up
    def _setup_particles(self) -> None:
        """Initial conditions: each rank generates only its contiguous share of the particle
        IDs (the first rebuild then decomposes along the curve)."""
        n = int(self.problem.count(self.scene))
        r, size = self.comm.rank, self.comm.size
        start, stop = r * n // size, (r + 1) * n // size
        s = self.problem.initial_conditions(self.scene, start, stop)
        self.rs.ntotal = n
        self._check_initial(s)
        sm = self.scene["smoothing"]
        h0 = sm["h"] if sm["mode"] == "fixed" else self._h_guess(s.vol)
        h = np.full(stop - start, float(h0)) if np.isscalar(h0) else np.asarray(h0, dtype=float)
        ids = np.arange(start + 1, stop + 1, dtype=np.uint64)
        u = s.u if self.u_isothermal is None else np.full(s.rho.size, self.u_isothermal)
        self._p = Particles.from_arrays(s.pos, s.vel, s.rho * s.vol, s.rho, u, h, ids, registry=self.registry)
        self._p.halo = self.domain
        if self.has_fixed:
            if s.fixed is None or np.shape(s.fixed) != (stop - start,):
                raise ValueError(f"problem {self.scene['meta']['problem']!r}: fixed_particles() is true but "
                                 "initial_conditions gave no Setup.fixed mask of its particles")
            self._p.local("fixed")[...] = np.asarray(s.fixed, dtype=bool)
            if np.any(s.vel[:, np.asarray(s.fixed, dtype=bool)] != 0.0):
                raise ValueError("fixed particles must start at rest")
        for m in self.physics:
            try:
                m.initial(self._p, s)
            except ValueError as e:
                raise InputError(f"{self.scene.path}: {e}") from None
        self.rs.ntotal = n
        self.rs.next_id = n + 1
        self.rs.volume0 = exact_sum(self.comm, s.vol)

    def _check_initial(self, s) -> None:
        """The problem's parameters must give a physical state at t = 0 (all ranks agree;
        the command line checks this before allocating, library callers here)."""
        from gpmtree.checks import agree, initial_state_error, setup_defect

        def check() -> None:
            bad = setup_defect(s, self.comm.rank * self.rs.ntotal // self.comm.size)
            if bad is not None:
                raise initial_state_error(self.scene, bad)

        agree(self.comm, check)

    def _h_guess(self, vol: np.ndarray) -> np.ndarray:
        d = self.ndim
        k = int(self.scene["smoothing"]["neighbours"])
        unit_ball = {1: 2.0, 2: np.pi, 3: 4.0 * np.pi / 3.0}[d]
        return ((k + 1) * vol / unit_ball) ** (1.0 / d)

    def _smooth_initial(self, fsm: float) -> None:
        """q_sm = q + f_sm (qbar - q), qbar the first-order GPM average (sec. 5), for rho, P, v
        (and b with MHD)."""
        p, g, n = self.p, self.phys.gamma, self.p.nloc
        mhd = "b" in self.registry
        names = ("pos", "vel", "rho", "u", "mass", "h") + (("b",) if mhd else ())
        p.refresh_ghosts(names)
        rows = [p.rho, (g - 1.0) * p.rho * p.u, p.vel] + ([p.b] if mhd else [])
        fields = np.asfortranarray(np.vstack(rows))
        fit = kernels.gpm_fit(1, p.pos, p.mass, p.h, fields, self.nl.offsets, self.nl.indices,
                              weight=self.scene["scheme"]["weight"])
        new = fields[:, :n] + fsm * (fit.value - fields[:, :n])
        d = p.ndim
        p.rho[:n] = new[0]
        p.u[:n] = new[1] / ((g - 1.0) * new[0]) if self.u_isothermal is None else self.u_isothermal
        p.vel[:, :n] = new[2:2 + d]
        if mhd:
            p.b[:, :n] = new[2 + d:2 + 2 * d]
        # keep the particle masses consistent with the smoothed densities
        p.mass[:n] = p.rho[:n] * (p.mass[:n] / fields[0, :n])
        p.refresh_ghosts(tuple(x for x in names if x != "h"))

    # ---------------------------------------------------------------- tree rebuild
    def _make_ghosts(self, reach: float | None = None) -> float:
        """Halo of ghosts within reach of the local particles (periodic images, other ranks)."""
        p = self.p
        if reach is None:
            reach = self.comm.allreduce_max(float(np.max(p.h[: p.nloc], initial=0.0))) * (1.0 + self.skin)
        plan = self.domain.make_plan(p.pos[:, : p.nloc], reach)
        p.resize_ghosts(plan.nrecv)
        p.refresh_ghosts(tuple(f.name for f in self.registry if f.ghost and f.migrate))
        return reach

    def _migrate(self, cost: np.ndarray) -> None:
        """Cut the curve into equal-cost key ranges, move the particles there (every
        migrating field) and sort each rank's particles along the curve."""
        p = self.p
        n = p.nloc
        keys, perm = self.domain.curve(p.pos[:, :n])
        if self.comm.size == 1:
            p.permute_local(perm)
            return
        split = self.domain.splitters(keys, cost[perm])
        dest = np.searchsorted(split, keys, side="right")[np.argsort(perm)]
        got = self.domain.migrate(p.local_columns(), dest)
        k2, perm2 = self.domain.curve(got["pos"])
        p.replace_local({k: np.asfortranarray(v[..., perm2]) if v.ndim == 2 else np.ascontiguousarray(v[perm2])
                         for k, v in got.items()})

    def rebuild(self, initial: bool = False) -> None:
        t0 = _time.perf_counter()
        p = self.p
        n = p.nloc
        # new h from the current lists where they are complete (before the particles move in
        # storage; the rest, if any, by the tree search of _adapt_smoothing)
        listed = False if initial or self.nl is None else self._smoothing_from_lists()
        wrap_positions(p.pos[:, :n], self.origin, self.box, self.periodic)
        self._migrate(self._work(n))
        refined = self._refine() if self.refine.active and not initial else None
        changed = self._adapt_smoothing(initial, refined.touched if refined is not None else ()) or listed
        p = self.p  # (the store's arrays were replaced)
        self._make_ghosts()
        walker = next((m for m in self.physics if m.cfg.get("walk") == "combined"), None)
        if walker is not None:     # sec. 3.4: the lists from this rebuild's gravity walk
            self.nl = walker.walk_with_lists(self, self.scheme.list_mode, self.skin)
        else:
            self.tree, self.nl = build_neighbour_list(p, self.scheme.list_mode, self.skin, self.search_buffers,
                                                      self.tree)
        self.counters.rebuilds += 1
        self.counters.wall["rebuild"] += _time.perf_counter() - t0
        # new particles (merged, split) need rates; a reset h only if the scene asks for them
        # (smoothing.reevaluate): the rates of the last evaluation are those kdk's closing kick used
        again = changed and bool(self.scene["smoothing"]["reevaluate"])
        if (again or (refined is not None and refined.changed)) and not initial:
            if self.bins is None:
                self.evaluate()
            else:       # individual steps: the particles whose step begins now (their r0), and
                # the merged and split ones, which begin a step now
                begin = self.p.local("tbeg") == self.rs.seg_tau
                if refined is not None and refined.touched:
                    new = np.fromiter(refined.touched, dtype=np.uint64, count=len(refined.touched))
                    begin |= np.isin(self.p.local("ids"), new)
                rows = np.flatnonzero(begin).astype(np.int32)
                self.evaluate(rows=rows)
                self.bins.begin(self, rows, self.rs.seg_tau)

    def _work(self, n: int) -> np.ndarray:
        """Each local particle's expected cost, for the decomposition: its list length, times
        its evaluations per unit time with individual steps (1 / its bin), so that the ranks
        share the active work rather than the particles."""
        if self.nl is None:
            return np.ones(n)
        cost = np.diff(self.nl.offsets).astype(np.float64)
        if self.bins is not None:
            cost *= float(1 << self.rs.seg_depth) / self.p.local("tbin").astype(np.float64)
        return cost

    def _refine(self):
        """Particle merging and splitting (gpmtree.refine, scene section [refine])."""
        t0 = _time.perf_counter()
        res = refine(self, self.refine)
        if res.changed:
            self.log.info("rebuild at step %d (t = %.6g): %d merges (%d with the partner from the halo: "
                          "another rank or a periodic image), %d splits, %d particles", self.counters.steps,
                          self.t, res.merges, res.merges_halo, res.splits, self.ntotal)
        self.counters.wall["refine"] = self.counters.wall.get("refine", 0.0) + _time.perf_counter() - t0
        return res

    def _count_left(self) -> np.ndarray | None:
        """The local particles whose neighbour count left N +- tol N (None: h is not adapted
        to a count, smoothing.mode != 'neighbours')."""
        sm = self.scene["smoothing"]
        if sm["mode"] != "neighbours":
            return None
        k = int(sm["neighbours"])
        return np.abs(self.p.nneigh - k) > sm["tolerance"] * k

    def _smoothing_from_lists(self) -> bool:
        """Variable h of the particles whose count left N +- tol N, from their list rows where
        those are complete (gpmtree.neighbours.smoothing_from_lists: the same h as the tree
        search, without its wider halo); True if any h changed on any rank."""
        flag = self._count_left()
        if flag is None:
            return False
        p = self.p
        d, _ = drift_bounds(p, self.comm, 0.0)
        rows, h, cnt = smoothing_from_lists(p, self.nl, int(self.scene["smoothing"]["neighbours"]), flag, d)
        p.h[rows] = h
        p.nneigh[rows] = cnt
        done = int(self.comm.allreduce_sum(float(rows.size)))
        self.counters.h_resets += done
        return done > 0

    def _adapt_smoothing(self, initial: bool, force: tuple[int, ...] = ()) -> bool:
        """Variable h: particles whose count left N +- tol N get h between the N-th and
        (N+1)-th neighbour distance (all of them at the start, and those with IDs in
        ``force``: the particles just merged or split)."""
        flag = self._count_left()
        if flag is None:
            return False
        p, n, k = self.p, self.p.nloc, int(self.scene["smoothing"]["neighbours"])
        if initial:
            flag = np.ones(n, dtype=bool)
        elif force:
            flag |= np.isin(p.ids[:n], np.fromiter(force, dtype=np.uint64, count=len(force)))
        nflag = int(self.comm.allreduce_sum(float(np.count_nonzero(flag))))
        if nflag == 0:
            return False
        reach = self._make_ghosts(self.comm.allreduce_max(float(np.max(p.h[:n], initial=0.0))) * 2.0)
        while True:
            hnew = smoothing_for_count(p, k)
            if self.comm.allreduce_max(float(np.max(hnew, initial=0.0))) <= reach:
                break
            reach = self._make_ghosts(2.0 * reach)
        p.h[:n] = np.where(flag, hnew, p.h[:n])
        self.counters.h_resets += nflag
        return True

    # ---------------------------------------------------------------- rates and steps
    def evaluate(self, rows: np.ndarray | None = None) -> HydroRates:
        """Rates at the current state, stored in the particle store's rate fields: of every
        local particle, or (individual time steps) of the local particles ``rows`` (int32,
        the active ones), whose entries alone change."""
        t0 = _time.perf_counter()
        p = self.p
        p.refresh_ghosts()
        t1 = _time.perf_counter()
        self.scheme.prepare(p, self.nl, self.phys, rows=rows)
        t2 = _time.perf_counter()
        self.eval_rows = rows
        r = self.scheme.rates(p, self.nl, self.phys, rows=rows)
        w = self.counters.wall
        w["halo_refresh"] += t1 - t0
        w["prepare"] += t2 - t1          # EOS (and SPH's density kernel)
        w["kernel"] += _time.perf_counter() - t2
        try:
            sel = self.evaluated
            for name in ("acc", "drho", "du", "snn", "vrel", "nneigh", "db", "divb"):
                a = getattr(r, name)
                if a is not None and name in self.registry:
                    if rows is None:
                        p.set(name, a)
                    else:
                        p.local(name)[..., rows] = a
            for m in self.physics:
                m.add_rates(self)
            if self.u_isothermal is not None:
                p.du[sel] = 0.0          # isothermal: u held (the heat goes to the bath)
            if self.has_fixed:           # boundary particles: no motion, no change
                held = np.flatnonzero(p.local("fixed")) if rows is None else rows[p.local("fixed")[rows] != 0]
                for name in ("acc", "drho", "du", "db"):
                    if name in self.registry:
                        p.local(name)[..., held] = 0.0
        finally:
            self.eval_rows = None
        self.counters.evaluations += 1
        self.counters.fit_fallbacks += r.nfall
        self.counters.fit_failures += r.nfail
        self._last_failures = r.nfail
        self.counters.wall["rates"] += _time.perf_counter() - t0
        return self.rates

    def timestep(self) -> float:
        tm = self.scene["time"]
        if tm["dt_fixed"] > 0.0:
            return float(tm["dt_fixed"])
        p, n = self.p, self.p.nloc
        speed = p.cs[:n]
        for m in self.physics:  # signal speeds add in quadrature (MHD: sqrt(c_s^2 + v_A^2))
            s = m.signal_speed(p)
            if s is not None:
                speed = np.sqrt(speed**2 + s**2)
        length = p.snn if tm["cfl_mode"] == "loose" else self.cfl_length(slice(0, n))
        dt = cfl_timestep(tm["cfl_mode"], tm["cfl"], length, p.vrel, speed, p.vel[:, :n], self.comm)
        if tm["acc_factor"] > 0.0:      # dt <= C (h/|a|)^(1/2), the minimum over all particles
            a = np.sqrt(np.sum(p.acc[:, :n] ** 2, axis=0))
            with np.errstate(divide="ignore"):
                local = float(np.min(tm["acc_factor"] * np.sqrt(p.h[:n] / a), initial=np.inf))
            dt = min(dt, self.comm.allreduce_min(local))
        if tm["dt_max"] > 0.0:
            dt = min(dt, float(tm["dt_max"]))
        return min([dt, *(m.timestep(self) for m in self.physics)])

    def cfl_length(self, rows) -> np.ndarray:
        """The strict CFL's length of the local particles rows (time.cfl_length): the distance
        to the nearest neighbour (appendix D), or the side of the particle's volume m/rho."""
        p = self.p
        if self.scene["time"]["cfl_length"] == "nearest":
            return p.snn[rows]
        return (p.mass[rows] / p.rho[rows]) ** (1.0 / self.ndim)

    def step(self, dt: float, ticks: int | None = None) -> None:
        """Advance by dt, and the time line by ``ticks`` (default: dt in whole ticks)."""
        tm = self.scene["time"]
        c = self.counters
        # the displacements since the build and the coming step's, relative to the centres of
        # their boxes, over all ranks (gpmtree.neighbours: a symmetric list also holds pairs
        # inside a ghost's sphere, and the decision to rebuild is collective)
        rebuilt = c.steps > 0 and (c.steps % tm["rebuild_every"] == 0 or not self._lists_valid(dt))
        if rebuilt:
            self.rebuild()
        # ---- physics acting between steps (issue 12: divergence cleaning at rebuilds)
        for m in self.physics:
            m.start_step(self, rebuilt)
        t0 = _time.perf_counter()
        self._last_failures = 0
        with np.errstate(all="ignore"):  # non-finite values are the guards' business
            self.integrator.step(self, dt)
        c.wall["step"] += _time.perf_counter() - t0
        c.steps += 1
        c.updates += self.ntotal
        self.rs.ti += self.rs.timeline.ticks(dt) if ticks is None else int(ticks)

    def substep(self, next_sync: int) -> float:
        """Individual time steps (gpmtree.timebins): advance to the next step end of any
        particle (at most next_sync, the next output tick); returns the time advanced."""
        t_start = _time.perf_counter()
        b, rs, c = self.bins, self.rs, self.counters
        self.global_limits = {m.kind: m.timestep(self) for m in self.physics if not m.per_particle_step}
        if b.closed(rs):
            b.open_segment(self, next_sync)

        def coming() -> tuple[int, float, np.ndarray]:   # the next step end, its dt, the drift
            tau = b.next_end(self)
            return tau, (tau - rs.seg_tau) * b.unit(rs), b.half_kicked(self)

        tau, dt, vh = coming()
        rebuilt = c.steps > 0 and (rs.active_since_rebuild >= int(self.scene["time"]["rebuild_every"]) * self.ntotal
                                   or not self._lists_valid(dt, vh))
        if rebuilt:   # (merged and split particles begin a step now: their end may come first)
            self.rebuild()
            rs.active_since_rebuild = 0
            tau, dt, vh = coming()
        for m in self.physics:
            m.start_step(self, rebuilt)
        t0 = _time.perf_counter()
        self._last_failures = 0
        with np.errstate(all="ignore"):  # non-finite values are the guards' business
            act, done = b.advance(self, tau, vh)
        c.wall["step"] += _time.perf_counter() - t0
        # active particles by the bin of the step they ended (0: the whole segment), all ranks
        hist = b.histogram(self.comm, rs, done)
        nact = int(hist.sum())
        for k in np.flatnonzero(hist):
            rs.updates_by_bin[str(k)] = rs.updates_by_bin.get(str(k), 0) + int(hist[k])
        c.updates += nact
        rs.active_since_rebuild += nact
        c.steps += 1
        if not rebuilt:       # the step's cost against its active particles (least squares)
            w = _time.perf_counter() - t_start
            for k, v in enumerate((1.0, nact, w, float(nact) ** 2, nact * w)):
                self._step_cost[k] += v
        return dt

    def _lists_valid(self, dt: float, drift: np.ndarray | None = None) -> bool:
        """The neighbour lists stay exact on every rank through the coming step (three
        reductions): each particle's sphere, grown by twice the relative displacement bound
        plus the margin (gpmtree.neighbours.drift_bounds), fits its search radius."""
        d, margin = drift_bounds(self.p, self.comm, dt, drift)
        ok = self.nl.valid(self.p, margin, d)
        return self.comm.allreduce_max(0.0 if ok else 1.0) == 0.0

    # ---------------------------------------------------------------- guards
    def check_health(self, dt: float) -> None:
        """Stop on every rank together (InstabilityError, exit 3) on non-finite values,
        non-positive density or energy, a step below the floor or collapsing fits; the message
        names the first particles (by ID), the time and the step, and a crash dump is written
        beside the checkpoints."""
        p, n = self.p, self.p.nloc
        bad = np.zeros(n, dtype=bool)
        what = []
        for f in self.registry:
            if f.migrate and np.dtype(f.dtype) == np.float64 and f.name not in ("list_pos0", "list_radius"):
                a = p.local(f.name)
                if np.isfinite(np.sum(a)):  # one pass: a NaN or inf anywhere makes the sum non-finite
                    continue
                m = ~np.isfinite(a) if a.ndim == 1 else ~np.all(np.isfinite(a), axis=0)
                if m.any():
                    bad |= m
                    what.append(f"non-finite {f.name}")
        for name, label in (("rho", "non-positive density"), ("u", "non-positive internal energy")):
            a = p.local(name)
            if n and not np.min(a) > 0.0:
                bad |= ~(a > 0.0)
                what.append(label)
        nbad = int(np.count_nonzero(bad))
        t_end = float(self.scene["time"]["t_end"])
        nbad_all = int(self.comm.allreduce_sum(float(nbad)))  # one reduction while all is well
        reason = ""
        if nbad_all:
            ids = [int(x) for x in np.sort(p.ids[:n][bad])[:5]]  # the smallest: the same for any rank count
            report = self.comm.allgather((what, ids))
            what_all = sorted({w for r in report for w in r[0]})
            ids_all = sorted(i for r in report for i in r[1])[:5]
            reason = (f"{', '.join(what_all)} in {nbad_all} particle{'s' * (nbad_all > 1)} "
                      f"(IDs {', '.join(map(str, ids_all))}{', ...' if nbad_all > len(ids_all) else ''})")
        elif dt < DT_FLOOR * t_end:
            reason = f"the time step fell to {dt:.3g}, below {DT_FLOOR:g} of t_end"
        else:
            nfail = int(self.comm.allreduce_sum(float(self._last_failures)))
            if nfail > FIT_FAILURE_MAX * self.ntotal:
                reason = (f"{nfail} of {self.ntotal} particles had no usable GPM fit (more than "
                          f"{FIT_FAILURE_MAX:.0%}): too few or degenerate neighbours")
        if not reason:
            return
        dump = self._write_checkpoint(prefix="crash")
        raise InstabilityError(f"the run went unstable at t = {self.t:.6g}, step {self.counters.steps}: {reason}"
                               + (f"; crash dump {dump}" if dump else ""))

    # ---------------------------------------------------------------- diagnostics and output
    def conserved(self) -> dict[str, float]:
        return totals(self.comm, self.p, self.terms)

    def monitors(self) -> dict[str, float]:
        """The physics modules' monitored figures now (collective), e.g. MHD's divb_mean/max."""
        out: dict[str, float] = {}
        for m in self.physics:
            out.update(m.monitor(self))
        return out

    def _record_series(self) -> None:
        row = {"step": self.counters.steps, "t": self.t, **self.conserved(), **self.monitors()}
        if not self.rs.series or self.rs.series[-1]["step"] != row["step"]:
            self.rs.series.append(row)

    def conservation_errors(self) -> dict[str, float]:
        c0, c1 = self.rs.conserved0, self.conserved()
        n = self.p.nloc
        # momentum scale: total mass times the largest sound speed at the end
        pscale = c0["mass"] * self.comm.allreduce_max(float(np.max(self.p.cs[:n], initial=0.0)))
        out = {"energy_rel": (c1["energy"] - c0["energy"]) / c0["energy"],
               "mass_rel": (c1["mass"] - c0["mass"]) / c0["mass"],
               "volume_rel": (c1["volume"] - self.rs.volume0) / self.rs.volume0}
        isothermal = self.u_isothermal is not None
        if isothermal:     # the bath takes the heat: the total energy is not conserved
            del out["energy_rel"]
        for k in c0:
            if k.startswith("momentum_"):
                out[k + "_rel"] = (c1[k] - c0[k]) / pscale
            elif k.startswith("angular_momentum_"):
                # scale: total mass x largest sound speed x largest distance from the origin
                rmax = self.comm.allreduce_max(float(np.sqrt(np.max(np.sum(self.p.pos[:, :n] ** 2, axis=0),
                                                                    initial=0.0))))
                out[k + "_rel"] = (c1[k] - c0[k]) / (pscale * max(rmax, 1e-300))
        series = self.rs.series
        if series and not isothermal:
            e0 = c0["energy"]
            out["energy_rel_max"] = max(abs(r["energy"] - e0) / abs(e0) for r in series)
        return out

    def _output_arrays(self, names) -> dict[str, np.ndarray]:
        """Local fields for an output, with the pressure of the current (corrected) state: an
        output reads the state and never changes it (the store's pres/cs are those of the last
        evaluation, which the next time step uses)."""
        p, n = self.p, self.p.nloc
        out = {name: p.local(name) for name in names}
        if "pres" in out:
            out["pres"] = (self.phys.gamma - 1.0) * p.rho[:n] * p.u[:n]
        return out

    def state(self) -> State:
        """Copy of this rank's local particles (errors reduce over ranks; see Reducer)."""
        arrays = self._output_arrays([f.name for f in self.registry if f.record])
        return State.from_arrays(self.t, {k: v.copy() for k, v in arrays.items()})

    def write_snapshot(self, number: int) -> None:
        """Each rank writes its own file (GADGET multi-file layout) when run on several ranks."""
        if self.outdir is None:
            return
        p = self.p
        prefix = self.outdir / self.scene["output"]["prefix"]
        size, rank = self.comm.size, self.comm.rank
        path = snapshot_filename(prefix, number, rank, size)
        named, extra = {}, {}
        fields = [f for f in self.registry if f.snapshot is not None]
        arrays = self._output_arrays([f.name for f in fields])
        for f in fields:
            if f.snapshot == "MagneticField" and p.ndim < 3:  # (3, N) in any dimension
                arrays[f.name] = np.vstack([arrays[f.name], np.zeros((3 - p.ndim, p.nloc))])
            if f.snapshot in _SNAPSHOT_ARGS:
                named[_SNAPSHOT_ARGS[f.snapshot]] = arrays[f.name]
            else:
                extra[f.snapshot] = arrays[f.name]
        write_snapshot(path, time=self.t, dim=p.ndim, box=self.box, **named, extra=extra,
                       scene_toml=self.scene.to_toml(), code_version=__version__, units=UNITS, file_index=rank,
                       num_files=size, num_total=self.ntotal,
                       header_extra={"Merges": self.counters.merges, "Splits": self.counters.splits})
        name = snapshot_filename(prefix, number) if size > 1 else path
        self.rs.snapshots.append(str(Path(name).relative_to(self.outdir)))

    def output_times(self) -> list[float]:
        t_end = float(self.scene["time"]["t_end"])
        times = sorted(set([0.0, *map(float, self.scene["output"]["times"]), t_end]))
        return times

    def _output(self) -> None:
        t0 = _time.perf_counter()
        rec = self.state()
        self.records.append(rec)
        self.rs.output_errors.append({"t": rec.t, **self.problem.errors(self.scene, rec, rec.t, self.reducer)})
        self.write_snapshot(self.rs.nout)
        self._record_series()
        mon = {k: self.rs.series[-1][k] for m in self.physics for k in m.MONITORS}
        if mon:
            self.log.info("t = %.6g: %s", self.t, ", ".join(f"{k} {v:.3e}" for k, v in mon.items()))
        self.rs.nout += 1
        self._write_series()
        self.counters.wall["output"] += _time.perf_counter() - t0

    def _write_series(self) -> None:
        if self.outdir is None or not self.comm.is_root or not self.rs.series:
            return
        self.outdir.mkdir(parents=True, exist_ok=True)
        path = self.outdir / "conservation.csv"
        keys = list(self.rs.series[0])
        lines = [",".join(keys)] + [",".join(repr(r.get(k, float("nan"))) for k in keys) for r in self.rs.series]
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("\n".join(lines) + "\n")
        tmp.replace(path)

    # ---------------------------------------------------------------- checkpoints
    def _checkpoint_settings(self) -> dict:
        return dict(self.scene["checkpoint"])

    def _write_checkpoint(self, prefix: str = "checkpoint") -> Path | None:
        """One checkpoint set of the whole run state (collective); returns the index path."""
        if self.outdir is None:
            return None
        t0 = _time.perf_counter()
        number = self.rs.ncheck
        if prefix == "checkpoint":
            self.rs.ncheck += 1
            self.rs.check_ti = self.rs.ti
        self._write_series()
        state = self.rs.to_json()
        path = index_path(self.outdir, number, prefix)
        if self.comm.is_root:
            self.outdir.mkdir(parents=True, exist_ok=True)
        self.comm.barrier()
        cols = {f.name: self.p.local(f.name) for f in self.registry if f.checkpoint}
        write_checkpoint(self.comm, path, cols, state, self.scene.to_toml(), __version__)
        if prefix == "checkpoint" and self.comm.is_root:
            prune(self.outdir, int(self._checkpoint_settings()["keep"]))
        self.comm.barrier()
        self._wall_check = _time.monotonic()
        self.counters.wall["checkpoint"] += _time.perf_counter() - t0
        self.log.info("%s %s (t = %.6g, step %d)", "checkpoint" if prefix == "checkpoint" else "crash dump", path,
                      self.t, self.counters.steps)
        return path

    def _checkpoint_due(self) -> bool:
        ck = self._checkpoint_settings()
        if self.outdir is None:
            return False
        due = False
        if ck["every_steps"] and self.counters.steps % int(ck["every_steps"]) == 0:
            due = True
        if ck["every_time"]:  # at the first step at or past each multiple of every_time
            due = due or self._multiples(float(ck["every_time"]), self.rs.ti) > \
                self._multiples(float(ck["every_time"]), self.rs.check_ti)
        if ck["every_minutes"]:
            late = (_time.monotonic() - self._wall_check) >= 60.0 * float(ck["every_minutes"])
            due = due or self.comm.allreduce_max(1.0 if late else 0.0) > 0.0  # rank clocks differ: agree
        return due

    def _multiples(self, every: float, ti: int) -> int:
        """How many multiples k * every (k >= 1) lie at or before tick ti, with a relative
        1e-9 of slack so that a multiple that is an end or output time (3 x 0.1 = 0.3) counts."""
        return int(math.floor(self.rs.timeline.time(ti) / every * (1.0 + 1e-9)))

    def _on_signal(self, signum, frame) -> None:  # noqa: ARG002 - signal handler signature
        self._signal = int(signum)

    # ---------------------------------------------------------------- restart
    @classmethod
    def from_checkpoint(cls, path: str | Path, comm: Comm | None = None, outdir: str | Path | None = None,
                        overrides: tuple[str, ...] = (), scene: Scene | None = None,
                        extra_fields: tuple[Field, ...] = ()) -> Simulation:
        """Continue a run from a checkpoint index (any number of ranks).

        The scene is the checkpoint's own; ``overrides`` may change only the keys of
        RESTART_KEYS (the end time, the step limit, plots, the checkpoint cadence).  A scene
        given as well must be the checkpoint's (else CheckpointError).  Between rebuilds the
        lists are rebuilt wider by twice the largest displacement since the run's own last build
        (which the checkpoint holds), so they contain every pair the run's lists would, and the
        rebuild schedule and every sum are the run's: the continuation is bit-identical.
        """
        from gpmtree.problems import problem_schema
        from gpmtree.scene import SceneError, load_text

        comm = comm or get_comm()
        path = Path(path)
        index, cols = load_checkpoint(comm, path)
        for o in overrides:
            key = o.split("=", 1)[0].strip()
            if not any(key == k or (k.endswith(".") and key.startswith(k)) for k in RESTART_KEYS):
                raise InputError(f"--set {o}: {key} cannot change on restart (allowed: "
                                 f"{', '.join(k + '*' if k.endswith('.') else k for k in RESTART_KEYS)})")
        try:
            load_text(index.scene_toml, str(path), (), problem_schema=problem_schema)
        except SceneError as e:
            raise CheckpointError(f"{path}: its scene does not load in this version: {e}") from None
        ck_scene = load_text(index.scene_toml, str(path), overrides, problem_schema=problem_schema)
        if scene is not None:
            mine = load_text(scene.to_toml(), scene.path, overrides, problem_schema=problem_schema)
            if _physics(mine) != _physics(ck_scene):
                raise CheckpointError(f"{path}: written by another scene ({index.scene_toml.splitlines()[0][2:]}), "
                                      f"not {scene.path}")
        return cls(ck_scene, comm, outdir if outdir is not None else path.parent, extra_fields,
                   _restart=(index, cols))

    def _resume(self, index, cols: dict[str, np.ndarray]) -> None:
        need = {f.name for f in self.registry if f.checkpoint}
        have = {f["name"] for f in index.fields}
        if need != have:
            raise CheckpointError(f"{index.path}: its fields ({', '.join(sorted(have))}) are not the ones this "
                                  f"build and scene need ({', '.join(sorted(need))})")
        self.rs = RunState.from_json(index.run_state)
        self.rs.restarts += 1
        t_end = float(self.scene["time"]["t_end"])
        ti_end = self.rs.timeline.ticks(t_end)
        if ti_end >= 2**62:
            raise InputError(f"--set time.t_end={t_end}: too far for this run's time line")
        if ti_end < self.rs.ti:
            raise InputError(f"--set time.t_end={t_end}: before the checkpoint's time t = {self.t:.6g}")
        if ti_end != self.rs.outputs[-1]:
            self.rs.set_end(ti_end)
        p = Particles(self.ndim, self.registry, 0, halo=self.domain)
        self._p = p
        p.replace_local(cols)
        t0 = _time.perf_counter()
        self._migrate(np.ones(p.nloc))
        # wider lists (see from_checkpoint); the reference state of the validity check stays
        dmax = self.comm.allreduce_max(NeighbourList.max_displacement(p))
        widen = 2.0 * dmax * (1.0 + 1e-12) + 1e-300
        reach = self.comm.allreduce_max(float(np.max(p.h[: p.nloc], initial=0.0))) * (1.0 + self.skin) + widen
        self._make_ghosts(reach)
        self.tree, self.nl = build_neighbour_list(p, self.scheme.list_mode, self.skin, self.search_buffers,
                                                  widen=widen, reference=False)
        self.counters.wall["rebuild"] += _time.perf_counter() - t0
        if self.outdir is not None and self.scene["output"]["plots"] and self.comm.is_root:
            for rec in self.rs.snapshots:  # earlier sessions' outputs, for the plot (rank 0 draws it)
                try:
                    self._earlier_records.append(_record_from_snapshot(self.outdir / rec))
                except (OSError, ValueError, KeyError):   # removed or unreadable: the plot goes without
                    pass
        self.log.info("restarted from %s at t = %.6g, step %d", index.path, self.t, self.counters.steps)

    # ---------------------------------------------------------------- the run
    def run(self, progress: bool = True) -> dict:
        """Advance to time.t_end writing outputs; returns the metrics dictionary."""
        tm = self.scene["time"]
        t_end, max_steps = float(tm["t_end"]), int(tm["max_steps"])
        tl = self.rs.timeline
        outs = self.rs.outputs
        ti_end = outs[-1]
        wall0 = _time.perf_counter()
        self._steps0 = self.counters.steps
        self._updates0 = self.counters.updates
        bar = _progress(t_end, progress and self.comm.is_root, self.t)
        handlers = {}
        try:
            for s in (signal.SIGTERM, signal.SIGINT):
                handlers[s] = signal.signal(s, self._on_signal)
        except ValueError:  # not the main thread: no signal handling
            handlers = {}
        try:
            while True:
                if self.rs.nout < len(outs) and self.rs.ti >= outs[self.rs.nout]:
                    self._output()
                    continue
                if self.rs.ti >= ti_end:
                    self.rs.stopped = "t_end"
                    break
                if max_steps and self.counters.steps >= max_steps:
                    self.rs.stopped = "max_steps"
                    self.log.warning("time.max_steps = %d reached at t = %.6g, before t_end = %.6g: "
                                     "writing a final snapshot and stopping", max_steps, self.t, t_end)
                    self._output()
                    break
                sig = int(self.comm.allreduce_max(float(self._signal)))
                if sig:
                    ck = self._write_checkpoint()
                    name = signal.Signals(sig).name
                    raise Interrupted(f"{name} at t = {self.t:.6g}, step {self.counters.steps}: "
                                      f"checkpoint written to {ck}" if ck else
                                      f"{name} at t = {self.t:.6g}, step {self.counters.steps} "
                                      "(no output folder: no checkpoint)", sig)
                target = outs[self.rs.nout] if self.rs.nout < len(outs) else ti_end
                if self.bins is not None:
                    dt = self.substep(target)
                    self.check_health(dt)
                    if TimeBins.closed(self.rs):   # every particle synchronised
                        self._record_series()
                else:
                    k = tl.step_ticks(self.timestep())
                    if self.rs.ti + k >= target:
                        k = target - self.rs.ti
                    elif self.rs.ti + 2 * k > target:
                        k = max(1, (target - self.rs.ti) // 2)  # avoid a sliver step before an output
                    dt = tl.time(k)
                    self.step(dt, k)
                    self.check_health(dt)
                    if self.counters.steps % int(tm["rebuild_every"]) == 0:
                        self._record_series()
                if self._checkpoint_due():
                    self._write_checkpoint()
                if bar is not None:
                    bar.update(dt)
                    bar.set_postfix(step=self.counters.steps, dt=f"{dt:.3g}", refresh=False)
        finally:
            for s, h in handlers.items():
                signal.signal(s, h)
            if bar is not None:
                bar.close()
            self.rs.wall_total += _time.perf_counter() - wall0
        if not self.records or self.records[-1].t != self.t:
            self.records.append(self.state())
        return self.metrics(_time.perf_counter() - wall0)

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
            "stopped": self.rs.stopped, "restarts": self.rs.restarts,
            "errors": errors,
            "errors_at_outputs": list(self.rs.output_errors),
            "conservation": self.conservation_errors(),
            "monitors": self._monitor_summary(),
            **({"balance": {"solves": self.scheme.balance_solves,
                            "iterations_mean": self.scheme.balance_iterations / max(self.scheme.balance_solves, 1),
                            "residual_max": self.scheme.balance_residual_max}}
               if getattr(self.scheme, "balance_solves", 0) else {}),
            "conserved_totals": {"initial": dict(self.rs.conserved0), "final": self.conserved()},
            "steps": c.steps, "force_evaluations": c.evaluations, "rebuilds": c.rebuilds,
            "h_resets": c.h_resets, "fit_fallbacks": c.fit_fallbacks, "fit_failures": c.fit_failures,
            "refine": {"merges": c.merges, "splits": c.splits},
            "wall_time_s": wall, "wall_time_total_s": self.rs.wall_total, "wall_breakdown_s": dict(c.wall),
            "wall_parallel_s": dict(self.domain.wall),
            # this session's particle updates over this session's wall time
            "particle_updates": c.updates,
            "particle_updates_per_s": ((c.updates - self._updates0) / wall if wall > 0 else 0.0),
            **({"time_bins": self._bins_summary()} if self.bins is not None else {}),
            "mean_neighbours": self.comm.allreduce_sum(float(np.sum(self.p.nneigh))) / self.ntotal,
            "ghosts": int(self.comm.allreduce_sum(float(self.p.nghost))),
            "local_particles_per_rank": [int(x) for x in self.comm.allgather_counts(n)],
            "halo_bytes_per_refresh": int(self.comm.allreduce_sum(float(self.domain.plan.bytes_per_refresh))),
            "migrated_bytes": int(self.comm.allreduce_sum(float(self.domain.bytes_migrated))),
            "code_version": __version__,
        }

    def _bins_summary(self) -> dict:
        """Individual time steps: particle updates by time bin over the run (bin b: steps of
        2**-b of the segment, the output interval or dt_max) and the particles by bin now."""
        p, rs = self.p, self.rs
        now = TimeBins.histogram(self.comm, rs, p.local("tbin"))
        by_bin = sorted(rs.updates_by_bin.items(), key=lambda kv: int(kv[0]))
        return {"updates_by_bin": {k: int(v) for k, v in by_bin},
                "particles_by_bin": {str(k): int(now[k]) for k in np.flatnonzero(now)},
                "segment_length": rs.timeline.time(rs.seg_end - rs.seg_start),
                "updates_per_step": self.counters.updates / max(self.counters.steps, 1),
                **self._cost_line()}

    def _cost_line(self) -> dict:
        """This rank's wall time per individual step t = a + b n_active, fitted over the
        session's steps without a rebuild (a: the step's fixed cost, b: per active particle)."""
        s1, sn, st, snn, snt = self._step_cost
        det = s1 * snn - sn * sn
        if s1 < 2 or det <= 0.0:
            return {}
        b = (s1 * snt - sn * st) / det
        return {"step_cost_fixed_s": (st - b * sn) / s1, "step_cost_per_active_s": b,
                "step_cost_steps": int(s1)}

    def _monitor_summary(self) -> dict[str, dict[str, float]]:
        """The physics modules' monitored figures at the end and their maxima over the series."""
        now = self.monitors()
        return {"final": now, "max_over_run": {k: max([v, *(r[k] for r in self.rs.series if k in r)])
                                               for k, v in now.items()}}

    def finish(self, metrics: dict) -> list[str]:
        """Write metrics.json, the conservation series and the problem's plot (rank 0).  The
        plot gathers the output records' particles, subsampled to at most PLOT_MAX_PARTICLES."""
        if self.outdir is None:
            return []
        self._write_series()
        plots = self.scene["output"]["plots"]
        records = [gather_state(self.comm, r, PLOT_MAX_PARTICLES) for r in self.records] if plots else []
        if not self.comm.is_root:
            return []
        self.outdir.mkdir(parents=True, exist_ok=True)
        mpath = self.outdir / "metrics.json"
        tmp = mpath.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(metrics, indent=2, default=float) + "\n")
        tmp.replace(mpath)
        written = [str(mpath), str(self.outdir / "conservation.csv")]
        if plots:
            ppath = self.outdir / f"{self.scene['meta']['problem']}.png"
            earlier = [r for r in self._earlier_records if not records or r.t < records[0].t]
            self.problem.plot(self.scene, earlier + records, ppath)
            written.append(str(ppath))
        return written


def _physics(scene: Scene) -> str:
    """The scene without the keys a restart may change (for comparing two scenes)."""
    data = {s: dict(v) for s, v in scene.data.items()}
    for k in RESTART_KEYS:
        sec, _, key = k.partition(".")
        if key:
            data.get(sec, {}).pop(key, None)
        else:
            data.pop(sec, None)
    data.pop("checkpoint", None)
    return json.dumps(data, sort_keys=True, default=str)


def _record_from_snapshot(path: Path) -> State:
    s = read_snapshot(path)
    order = np.argsort(s.ids, kind="stable")
    arrays = {"pos": s.pos, "vel": s.vel, "rho": s.rho, "u": s.u, "pres": s.pressure, "mass": s.mass, "h": s.h,
              "ids": s.ids}
    return State.from_arrays(s.time, {k: v[..., order] for k, v in arrays.items()})


#: plots never gather more particles than this (a strided subsample of every rank beyond it)
PLOT_MAX_PARTICLES = 1_000_000


def gather_state(comm: Comm, s: State, max_total: int | None = None) -> State:
    """All ranks' particles of one record on every rank, sorted by ID (for plots and tests);
    with max_total, every rank contributes every k-th particle so that at most about
    max_total arrive."""
    arrays = s.arrays()
    if max_total is not None:
        total = int(comm.allreduce_sum(float(s.ids.size)))
        k = max(1, -(-total // max_total))
        if k > 1:
            arrays = {name: a[..., ::k] for name, a in arrays.items()}
    if comm.size > 1:
        names = list(arrays)
        rows = [np.atleast_2d(arrays[k]).astype(np.float64, copy=False) if arrays[k].dtype == np.float64
                else np.atleast_2d(np.ascontiguousarray(arrays[k]).view(np.float64)) for k in names]
        counts = [r.shape[0] for r in rows]
        a = comm.allgatherv(np.vstack(rows))
        out, row = {}, 0
        for k, c in zip(names, counts):
            block = a[row: row + c]
            row += c
            if arrays[k].dtype != np.float64:
                block = np.ascontiguousarray(block).view(arrays[k].dtype)
            out[k] = block if arrays[k].ndim == 2 else block[0]
        arrays = out
    order = np.argsort(arrays["ids"], kind="stable")
    return State.from_arrays(s.t, {k: np.ascontiguousarray(v[..., order]) if v.ndim == 1 else
                                   np.asfortranarray(v[:, order]) for k, v in arrays.items()})


def _progress(total: float, enabled: bool, start: float = 0.0):
    if not enabled:
        return None
    from tqdm import tqdm

    # disable=None: quiet when stderr is not a terminal
    bar = tqdm(total=total, disable=None, unit="t", unit_scale=False, dynamic_ncols=True,
               bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]")
    if start:
        bar.update(start)
    return bar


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


def resume_run(checkpoint: str | Path, overrides=(), outdir: str | Path | None = None, progress: bool = False,
               comm: Comm | None = None) -> tuple[Simulation, dict]:
    """Continue a run from a checkpoint, run it to its end, write its outputs; (sim, metrics)."""
    sim = Simulation.from_checkpoint(checkpoint, comm, outdir, tuple(overrides))
    metrics = sim.run(progress=progress)
    sim.finish(metrics)
    return sim, metrics
