"""Problem generators, one module per problem, found by listing this folder.

Each module provides (fixed hooks, after Athena++'s pgen):
  PARAMS: dict[str, scene.Key]                 the keys of the scene's [problem] section
  DESCRIPTION: str                             one line
  count(scene) -> int                          the number of particles
  initial_conditions(scene, start, stop)       positions, volumes and fields of particles
      -> Setup                                 [start, stop) (each rank builds only its share)
  reference(scene, x, t) -> dict[str, array]   the exact / reference answer at positions x
  errors(scene, state, t, red) -> dict         error figures against the reference; state
                                               holds this rank's particles, red reduces
  plot(scene, records, path) -> None           the paper's figure, redrawn
and optionally
  fixed_particles(scene) -> bool               initial_conditions marks boundary particles
                                               (Setup.fixed) that keep their initial state:
                                               their rates are zeroed after every evaluation,
                                               so they neither move nor change, but act on
                                               their neighbours (Phantom's fixed particles)
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

from gpmtree.problems.base import ProblemModule, Setup, State

_SKIP = {"base"}


def known_problems() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if m.name not in _SKIP)


def get_problem(name: str) -> ModuleType:
    if name not in known_problems():
        raise KeyError(name)
    return importlib.import_module(f"gpmtree.problems.{name}")


def has_fixed_particles(problem: ModuleType, scene) -> bool:
    """Whether the scene's problem holds boundary particles fixed (the optional hook)."""
    hook = getattr(problem, "fixed_particles", None)
    return bool(hook(scene)) if hook is not None else False


def problem_schema(name: str):
    """[problem] schema of a problem, for gpmtree.scene validation."""
    return get_problem(name).PARAMS


__all__ = ["ProblemModule", "Setup", "State", "get_problem", "has_fixed_particles", "known_problems",
           "problem_schema"]
