"""3-D sound wave of issue "Time to accuracy", target 3 (runs/hydro/soundwave_3d.toml), reduced.

The scene is 32 per wavelength with 12x12 particles across; on the lattice every column carries
the same wave, so a 2x2 periodic cross-section gives the same phase speed to round-off
(measured: 12x12 and 2x2 agree to 1e-15 absolute at kdk CFL 0.2), at 128 particles, not 4608.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scene

THIN = ("particles.n=[32,2,2]", "domain.box=[1.0,0.0625,0.0625]", "output.plots=false")


def _kdk_phase_error(omega_dt: float) -> float:
    """omega_num/omega - 1 of gpmtree's kdk on y' = i omega y when every field is kicked
    (gpmtree/integrate.py: y* = y0 + dt f0, f1 = f(y*), y1 = y0 + dt (f0 + f1)/2): the phase of
    the growing eigenvalue of that two-level recurrence; (5/12)(omega dt)^2 to leading order."""
    z = 1j * omega_dt
    ev = np.linalg.eigvals(np.array([[1 + z / 2, (1 + z) / 2], [z, z]]))
    return float(np.angle(ev[np.argmax(np.abs(ev))]) / omega_dt - 1.0)


@pytest.fixture(scope="module")
def scene_run():
    return run_scene("hydro/soundwave_3d.toml", *THIN)


@pytest.fixture(scope="module")
def coarse_step_run():
    return run_scene("hydro/soundwave_3d.toml", *THIN, "time.cfl=0.2")


def test_phase_speed_target(scene_run):
    sim, m = scene_run
    e = m["errors"]
    assert sim.scene["scheme"]["order"] == 3 and sim.scene["time"]["cfl"] == 0.05
    # the target on the lattice at 32 per wavelength: |omega/k - c_s|/c_s <= 1e-4
    # (measured -1.2e-5: the fit's own dispersion about -5e-5, kdk's +3.9e-5 at CFL 0.05)
    assert abs(e["phase_speed_rel"]) <= 1e-4
    # no viscosity: the amplitude changes only by the scheme's own error (measured -1.6e-5);
    # a wave that decays or grows by more than 1e-4 of A in one period fails
    assert abs(e["amplitude_rel"]) < 1e-4
    # on the lattice the transverse directions stay exactly symmetric (measured 3e-18 of A)
    assert e["v_transverse_rms"] < 1e-10


def test_time_error_is_kdk_phase_error(scene_run, coarse_step_run):
    """The speed error's change from CFL 0.05 to 0.2 is the integrator's phase error: the
    spatial error is the same in both runs, so the difference must match the recurrence's
    phase error at omega dt = 2 pi CFL / 32 (model +6.04e-4; measured +5.77e-4).  Tolerance
    10 %: the runs fall 4-5 % below the model at every resolution, also at 256 per wavelength
    where the fit's own error is negligible (a residual not explained yet); a first-order or
    a leapfrog-like time error ((omega dt)^2/24 = +6.4e-5 at CFL 0.2) fails it."""
    e_fine = scene_run[1]["errors"]["phase_speed_rel"]
    e_coarse = coarse_step_run[1]["errors"]["phase_speed_rel"]
    model = _kdk_phase_error(2 * np.pi * 0.2 / 32) - _kdk_phase_error(2 * np.pi * 0.05 / 32)
    assert e_coarse - e_fine == pytest.approx(model, rel=0.1)
    # the spatial part left (Richardson, second order in dt) is within the target as well
    spatial = e_fine - (e_coarse - e_fine) / 15.0
    assert abs(spatial) < 1e-4


def test_ten_periods_no_growth():
    """10 periods at 16 per wavelength (the coarsest rung of the issue's 16-256 range, 2x2
    across, kdk CFL 0.2: the largest omega dt of the range): the speed error does not grow, the
    transverse velocities stay at round-off, and the amplitude drifts only by the integrator's
    own |g| = 1 + (omega dt)^4/4 per step (the recurrence of _kdk_phase_error).  Not covered:
    the short longitudinal mode that the same |g| grows from round-off over ~6000-9000 steps at
    CFL 0.2 (128 and 256 per wavelength over 10 periods; README "3-D sound wave")."""
    sim, m = run_scene("hydro/soundwave_3d.toml", "particles.n=[16,2,2]", "domain.box=[1.0,0.125,0.125]",
                       "smoothing.h=0.15", "time.cfl=0.2", "time.t_end=10.0", "output.times=[1.0]",
                       "output.plots=false")
    e1, e10 = (next(e for e in m["errors_at_outputs"] if abs(e["t"] - t) < 1e-9) for t in (1.0, 10.0))
    # speed error of periods 2-10 against period 1 (measured +1.707e-3 and +1.645e-3): a
    # dispersion error that grows with time, or an instability, changes it by far more than 10 %
    later = (10.0 * e10["phase_speed_rel"] - e1["phase_speed_rel"]) / 9.0
    assert later == pytest.approx(e1["phase_speed_rel"], rel=0.1)
    assert e10["v_transverse_rms"] < 1e-10                      # measured 8e-18 of A
    z = 1j * 2 * np.pi * 0.2 / 16
    g = np.max(np.abs(np.linalg.eigvals(np.array([[1 + z / 2, (1 + z) / 2], [z, z]]))))
    # measured +7.37e-3 against the model's +7.73e-3 (801 steps of |g| - 1 = 9.6e-6); 10 %
    assert e10["amplitude_rel"] == pytest.approx(g ** m["steps"] - 1.0, rel=0.1)
