"""Ideal MHD (Maron & Howes 2003 eqs. 6-7, 17), Gaussian units: magnetic pressure b^2/8pi,
Lorentz force (curl b) x b/(4 pi rho), Alfven speed v_A = |b|/sqrt(4 pi rho).

The field b is a store field of ndim components (like the velocity; snapshots write it as
``/PartType0/MagneticField`` (N, 3), zero-padded), evolved by the induction rate ``db`` that
the scheme computes in the same fit as the hydrodynamics (fortran/gpm.f90, fortran/sph.f90).
The module declares b, db and the fitted divergence ``divb``; the magnetic energy
V b^2/(8 pi) joins the total energy; the Alfven speed joins the CFL signal speed (the fast
speed is at most sqrt(c_s^2 + v_A^2)); every output reports the divergence monitor
h|div b|/|b| (mean and maximum over the particles: the figure the SPMHD and GIZMO papers quote).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from gpmtree.diagnostics import Term
from gpmtree.keys import Key
from gpmtree.particles import VECTOR, Field
from gpmtree.physics.base import PhysicsModule

if TYPE_CHECKING:
    from gpmtree.driver import Simulation
    from gpmtree.particles import Particles
    from gpmtree.problems.base import Setup

FOUR_PI = 4.0 * np.pi


def divb_monitor(h: np.ndarray, divb: np.ndarray, b: np.ndarray) -> np.ndarray:
    """h |div b| / |b| per particle (0 where b = 0)."""
    bmag = np.sqrt(np.sum(b * b, axis=0))
    return np.divide(h * np.abs(divb), bmag, out=np.zeros_like(bmag), where=bmag > 0.0)


class NoMHD(PhysicsModule):
    kind: ClassVar[str] = "mhd"
    SECTION: ClassVar[str] = "mhd"


class IdealMHD(PhysicsModule):
    kind: ClassVar[str] = "mhd"
    choice: ClassVar[str] = "ideal"
    SECTION: ClassVar[str] = "mhd"
    SCHEMA: ClassVar[dict[str, Key]] = {
        "tensile_correction": Key(str, "none", "reference SPMHD only: 'borve' subtracts b (div b)/rho "
                                  "(Borve et al. 2001): a uniform field's tension becomes an isotropic "
                                  "pressure (no tensile clumping); breaks exact conservation",
                                  choices=("none", "borve")),
    }
    MONITORS: ClassVar[tuple[str, ...]] = ("divb_mean", "divb_max")

    def fields(self, ndim: int) -> list[Field]:
        return [
            Field("b", VECTOR, evolved_by="db", refresh=True, snapshot="MagneticField", record=True,
                  doc="magnetic field (Gaussian units)"),
            Field("db", VECTOR, ghost=False, doc="db/dt (induction)"),
            Field("divb", ghost=False, snapshot="DivergenceOfMagneticField", record=True,
                  doc="fitted div b at the last evaluation"),
        ]

    def terms(self, ndim: int, periodic: np.ndarray) -> list[Term]:
        return [Term("magnetic", "energy",
                     lambda p: p.mass[: p.nloc] / p.rho[: p.nloc] * np.sum(p.b[:, : p.nloc] ** 2, axis=0)
                     / (2.0 * FOUR_PI))]

    def initial(self, p: "Particles", setup: "Setup") -> None:
        b = setup.fields.get("b")
        if b is None:
            raise ValueError("physics.mhd = true, but the problem sets no magnetic field")
        p.set("b", np.asarray(b, dtype=np.float64).reshape(p.ndim, -1))

    def setup_defect(self, setup: "Setup", offset: int = 0) -> str | None:
        b = setup.fields.get("b")
        if b is None:
            return "physics.mhd = true, but the problem sets no magnetic field"
        bad = ~np.all(np.isfinite(np.asarray(b, dtype=float).reshape(setup.pos.shape[0], -1)), axis=0)
        if np.any(bad):
            return f"magnetic field not finite at particle {offset + int(np.argmax(bad)) + 1}"
        return None

    def signal_speed(self, p: "Particles") -> np.ndarray:
        n = p.nloc
        return np.sqrt(np.sum(p.b[:, :n] ** 2, axis=0) / (FOUR_PI * p.rho[:n]))

    def monitor(self, sim: "Simulation") -> dict[str, float]:
        p, n = sim.p, sim.p.nloc
        m = divb_monitor(p.h[:n], p.divb, p.b[:, :n])
        return {"divb_mean": sim.reducer.mean(m), "divb_max": sim.reducer.amax(m)}
