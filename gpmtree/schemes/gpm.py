"""Gradient Particle Hydrodynamics (Maron & Howes 2003 sec. 2.2, 3.1-3.2); fortran/gpm.f90."""

from __future__ import annotations

from typing import ClassVar

from gpmtree import kernels
from gpmtree.kernels import HydroRates
from gpmtree.neighbours import NeighbourList
from gpmtree.particles import Particles
from gpmtree.schemes.base import Physics, Scheme


class GPM(Scheme):
    name: ClassVar[str] = "gpm"
    list_mode: ClassVar[str] = "gather"
    evolves_density: ClassVar[bool] = True

    def rates(self, p: Particles, nl: NeighbourList, phys: Physics) -> HydroRates:
        return kernels.gpm_hydro(self.order, p.pos, p.vel, p.mass, p.rho, p.pres, p.cs, p.h,
                                 nl.offsets, nl.indices, phys.alpha, phys.beta, phys.epsilon)
