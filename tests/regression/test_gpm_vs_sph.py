"""Figs. 5-6: GPM against the reference SPH on the same waves, in one program."""

from __future__ import annotations

from conftest import run_scene

SHORT = ("time.t_end=0.1", "output.times=[]", "time.integrator=kdk", "time.cfl=0.1")


def test_random_particles_gpm_has_no_cross_field_dispersion():
    """Fig. 6 (reduced: t = 0.1, SPH 16^3): on random particles the SPH velocities scatter at
    the Mach-1 level of its kernel-sum noise (sec. 2.1), i.e. ~20 times the 5 % wave amplitude,
    while GPM's fitted gradients keep the scatter a small fraction of the amplitude."""
    _, mg = run_scene("hydro/fig6_gpm.toml", *SHORT)
    _, ms = run_scene("hydro/fig6_sph.toml", *SHORT, "particles.n=[16,16,16]")
    sg, ss = mg["errors"]["scatter_redundant"], ms["errors"]["scatter_redundant"]
    assert sg < 0.05            # measured 1.5 % of the amplitude
    assert ss > 1.0             # measured 4.5 amplitudes
    assert ss > 30 * sg
    assert mg["errors"]["v_L1"] < 0.05     # GPM follows the characteristics solution


def test_sph_lattice_wave_runs_and_conserves():
    """Fig. 5's SPH side (reduced): symmetrised SPH conserves momentum and energy to round-off."""
    _, m = run_scene("hydro/fig5_sph.toml", *SHORT, "particles.n=[16,16,16]")
    c = m["conservation"]
    assert abs(c["momentum_x_rel"]) < 1e-12
    assert abs(c["energy_rel"]) < 1e-6      # time-integration error only (kdk, second order)
    assert abs(m["errors"]["phase_speed_rel"]) < 0.1
