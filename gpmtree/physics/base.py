"""The contract of a physics module: one physics added to the hydrodynamics (MHD, gravity, ...).

A module owns its scene section (``SECTION``, keys ``SCHEMA`` with their defaults), the
per-particle fields it needs (declared in the run's registry, so the store allocates,
reorders, exchanges, checkpoints and writes them), its contribution to the time step (a
signal speed, or a step of its own), its conserved terms (gpmtree.diagnostics) and the figures
it monitors at every output (log, ``conservation.csv``, ``metrics.json``).  Each kind has a
"none" implementation that declares nothing, so a scene without that physics allocates and pays
nothing for it.  Which implementation a scene uses is derived from its ``[physics]`` keys
(gpmtree.physics.select).

Where the physics enters the right-hand sides is its own business: MHD is part of the scheme's
fit (b's components are more right-hand sides of the same factorisation, so the scheme sees
``Physics.mhd``); additive physics (gravity) adds its rates in ``add_rates`` after the scheme's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from gpmtree.keys import Key

if TYPE_CHECKING:
    from gpmtree.diagnostics import Term
    from gpmtree.driver import Simulation
    from gpmtree.particles import Field, Particles
    from gpmtree.problems.base import Setup


class PhysicsModule:
    """A "none" physics: every hook declares or does nothing."""

    kind: ClassVar[str] = ""         # "mhd", "gravity"
    choice: ClassVar[str] = "none"   # the implementation's name
    SECTION: ClassVar[str] = ""      # its scene section ("" : none)
    SCHEMA: ClassVar[dict[str, Key]] = {}
    MONITORS: ClassVar[tuple[str, ...]] = ()  # the keys monitor() returns
    #: individual time steps take this physics' limit per particle (particle_timestep), else
    #: its one limit for all (timestep, collective)
    per_particle_step: ClassVar[bool] = False

    @classmethod
    def scene_defect(cls, data) -> tuple[str, str] | None:
        """(dotted key, one-line message) of a scene this implementation cannot run, else None
        (called by the scene's cross-checks with the validated sections)."""
        return None

    def __init__(self, scene=None):
        self.scene = scene
        self.cfg = dict(scene[self.SECTION]) if (scene is not None and self.SECTION) else {}

    @property
    def active(self) -> bool:
        return self.choice != "none"

    def fields(self, ndim: int) -> list["Field"]:
        """Per-particle fields beyond the hydrodynamic ones."""
        return []

    def terms(self, ndim: int, periodic: np.ndarray) -> list["Term"]:
        """Conserved quantities this physics adds (energy terms join the total energy)."""
        return []

    def initial(self, p: "Particles", setup: "Setup") -> None:
        """Set this physics' fields of the local particles from the problem's set-up."""

    def setup_defect(self, setup: "Setup", offset: int = 0) -> str | None:
        """What this physics finds wrong with a problem's set-up (the pre-run checks), or None."""
        return None

    def signal_speed(self, p: "Particles") -> np.ndarray | None:
        """A speed (per local particle) that adds in quadrature to the sound speed in the CFL
        condition (the Alfven speed for MHD), or None."""
        return None

    def timestep(self, sim: "Simulation") -> float:
        """A step limit of this physics' own (collective), or inf."""
        return float("inf")

    def particle_timestep(self, sim: "Simulation", rows: np.ndarray) -> np.ndarray | float:
        """Individual time steps: this physics' step limit of the local particles ``rows`` (not
        collective).  Here the one limit for all, ``timestep``'s, which the driver reduced once per
        substep into ``sim.global_limits``; physics with ``per_particle_step`` override it."""
        return sim.global_limits[self.kind]

    def add_rates(self, sim: "Simulation") -> None:
        """Add this physics' rates to the store's rate fields after the scheme's (additive
        physics such as gravity), for the local particles ``sim.evaluated`` (all, or the active
        ones of individual time steps, whose other entries must stay untouched)."""

    def start_step(self, sim: "Simulation", rebuilt: bool) -> None:
        """Act on the state at the start of a step, after that step's tree rebuild if any
        (``rebuilt``), before the integrator (divergence cleaning); collective."""

    def monitor(self, sim: "Simulation") -> dict[str, float]:
        """Figures of this physics at an output (collective; the same on every rank)."""
        return {}
