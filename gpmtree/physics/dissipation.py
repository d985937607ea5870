"""Explicit viscosity and resistivity (Maron & Howes 2003 sec. 3.2.2): nu lap v and eta lap b
from the Laplacian of the second-order fit (fortran/gpm.f90, gradient form), with the heating
that keeps the total energy (nu |grad v|^2 + eta |grad b|^2/(4 pi rho)).

``physics.dissipation = "explicit"`` with ``[dissipation] viscosity`` (kinematic nu) and
``resistivity`` (eta, MHD only).  Only the GPM gradient form at order >= 2 has the second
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
