"""Gravity as a physics module (issue "Gravity and collapse"): "none", "external", "self".

``physics.gravity`` selects the implementation; its keys live in the scene section
``[gravity]``.  Both active implementations

* add the gravitational acceleration to the store's ``acc`` in ``add_rates`` (after the
  scheme's rates), and keep the gravitational part alone in the field ``gacc`` (snapshot
  ``/PartType0/Acceleration``, ndim components) and the potential in ``pot`` (snapshot
  ``/PartType0/Potential``), both of the last force evaluation (kdk: at the drifted positions,
  which are the step's final ones);
* add a potential-energy term (kind "energy", so it joins the total energy of
  gpmtree.diagnostics): ``m Phi`` for an external field, ``m Phi / 2`` for self-gravity (every
  pair counted once);
* limit the step as GADGET-2 does (Springel 2005 eq. 34): dt_i = sqrt(2 eta eps_i / |g_i|),
  with g the gravitational acceleration alone (the hydrodynamics has its CFL) and eps_i the
  particle's kernel support h_i for an external field, its softening length for self-gravity.

External potentials (gpmtree.gravity, fortran/gravity.f90), G from ``gravity.G`` (code units,
default 1): ``point_mass`` the smoothed point mass of Maron & Howes (2003) eq. 19,
a = -G M / r^2 (1 - exp(-(r/r0)^3)) r_hat with Phi(inf) = 0; ``uniform`` a = g (a constant
vector, Phi = -g.x); ``harmonic`` a = -omega^2 (x - centre), Phi = omega^2 |x - centre|^2 / 2
(G does not enter the last two).  No tree walk.  In 1-D and 2-D the positions are the plane
z = 0 (y = 0) of the 3-D field, so ``centre`` and ``g`` have domain.dim components.

Self-gravity: see :class:`SelfGravity`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from gpmtree import gravity as grav
from gpmtree.diagnostics import Term
from gpmtree.keys import LIST_FLOAT, Key, PerDim
from gpmtree.particles import VECTOR, Field
from gpmtree.physics.base import PhysicsModule

if TYPE_CHECKING:
    from gpmtree.driver import Simulation
    from gpmtree.particles import Particles

#: the keys every active implementation has
_COMMON: dict[str, Key] = {
    "G": Key(float, 1.0, "gravitational constant in code units", lo=0.0, lo_open=True),
    "eta": Key(float, 0.025, "accuracy of the gravitational step dt = sqrt(2 eta eps / |g|) "
               "(GADGET-2's ErrTolIntAccuracy)", lo=0.0, lo_open=True),
}


def pad3(pos: np.ndarray) -> np.ndarray:
    """Positions (ndim, n) as (3, n) Fortran-ordered, zero beyond ndim (the plane z = 0)."""
    ndim, n = pos.shape
    if ndim == 3:
        return np.asfortranarray(pos, dtype=np.float64)
    out = np.zeros((3, n), dtype=np.float64, order="F")
    out[:ndim] = pos
    return out


def step_limit(sim: "Simulation", length: np.ndarray, eta: float) -> float:
    """min_i sqrt(2 eta length_i / |g_i|) over all ranks (inf where g = 0)."""
    p, n = sim.p, sim.p.nloc
    g = np.sqrt(np.sum(p.gacc[:, :n] ** 2, axis=0))
    with np.errstate(divide="ignore"):
        dt = np.sqrt(2.0 * eta * length[:n] / g)
    return -sim.comm.allreduce_max(-float(np.min(dt, initial=np.inf)))


class NoGravity(PhysicsModule):
    kind: ClassVar[str] = "gravity"
    SECTION: ClassVar[str] = "gravity"


class _Gravity(PhysicsModule):
    """What the external and the self-gravity share: fields, rates, step limit."""

    kind: ClassVar[str] = "gravity"
    SECTION: ClassVar[str] = "gravity"
    #: factor of the potential-energy term: 1 (external), 1/2 (self: pairs counted once)
    energy_factor: ClassVar[float] = 1.0

    def fields(self, ndim: int) -> list[Field]:
        # local only (ghosts never need them); checkpointed, so that a restart's energy term
        # and the relative opening criterion's |a_old| are those of the run
        return [
            Field("gacc", VECTOR, ghost=False, snapshot="Acceleration",
                  doc="gravitational acceleration (part of acc), last evaluation"),
            Field("pot", ghost=False, snapshot="Potential", record=True,
                  doc="gravitational potential Phi per unit mass, last evaluation"),
        ]

    def terms(self, ndim: int, periodic: np.ndarray) -> list[Term]:
        f = self.energy_factor
        return [Term("potential", "energy", lambda p: f * p.mass[: p.nloc] * p.pot[: p.nloc])]

    def field(self, sim: "Simulation") -> tuple[np.ndarray, np.ndarray]:
        """Gravitational acceleration (ndim, nloc) and potential (nloc,) of the local particles."""
        raise NotImplementedError

    def add_rates(self, sim: "Simulation") -> None:
        p, n = sim.p, sim.p.nloc
        acc, pot = self.field(sim)
        p.gacc[...] = acc
        p.pot[...] = pot
        p.acc[:, :n] += acc

    def softening_length(self, p: "Particles") -> np.ndarray:
        return p.h

    def timestep(self, sim: "Simulation") -> float:
        return step_limit(sim, self.softening_length(sim.p), float(self.cfg["eta"]))


class ExternalGravity(_Gravity):
    """A fixed external potential (module docstring); no tree walk."""

    choice: ClassVar[str] = "external"
    SCHEMA: ClassVar[dict[str, Key]] = {
        **_COMMON,
        "potential": Key(str, "point_mass", "external potential: eq. 19's smoothed point mass, a "
                         "uniform field or a harmonic well",
                         choices=("point_mass", "uniform", "harmonic")),
        "mass": Key(float, 1.0, "point_mass: the mass M of eq. 19", lo=0.0),
        "r0": Key(float, 0.1, "point_mass: the smoothing radius r0 of eq. 19", lo=0.0, lo_open=True),
        "centre": Key(LIST_FLOAT, PerDim(0.0), "point_mass, harmonic: the centre", length="dim"),
        "g": Key(LIST_FLOAT, PerDim(0.0), "uniform: the acceleration vector g", length="dim"),
        "omega": Key(float, 1.0, "harmonic: the angular frequency omega", lo=0.0),
    }

    def potential_at(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(acc (ndim, n), Phi (n,)) of the scene's potential at positions pos (ndim, n)."""
        c = self.cfg
        ndim = pos.shape[0]
        x = pad3(pos)
        kind = c["potential"]
        if kind == "point_mass":
            acc, pot = grav.external_point_mass(x, float(c["G"]) * float(c["mass"]), float(c["r0"]),
                                                pad3(np.reshape(c["centre"], (ndim, 1)))[:, 0])
        elif kind == "uniform":
            acc, pot = grav.external_uniform(x, pad3(np.reshape(c["g"], (ndim, 1)))[:, 0])
        else:
            acc, pot = grav.external_harmonic(x, float(c["omega"]),
                                              pad3(np.reshape(c["centre"], (ndim, 1)))[:, 0])
        return acc[:ndim], pot

    def field(self, sim: "Simulation") -> tuple[np.ndarray, np.ndarray]:
        p = sim.p
        return self.potential_at(p.pos[:, : p.nloc])
