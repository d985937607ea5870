"""Linear sound wave (fig. 2) at reduced cost, against the analytic wave."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scene

from gpmtree.driver import gather_state


@pytest.fixture(scope="module")
def wave2d():
    return run_scene("hydro/soundwave_2d.toml", "time.t_end=1.0", "output.times=[]")


def test_phase_and_amplitude(wave2d):
    sim, m = wave2d
    e = m["errors"]
    # fig. 3: at >= 32 particles per wavelength the phase speed is within 1 % of c_s (here 64)
    assert abs(e["phase_speed_rel"]) < 1e-2
    # the only damping is the artificial bulk viscosity q = alpha rho h c |div v| acting on
    # compressions: amplitude decay rate <= alpha h c k^2 / 4 (half of each period) = 0.024
    # per unit time for h = 0.0488, k = 2 pi; a growing or undamped wave fails the lower bound
    decay = 0.05 * 0.0488496 * (2 * np.pi) ** 2 / 4
    assert -decay * 1.0 < e["amplitude_rel"] < 0.0
    # on a lattice the redundant direction is exactly symmetric: no cross-field dispersion
    assert e["scatter_redundant"] < 1e-10
    assert e["v_transverse_rms"] < 1e-10


def test_conservation(wave2d):
    _, m = wave2d
    c = m["conservation"]
    # a smooth linear wave: GPM's non-pairwise forces conserve to the fit truncation, which is
    # second order in A = 1e-3 (1e-6 relative); measured 1e-9
    assert abs(c["energy_rel"]) < 1e-6
    assert abs(c["momentum_x_rel"]) < 1e-6
    assert abs(c["volume_rel"]) < 1e-6


def test_2d_and_3d_agree(wave2d):
    """Sec. 4: the same wave in 2-D and in 3-D (64 x 8 x 1, images within h) agrees."""
    sim2, m2 = wave2d
    sim3, m3 = run_scene("hydro/soundwave_fig2.toml", "time.t_end=1.0", "output.times=[]",
                         "time.integrator=kdk", "time.cfl=0.1")
    a, b = gather_state(sim2.comm, sim2.records[-1]), gather_state(sim3.comm, sim3.records[-1])
    assert np.allclose(a.pos[:2], b.pos[:2], atol=1e-6)   # same particles (sorted by ID)
    # both are second-order fits with the same h; the 3-D sphere and the 2-D disc differ only in
    # the O((kh)^2) truncation coefficient: the difference must stay well below either run's
    # error against the analytic wave (~2-3 % of A here)
    amp = 1e-3
    assert np.max(np.abs(a.vel[0] - b.vel[0])) / amp < 1e-2
    assert abs(m2["errors"]["phase_speed_rel"] - m3["errors"]["phase_speed_rel"]) < 1e-3


def test_euler_paper_setting_is_stable():
    """The paper's Euler at CFL 0.0125 (fig. 2 setting, 3-D) over one period: no growth."""
    _, m = run_scene("hydro/soundwave_fig2.toml", "time.t_end=1.0", "output.times=[]")
    e = m["errors"]
    assert -0.03 < e["amplitude_rel"] < 0.0
    assert abs(e["phase_speed_rel"]) < 1e-2
