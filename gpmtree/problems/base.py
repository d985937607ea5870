"""Shared pieces of the problem generators."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from gpmtree.ics import arrange
from gpmtree.scene import Scene


@dataclass
class Setup:
    """Initial particles: positions (ndim, N), volumes (mass = rho * vol) and fields."""

    pos: np.ndarray
    vol: np.ndarray
    rho: np.ndarray
    vel: np.ndarray
    u: np.ndarray
    # fields of the physics modules by store name (e.g. "b": (ndim, N)), read by their initial()
    fields: dict = field(default_factory=dict)
    # boundary particles (bool, N) that keep their initial state: no rates, no motion; given
    # only by a problem whose fixed_particles(scene) is true
    fixed: np.ndarray | None = None


@dataclass
class State:
    """A copy of the local particles at one time, for errors and plots."""

    t: float
    pos: np.ndarray
    vel: np.ndarray
    rho: np.ndarray
    u: np.ndarray
    pres: np.ndarray
    mass: np.ndarray
    h: np.ndarray
    ids: np.ndarray
    # further recorded fields by name (the registry's ``record`` fields beyond the above)
    extra: dict = field(default_factory=dict)

    #: the named array attributes, in constructor order
    ARRAYS = ("pos", "vel", "rho", "u", "pres", "mass", "h", "ids")

    def arrays(self) -> dict[str, np.ndarray]:
        return {**{k: getattr(self, k) for k in self.ARRAYS}, **self.extra}

    @classmethod
    def from_arrays(cls, t: float, arrays: dict[str, np.ndarray]) -> "State":
        return cls(t, *(arrays[k] for k in cls.ARRAYS), extra={k: v for k, v in arrays.items()
                                                                if k not in cls.ARRAYS})


@dataclass
class Reducer:
    """Global reductions over ranks for error measures (a serial run reduces over nothing)."""

    comm: object = None  # gpmtree.parallel.Comm

    def sum(self, x):
        return x if self.comm is None else self.comm.allreduce_sum(x)

    def max(self, x: float) -> float:
        return float(x) if self.comm is None else self.comm.allreduce_max(float(x))

    def mean(self, x: np.ndarray) -> float:
        """Mean over all ranks, a reproducible sum (the same bits for any rank count)."""
        from gpmtree.parallel.reduce import exact_sums

        tot = exact_sums(self.comm, [np.asarray(x, dtype=np.float64).reshape(-1), np.ones(np.size(x))])
        return float(tot[0] / tot[1])

    def amax(self, x: np.ndarray) -> float:
        return self.max(float(np.max(x, initial=-np.inf)))


class ProblemModule(Protocol):
    PARAMS: dict
    DESCRIPTION: str

    def count(self, scene: Scene) -> int: ...
    def initial_conditions(self, scene: Scene, start: int, stop: int) -> Setup: ...
    def reference(self, scene: Scene, x: np.ndarray, t: float) -> dict: ...
    def errors(self, scene: Scene, state: State, t: float, red: Reducer) -> dict: ...
    def plot(self, scene: Scene, records: list[State], path) -> None: ...


def box_of(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    d = scene["domain"]
    return np.asarray(d["origin"], dtype=float), np.asarray(d["box"], dtype=float)


def lattice_count(scene: Scene) -> int:
    """Number of particles of the scene's [particles] arrangement."""
    return int(np.prod([int(v) for v in scene["particles"]["n"]]))


def default_positions(scene: Scene, start: int = 0, stop: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Positions [start, stop) from the scene's [particles] section and equal volumes box/N."""
    origin, box = box_of(scene)
    part = scene["particles"]
    n = tuple(int(v) for v in part["n"])
    pos = arrange(part["arrangement"], n, origin, box, part["jitter"], part["seed"], start, stop)
    return pos, np.full(pos.shape[1], float(np.prod(box)) / lattice_count(scene))


def redundant_scatter(x: np.ndarray, v: np.ndarray, nbins: int, lo: float, length: float,
                      red: Reducer | None = None) -> float:
    """RMS deviation of v from its mean in bins of x: the scatter across redundant directions."""
    from gpmtree.parallel.reduce import exact_grouped_sums

    red = red or Reducer()
    b = np.clip(((x - lo) / length * nbins).astype(int), 0, nbins - 1)
    cnt = red.sum(np.bincount(b, minlength=nbins).astype(np.float64))   # integers: exact
    mean = exact_grouped_sums(red.comm, b, v, nbins) / np.maximum(cnt, 1)
    return float(np.sqrt(red.mean((v - mean[b]) ** 2)))
