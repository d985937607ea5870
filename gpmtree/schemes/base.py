"""The scheme contract shared by GPM and the reference SPH."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from gpmtree.kernels import HydroRates
from gpmtree.neighbours import NeighbourList
from gpmtree.particles import Particles


@dataclass(frozen=True)
class Physics:
    gamma: float
    alpha: float
    beta: float
    epsilon: float


@dataclass
class Scheme:
    order: int = 1
    name: ClassVar[str] = ""
    list_mode: ClassVar[str] = "gather"
    evolves_density: ClassVar[bool] = True

    def rates(self, p: Particles, nl: NeighbourList, phys: Physics) -> HydroRates:  # pragma: no cover
        raise NotImplementedError("abstract")

    def prepare(self, p: Particles, nl: NeighbourList, phys: Physics) -> None:
        """Bring derived fields up to date (EOS; SPH: summed density) before rates()."""
        p.eos(phys.gamma)
