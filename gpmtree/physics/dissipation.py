"""Explicit viscosity and resistivity (Maron & Howes 2003 sec. 3.2.2): nu lap v and eta lap b
from the Laplacian of the second-order fit (fortran/gpm.f90, gradient form), with the heating
that keeps the total energy (nu |grad v|^2 + eta |grad b|^2/(4 pi rho)).

``physics.dissipation = "explicit"`` with ``[dissipation] viscosity`` (kinematic nu) and
``resistivity`` (eta, MHD only).  The least-squares Laplacian alone (``residual_rate = 0``, the
paper's) has growing modes: eigenvalues up to +0.47 nu/h^2 on the lattice and +0.2 nu/h^2 on
pseudo-random particles, on fields the fit cannot represent, so real viscosity makes particle
noise grow from round-off (the paper's "slowly growing instability"; 64 x 16 lattice: blown up
by 9 e-folds).  ``residual_rate = gamma`` (default 1) also relaxes v and b toward their fitted
values at gamma nu/h^2 and gamma eta/h^2, which leaves no growing mode on lattice, pseudo-random
or random particles and moves a resolved wave's decay rate by O((kh)^2) (5e-4 at k h = 0.63).  Only the GPM gradient form at order >= 2 has the second
derivatives; other schemes are refused.  The module adds the diffusion limit to the time step,
dt <= diffusion_cfl s^2 / max(nu, eta), s the nearest-neighbour separation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from gpmtree.keys import Key
from gpmtree.physics.base import PhysicsModule

if TYPE_CHECKING:
    from gpmtree.driver import Simulation


class NoDissipation(PhysicsModule):
    kind: ClassVar[str] = "dissipation"
    SECTION: ClassVar[str] = "dissipation"


class ExplicitDissipation(PhysicsModule):
    kind: ClassVar[str] = "dissipation"
    choice: ClassVar[str] = "explicit"
    SECTION: ClassVar[str] = "dissipation"
    SCHEMA: ClassVar[dict[str, Key]] = {
        "viscosity": Key(float, 0.0, "kinematic viscosity nu (nu lap v)", lo=0.0),
        "resistivity": Key(float, 0.0, "magnetic diffusivity eta (eta lap b; MHD only)", lo=0.0),
        "diffusion_cfl": Key(float, 0.1, "time-step factor of the diffusion limit s^2/max(nu, eta)",
                             lo=0.0, lo_open=True, hi=0.5),
        "residual_rate": Key(float, 1.0, "gamma: v and b also relax toward their fitted values at "
                             "gamma nu/h^2 and gamma eta/h^2, which removes the growing modes of the "
                             "least-squares Laplacian (0: the paper's Laplacian alone)", lo=0.0),
    }

    @classmethod
    def scene_defect(cls, data) -> tuple[str, str] | None:
        sc, ds = data["scheme"], data["dissipation"]
        if sc["name"] != "gpm" or sc["form"] != "gradient" or sc["order"] < 2:
            return ("physics.dissipation", "physics.dissipation = 'explicit' needs the Laplacian of the GPM "
                    "gradient form at scheme.order >= 2")
        if ds["resistivity"] > 0.0 and not data["physics"]["mhd"]:
            return ("dissipation.resistivity", f"dissipation.resistivity = {ds['resistivity']} needs "
                    "physics.mhd = true")
        return None

    def timestep(self, sim: "Simulation") -> float:
        d = max(float(self.cfg["viscosity"]), float(self.cfg["resistivity"]))
        if d <= 0.0:
            return float("inf")
        p = sim.p
        smin = sim.comm.allreduce_min(float(np.min(p.snn, initial=np.inf)))
        return float(self.cfg["diffusion_cfl"]) * smin * smin / d
