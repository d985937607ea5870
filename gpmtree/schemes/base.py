"""The scheme contract shared by GPM and the reference SPH."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

from gpmtree.kernels import HydroRates
from gpmtree.neighbours import NeighbourList
from gpmtree.particles import Field, Particles


@dataclass(frozen=True)
class Physics:
    """What the schemes' kernels need of the scene's physics."""

    gamma: float
    alpha: float
    beta: float
    epsilon: float
    mhd: bool = False  # the store has the field b; the rates include db and divb
    tensile_correction: str = "none"  # reference SPMHD: "none" or "borve"
    nu: float = 0.0  # explicit kinematic viscosity (GPM gradient form, order >= 2)
    eta: float = 0.0  # explicit resistivity (idem)
    residual_rate: float = 0.0  # gamma: v (b) also relax to the fitted value at gamma nu/h^2 (eta/h^2)
    viscosity_switch: str = "none"  # "balsara" (GPM gradient form) | "reconstruct" (conservative form)
    isothermal: bool = False  # P = rho c^2 (u = c^2/(gamma - 1) held), c_s = c


@dataclass
class Scheme(ABC):
    order: int = 1
    name: ClassVar[str] = ""
    list_mode: ClassVar[str] = "gather"
    evolves_density: ClassVar[bool] = True

    def fields(self, ndim: int) -> list[Field]:
        """Per-particle fields this scheme needs beyond the core ones (declared in the run's
        registry, so the store allocates, reorders and exchanges them)."""
        return []

    @abstractmethod
    def rates(self, p: Particles, nl: NeighbourList, phys: Physics, rows=None) -> HydroRates:
        """Right-hand sides of the local particles (ghosts refreshed, prepare() called); with
        rows (0-based local indices, int32; the GPM schemes without the balance) those particles'
        only, compact (column k is particle rows[k])."""

    def prepare(self, p: Particles, nl: NeighbourList, phys: Physics, rows=None) -> None:
        """Bring derived fields up to date (EOS; SPH: summed density) before rates(); rows: the
        particles rates() will evaluate (None: all), so that only what they read is made."""
        p.eos(phys.gamma, phys.isothermal)
