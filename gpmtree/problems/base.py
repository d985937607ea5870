"""Shared pieces of the problem generators."""

from __future__ import annotations

from dataclasses import dataclass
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


class ProblemModule(Protocol):
    PARAMS: dict
    DESCRIPTION: str

    def initial_conditions(self, scene: Scene) -> Setup: ...
    def reference(self, scene: Scene, x: np.ndarray, t: float) -> dict: ...
    def errors(self, scene: Scene, state: State, t: float) -> dict: ...
    def plot(self, scene: Scene, records: list[State], path) -> None: ...


def box_of(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    d = scene["domain"]
    return np.asarray(d["origin"], dtype=float), np.asarray(d["box"], dtype=float)


def default_positions(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Positions from the scene's [particles] section and equal volumes box/N."""
    origin, box = box_of(scene)
    part = scene["particles"]
    n = tuple(int(v) for v in part["n"])
    pos = arrange(part["arrangement"], n, origin, box, part["jitter"], part["seed"])
    npart = pos.shape[1]
    return pos, np.full(npart, float(np.prod(box)) / npart)


def redundant_scatter(x: np.ndarray, v: np.ndarray, nbins: int, lo: float, length: float) -> float:
    """RMS deviation of v from its mean in bins of x: the scatter across redundant directions."""
    b = np.clip(((x - lo) / length * nbins).astype(int), 0, nbins - 1)
    cnt = np.bincount(b, minlength=nbins)
    mean = np.bincount(b, weights=v, minlength=nbins) / np.maximum(cnt, 1)
    return float(np.sqrt(np.mean((v - mean[b]) ** 2)))
