"""n = 1 polytrope under self-gravity (runs/gravity/polytrope.toml), reduced: set up in the exact
Lane-Emden equilibrium, the GPM pressure force must cancel the tree gravity at t = 0 to the
fit's truncation error, which falls as h^2 (order 2).

Measured (0.2 R < r < 0.8 R, median of the store's gbalance = |a_total| / |a_grav|): 0.125 at
12^3 (860 particles in the sphere), 0.073 at 16^3 (2000); the median h shrinks by 1.35, so h^2
predicts a ratio of 1.82 (measured 1.71), h^1 1.35.  Without self-gravity the figure is 1, with
the potential but not the force (or the force twice) 1 too.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUNS

from gpmtree.driver import Simulation
from gpmtree.problems import problem_schema
from gpmtree.scene import load_scene

SCENE = RUNS / "gravity" / "polytrope.toml"


def _balance(n: int) -> tuple[float, float]:
    sim = Simulation(load_scene(SCENE, (f"particles.n=[{n},{n},{n}]",), problem_schema=problem_schema))
    p, k = sim.p, sim.p.nloc
    r = np.linalg.norm(p.pos[:, :k], axis=0)
    mid = (r > 0.2) & (r < 0.8)
    return float(np.median(p.gbalance[mid])), float(np.median(p.h[:k][mid]))


def test_polytrope_balanced_at_t0_second_order():
    b12, h12 = _balance(12)
    b16, h16 = _balance(16)
    assert b16 < 0.1                                   # measured 0.073
    assert b12 / b16 == pytest.approx((h12 / h16) ** 2, rel=0.2)
