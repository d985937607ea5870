"""Gravity (issue "Gravity and collapse"): only the "none" implementation so far; the external
potentials and Barnes-Hut self-gravity of gpmtree.gravity register here when they are wired."""

from __future__ import annotations

from typing import ClassVar

from gpmtree.physics.base import PhysicsModule


class NoGravity(PhysicsModule):
    kind: ClassVar[str] = "gravity"
    SECTION: ClassVar[str] = "gravity"
