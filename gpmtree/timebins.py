"""Individual time steps: a power-of-two hierarchy of time bins, kick-drift-kick per particle
(Maron & Howes 2003 sec. 3.4; the block steps of GADGET-2/4 and SWIFT).  ``time.stepping =
"individual"``.

Time line.  Between two synchronisation points (t = 0, every output time, and at most
``time.dt_max`` apart) the run opens a *segment* [S, E] of the integer time line
(gpmtree.runstate) and divides it into 2**K sub-ticks, K = min(DEPTH, floor(log2(E - S))); sub-tick
tau sits at tick S + floor(tau (E - S) / 2**K), so the segment ends exactly at E.  A particle's
step is 2**b sub-ticks and begins at a multiple of its own length, so the bins nest and every
particle is synchronised at E.  The run advances from one step end to the next (the earliest
end over all ranks) and evaluates only the particles whose step ends there (the *active* ones).

Integration (kdk per particle; the global kdk when every particle shares one step).  A particle
that begins a step of length D at t0 keeps its values there, f0 (velocity, density, energy, the
field: every evolved field but the position; fields ``<name>_0``), and its rates r0 (the store's
rate fields, which only its own evaluations overwrite).  Within the step its predicted values,
which its neighbours' fits read, are f0 + (t - t0) r0, and its position drifts with the
half-kicked velocity v0 + D a0 / 2.  At t0 + D it is evaluated and kicked,
f = f0 + D (r0 + r1) / 2.

Step of a particle: the strict CFL of appendix D, cfl s_i / max(v_sig,i, v_rel,i) (v_sig =
(c_s^2 + v_A^2)^(1/2) with MHD: the physics' signal speeds in quadrature; and at least the
neighbours' signal max_j (c_i + c_j)/2 + 3/2 max(0, -w_ij), gpmtree.tree.rows_signal_speed:
with one global step the hot particles' own steps bound everyone's, with individual steps a cold
particle beside hot gas must see their signal itself, or a blast overruns it), the acceleration
criterion acc_factor (h_i / |a_i|)^(1/2), the physics' own (gravity: (2 eta eps_i / |g_i|)^(1/2);
one for all where a physics has no per-particle limit), then the largest power of two sub-ticks
not above it that divides the current sub-tick.

Limiter (``time.limiter``, Saitoh & Makino 2009).  After the active particles take their new
steps, every particle whose bin (its step, field ``tbin``) exceeds LIMIT times the shortest among
its neighbours' (within h_i, ghosts included) is moved to the largest power of two within that
bound: an active one at once; an inactive one is woken, its step now ending at the first
multiple of the new bin after the current time, its position drifting from then with the half kick of the shorter step
(the closing kick uses the step actually taken, as in SWIFT's limiter).  Without it a cold
particle on a long step does not see a blast arrive until its step ends.

Bit-for-bit: every operation here is per particle or an exact minimum over ranks, and the
neighbour minimum is over the geometric neighbours (gpmtree.tree.rows_min_within), so a run
gives the same bits for any rank count and after a restart.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gpmtree.errors import InstabilityError
from gpmtree.particles import Field, Registry
from gpmtree.tree import rows_min_within, rows_signal_speed

if TYPE_CHECKING:
    from gpmtree.driver import Simulation
    from gpmtree.runstate import RunState

#: sub-ticks of a segment: at most 2**DEPTH (48 bins below the longest step)
DEPTH = 48
#: the limiter's factor between neighbouring steps
LIMIT = 4


def _floor_pow2(x: np.ndarray) -> np.ndarray:
    """int64: the largest power of two <= x (x >= 1, float or int), exactly."""
    _, e = np.frexp(np.asarray(x, dtype=np.float64))   # x = m 2**e, m in [0.5, 1)
    return np.left_shift(np.int64(1), (e - 1).astype(np.int64))


def _lowbit(tau: int) -> int:
    """The largest power of two dividing tau (tau = 0: unbounded)."""
    return tau & -tau if tau else 1 << 62


class TimeBins:
    """Block time steps of one run (see the module docstring)."""

    def __init__(self, scene, registry: Registry):
        tm = scene["time"]
        self.cfl = float(tm["cfl"])
        self.acc_factor = float(tm["acc_factor"])
        self.limiter = bool(tm["limiter"])
        self.dt_max = float(tm["dt_max"])
        evolved = registry.evolved()
        kicked = {f for f, _ in evolved}
        self.drift = [(f, r) for f, r in evolved if r in kicked]    # positions, with the velocity
        self.kicks = [(f, r) for f, r in evolved if r not in kicked]
        self._registry = registry

    def fields(self) -> list[Field]:
        out = [Field(f + "_0", self._registry[f].ncomp, ghost=False,
                     doc=f"{f} at the start of the particle's step (individual time steps)")
               for f, _ in self.kicks]
        return out + [
            Field("tbeg", dtype=np.int64, ghost=False, doc="sub-tick where the particle's step began"),
            Field("tend", dtype=np.int64, ghost=False, doc="sub-tick where the particle's step ends"),
            Field("tbin", dtype=np.int64,
                  doc="the particle's time bin: its step in sub-ticks, or the shorter one the limiter "
                      "woke it to (ghosts too: the limiter's neighbour minimum)"),
        ]

    # ------------------------------------------------------------------ time line
    @staticmethod
    def unit(rs: "RunState") -> float:
        """Length of one sub-tick of the open segment (time units)."""
        return rs.timeline.time(rs.seg_end - rs.seg_start) / float(1 << rs.seg_depth)

    @staticmethod
    def tick(rs: "RunState", tau: int) -> int:
        """The time-line tick of sub-tick tau of the open segment (exact integers)."""
        return rs.seg_start + (tau * (rs.seg_end - rs.seg_start) >> rs.seg_depth)

    @staticmethod
    def histogram(comm, rs: "RunState", steps: np.ndarray) -> np.ndarray:
        """int64 (DEPTH + 1,): steps (sub-ticks, >= 1) by bin b = depth - floor(log2 step) (0:
        the whole segment), summed over all ranks (collective)."""
        level = rs.seg_depth - np.frexp(steps.astype(np.float64))[1] + 1
        return comm.allreduce_sum_int(np.bincount(level, minlength=DEPTH + 1)[:DEPTH + 1])

    @staticmethod
    def closed(rs: "RunState") -> bool:
        return rs.seg_end <= rs.seg_start or rs.seg_tau >= (1 << rs.seg_depth)

    def open_segment(self, sim: "Simulation", next_sync: int) -> None:
        """All particles are synchronised at the current tick: a new segment up to next_sync
        (the next output) or dt_max; every particle begins a step."""
        rs = sim.rs
        end = next_sync
        if self.dt_max > 0.0:
            end = min(end, rs.ti + max(1, rs.timeline.step_ticks(self.dt_max)))
        rs.seg_start, rs.seg_end = rs.ti, end
        rs.seg_depth = min(DEPTH, (end - rs.ti).bit_length() - 1)
        rs.seg_tau = 0
        p, n = sim.p, sim.p.nloc
        rows = np.arange(n, dtype=np.int32)
        p.local("tbeg")[...] = 0
        self.begin(sim, rows, 0)
        if self.limiter:
            self._limit(sim, 0)

    # ------------------------------------------------------------------ one step of the run
    def half_kicked(self, sim: "Simulation") -> np.ndarray:
        """The velocities the local positions drift with, v0 + D a0 / 2 (ndim, nloc)."""
        p, u = sim.p, self.unit(sim.rs)
        span = (p.local("tend") - p.local("tbeg")).astype(np.float64) * u
        return p.local("vel_0") + (0.5 * span) * p.local("acc")

    def next_end(self, sim: "Simulation") -> int:
        """The earliest step end over all ranks (sub-ticks; exact: below 2**53)."""
        tend = sim.p.local("tend")
        return int(sim.comm.allreduce_min(float(np.min(tend, initial=1 << sim.rs.seg_depth))))

    def advance(self, sim: "Simulation", tau_next: int, vh: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Drift every local particle to tau_next, evaluate and kick the active ones, give them
        new steps and apply the limiter; returns the active rows and the steps they ended
        (sub-ticks)."""
        rs, p = sim.rs, sim.p
        u = self.unit(rs)
        dt = (tau_next - rs.seg_tau) * u
        tbeg, tend = p.local("tbeg"), p.local("tend")
        for f, _ in self.drift:
            p.local(f)[...] += dt * vh
        since = (tau_next - tbeg).astype(np.float64) * u
        for f, r in self.kicks:      # the predicted state (what the neighbours' fits read)
            p.local(f)[...] = p.local(f + "_0") + since * p.local(r)
        act = np.flatnonzero(tend == tau_next).astype(np.int32)
        r0 = {r: p.local(r)[..., act].copy() for _, r in self.kicks}
        sim.evaluate(rows=act)
        half = 0.5 * since[act]
        for f, r in self.kicks:
            p.local(f)[..., act] = p.local(f + "_0")[..., act] + half * (r0[r] + p.local(r)[..., act])
        done = tau_next - tbeg[act]
        rs.seg_tau = tau_next
        rs.ti = self.tick(rs, tau_next)
        if self.closed(rs):      # every particle is synchronised: the next segment gives the steps
            return act, done
        self.begin(sim, act, tau_next)
        if self.limiter:
            self._limit(sim, tau_next)
        return act, done

    # ------------------------------------------------------------------ steps
    def begin(self, sim: "Simulation", rows: np.ndarray, tau: int) -> None:
        """The particles rows begin a step at sub-tick tau with their current values and rates."""
        p = sim.p
        for f, _ in self.kicks:
            p.local(f + "_0")[..., rows] = p.local(f)[..., rows]
        step = self.steps(sim, rows, tau)
        p.local("tbeg")[rows] = tau
        p.local("tend")[rows] = tau + step
        p.local("tbin")[rows] = step

    def wanted(self, sim: "Simulation", rows: np.ndarray) -> np.ndarray:
        """The step each of the particles rows asks for (time units; module docstring)."""
        p, nl = sim.p, sim.nl
        speed = p.cs[rows]
        for m in sim.physics:
            s = m.signal_speed(p)
            if s is not None:
                speed = np.sqrt(speed**2 + s[rows] ** 2)
        # the neighbours' signal (a cold particle beside hot gas; an approaching pair): with one
        # step for all the hot particles' own steps bound everyone's, here each must see it
        speed = np.maximum(speed, rows_signal_speed(p.pos, p.vel, p.cs, p.h, nl.offsets, nl.indices, rows))
        with np.errstate(divide="ignore", invalid="ignore"):
            dt = self.cfl * sim.cfl_length(rows) / np.maximum(speed, p.vrel[rows])
            if self.acc_factor > 0.0:
                a = np.sqrt(np.sum(p.acc[:, rows] ** 2, axis=0))
                dt = np.minimum(dt, self.acc_factor * np.sqrt(p.h[rows] / a))
        for m in sim.physics:
            dt = np.minimum(dt, m.particle_timestep(sim, rows))
        return dt

    def steps(self, sim: "Simulation", rows: np.ndarray, tau: int) -> np.ndarray:
        """Power-of-two steps (sub-ticks) for the particles rows beginning at sub-tick tau
        (collective: a step below the finest bin on any rank stops every rank together)."""
        rs = sim.rs
        top = min(1 << rs.seg_depth, _lowbit(tau))
        ratio = self.wanted(sim, rows) / self.unit(rs) if rows.size else np.zeros(0)
        bad = ~(ratio >= 1.0)         # (NaN too)
        first = float(np.min(sim.p.ids[rows[bad]])) if bad.any() else np.inf
        first = sim.comm.allreduce_min(first)
        if first < np.inf:
            raise InstabilityError(f"the time step of particle ID {int(first)} fell below the finest time "
                                   f"bin ({self.unit(rs):.3g}) at t = {sim.t:.6g}")
        return np.minimum(_floor_pow2(np.minimum(ratio, float(top))), top)

    def _limit(self, sim: "Simulation", tau: int) -> None:
        """Saitoh & Makino's limiter (module docstring)."""
        p, nl = sim.p, sim.nl
        while True:   # to the fixed point: a bin cut can put a neighbour over the bound
            tbeg, tend, tbin = p.local("tbeg"), p.local("tend"), p.local("tbin")
            p.refresh_ghosts(("tbin",))
            near = rows_min_within(p.pos, p.h, p.tbin, nl.offsets, nl.indices)
            cap = _floor_pow2(LIMIT * near)
            over = tbin > cap
            if sim.comm.allreduce_max(1.0 if np.any(over) else 0.0) == 0.0:
                return
            self._cut(over, cap, tbeg, tend, tbin, tau)

    @staticmethod
    def _cut(over, cap, tbeg, tend, tbin, tau: int) -> None:
        """Move the particles over the bound to the bin cap (at once, or woken)."""
        tbin[over] = cap[over]
        now = over & (tbeg == tau)            # began at tau: the shorter step at once
        tend[now] = tau + cap[now]
        woken = np.flatnonzero(over & (tbeg < tau))
        c, b = cap[woken], tbeg[woken]
        end = b + c * ((tau - b) // c + 1)    # the first multiple of the new bin after tau
        tend[woken] = np.minimum(end, tend[woken])
