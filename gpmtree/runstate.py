"""The run state: everything the continuation of a run reads besides the particles.

Time is an integer count of ticks on a time line (as SWIFT's ``timeline.h`` and GADGET-4's
integer time do it), so that block time steps can follow: one tick is ``time_base``, a power
of two chosen so that the end time is about 2**60 ticks; t = ti * time_base.  A step is a
whole number of ticks (the CFL step rounded down to a tick, a relative change below 1e-15),
and output times are exact tick counts, so the outputs fall on the same step for any rank
count and after any restart.  The state is a plain dataclass that round-trips through JSON
(``to_json`` / ``from_json``) into the checkpoint's index.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

#: ticks in the end time, about (the time line reaches 2**62 ticks before an int64 overflows)
TICKS_LOG2 = 60


@dataclass(frozen=True)
class Timeline:
    time_base: float  # one tick, a power of two

    @classmethod
    def for_end(cls, t_end: float) -> Timeline:
        return cls(math.ldexp(1.0, math.ceil(math.log2(t_end)) - TICKS_LOG2))

    def ticks(self, t: float) -> int:
        """The tick nearest to time t (exact: time_base is a power of two)."""
        return int(round(t / self.time_base))

    def time(self, ti: int) -> float:
        return float(ti) * self.time_base

    def step_ticks(self, dt: float) -> int:
        """A step of at most dt, in whole ticks (at least one)."""
        return max(1, int(math.floor(dt / self.time_base)))


@dataclass
class Counters:
    steps: int = 0
    evaluations: int = 0
    rebuilds: int = 0
    h_resets: int = 0
    fit_fallbacks: int = 0
    fit_failures: int = 0
    merges: int = 0  # particle pairs merged (gpmtree.refine)
    splits: int = 0  # particles split in two
    updates: int = 0  # particle updates: active particles summed over steps (global: N per step)
    # divergence cleaning (gpmtree.physics.cleaning): applications, discrete-projection
    # iterations summed over them, the largest final relative residual of those solves
    cleanings: int = 0
    cleaning_iterations: int = 0
    cleaning_residual: float = 0.0
    wall: dict = field(default_factory=lambda: {"rebuild": 0.0, "rates": 0.0, "step": 0.0, "output": 0.0,
                                                "halo_refresh": 0.0, "prepare": 0.0, "kernel": 0.0,
                                                "checkpoint": 0.0})


#: RunState's integers that can pass 2**53 (written as strings)
_BIG_INTS = ("ti", "check_ti", "seg_start", "seg_end", "seg_tau")


@dataclass
class RunState:
    """Where a run is: time line and position on it, counters, reference totals, schedules."""

    time_base: float
    ti: int = 0  # current time in ticks
    ntotal: int = 0  # particles in all ranks
    next_id: int = 1  # the next unused particle ID (splits draw from it; none is reused)
    counters: Counters = field(default_factory=Counters)
    conserved0: dict = field(default_factory=dict)  # totals at t = 0
    volume0: float = 0.0  # sum of the initial volumes
    outputs: list = field(default_factory=list)  # the output schedule, in ticks (the end time last)
    nout: int = 0  # outputs written: index of the next one in ``outputs``, number of the next snapshot
    output_errors: list = field(default_factory=list)  # errors at each output written
    snapshots: list = field(default_factory=list)  # snapshot paths written, relative to the run folder
    series: list = field(default_factory=list)  # conservation time series (rows of totals)
    ncheck: int = 0  # number of the next checkpoint set
    check_ti: int = 0  # tick of the last checkpoint (every_time cadence)
    wall_total: float = 0.0  # wall time of the step loop over all sessions of the run
    restarts: int = 0
    stopped: str = ""  # "", "t_end" or "max_steps"
    # individual time steps (gpmtree.timebins): the open segment [seg_start, seg_end] of the
    # time line in 2**seg_depth sub-ticks, the current sub-tick, the active particles summed
    # since the last rebuild (the rebuild cadence) and over the run by time bin
    seg_start: int = 0
    seg_end: int = 0
    seg_depth: int = 0
    seg_tau: int = 0
    active_since_rebuild: int = 0
    updates_by_bin: dict = field(default_factory=dict)

    @property
    def timeline(self) -> Timeline:
        return Timeline(self.time_base)

    @property
    def t(self) -> float:
        return self.timeline.time(self.ti)

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        for k in _BIG_INTS:  # exact beyond 2**53 in any JSON reader
            d[k] = str(getattr(self, k))
        d["outputs"] = [str(o) for o in self.outputs]
        return d

    @classmethod
    def from_json(cls, d: dict) -> RunState:
        d = dict(d)
        d["counters"] = Counters(**d["counters"])
        for k in _BIG_INTS:
            if k in d:
                d[k] = int(d[k])
        d["outputs"] = [int(o) for o in d["outputs"]]
        return cls(**d)

    def set_end(self, ti_end: int) -> None:
        """A new end time (a restart's time.t_end): the outputs up to it stay, the new end is
        the last, so snapshots already written keep their numbers and none is overwritten."""
        if ti_end < self.ti:
            raise ValueError("the end lies before the current time")
        self.outputs = sorted({o for o in self.outputs if o <= ti_end} | {ti_end})
