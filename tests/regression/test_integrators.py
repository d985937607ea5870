"""Every registered integrator, and both CFL forms, on the linear wave (one period)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scene

from gpmtree.integrate import INTEGRATORS

CFL = {"euler": 0.0125, "kdk": 0.1, "rk2": 0.1}


@pytest.mark.parametrize("name", sorted(INTEGRATORS))
@pytest.mark.parametrize("mode", ["loose", "strict"])
def test_integrator_on_linear_wave(name, mode):
    _, m = run_scene("hydro/soundwave_2d.toml", f"time.integrator={name}", f"time.cfl={CFL[name]}",
                     f"time.cfl_mode={mode}", "time.t_end=1.0", "output.times=[]", "output.plots=false")
    e = m["errors"]
    assert abs(e["phase_speed_rel"]) < 1e-2          # fig. 3 criterion at 64 per wavelength
    assert abs(e["amplitude_rel"]) < 0.03            # AV damping bound of test_soundwave
    # both forms give dt = cfl (1/64) / c_s on the lattice, up to the O(A) = 1e-3 relative
    # variation of the sound speed and of the neighbour spacing in the wave
    assert m["steps"] == pytest.approx(64.0 / CFL[name], rel=5e-3)


def test_variable_h_keeps_counts_in_band():
    sim, m = run_scene("hydro/steepening.toml", "time.integrator=kdk", "time.cfl=0.1", "time.t_end=1.0",
                       "output.times=[]", "output.plots=false")
    k = 16
    n = sim.rates.nneigh
    # after the last rebuild, at most the particles that drifted since may be out of the band
    assert np.mean(np.abs(n - k) <= 0.33 * k) > 0.95
    assert m["h_resets"] >= sim.p.nloc              # the initial set-up reset every particle
