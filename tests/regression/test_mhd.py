"""MHD scenes of runs/mhd/ at reduced cost, against their exact answers (issue "MHD").

* linear waves (sec. 4.2, figs. 7-9; 32 x 5 x 5 lattice, order 2, kdk): phase speed within 2 %
  of the eigenmode's and eigenvector ratios within 5 % (the issue's targets) for each family;
  the Alfven wave at 0 degrees moves only v_z, b_z, as the eigenmode;
* a snapshot carries the field as /PartType0/MagneticField (N, 3), so the wave can be checked
  from the file alone;
* a uniform field at rest on pseudo-random particles stays exactly at rest in the gradient
  form (every fitted difference is zero), the property SPMHD lacks (sec. 2.1);
* the magnetized vortex (sec. 4.3) winds the field as the exact kinematic solution.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import run_scene

from gpmtree.analysis import mhd_waves as mw
from gpmtree.io.snapshot import read_snapshot

WAVE = "mhd/linear_wave.toml"


@pytest.mark.parametrize(("mode", "angle"), [("fast", 45.0), ("slow", 45.0), ("alfven", 30.0)])
def test_linear_wave_speed_and_eigenvector(mode, angle):
    _, m = run_scene(WAVE, f"problem.mode={mode}", f"problem.angle={angle}", "time.t_end=0.25",
                     "output.times=[]", "output.plots=false")
    e = m["errors"]
    # the targets of the issue (2 % speed, 5 % ratios); measured here: -0.6 % and < 0.3 %
    # (u_rel is the relative speed error after 0.25, i.e. 0.3-1.1 radians of phase)
    assert abs(e["u_rel"]) < 0.02, e
    assert e["ratio_err_max"] < 0.05, e
    # the wave neither grows nor loses more than the artificial viscosity's share: alpha = 0.05,
    # beta = 0.1 damp a 0.1 % wave by < 1 % over a quarter period here (measured 0.2 %)
    assert -0.01 < e["amplitude_rel"] < 1e-3, e
    # the divergence stays at round-off on the lattice (measured 1e-15)
    assert m["monitors"]["max_over_run"]["divb_max"] < 1e-10


def test_alfven_wave_is_transverse_and_in_the_snapshot(tmp_path):
    sim, m = run_scene(WAVE, "problem.mode=alfven", "problem.angle=0", "time.t_end=0.1", "output.times=[]",
                       "output.plots=false", out=tmp_path)
    s = read_snapshot(tmp_path / "snap_001.hdf5")
    assert s.bfield is not None and s.bfield.shape == (3, s.ids.size)
    ref = mw.wave_state("alfven", mw.Background(1.0, 2.0, 0.0), s.pos, s.time, amplitude=1e-3,
                        wavelength=1.0, gamma=5.0 / 3.0)
    # only v_z and b_z carry the wave: b_x = b0 and b_y = 0 to round-off; v_x is driven at second
    # order in the amplitude A = 1e-3 by the magnetic pressure db_z^2/8pi (measured 8e-8 = 0.08 A^2)
    assert np.max(np.abs(s.vel[:2])) < 1.0 * 1e-3**2 and np.max(np.abs(s.bfield[1])) < 1e-12
    assert np.allclose(s.bfield[0], ref["b"][0], rtol=0, atol=1e-12)
    # the file's field is the eigenmode to the wave's own accuracy (0.6 % phase error over
    # 0.1: 0.2 % of the amplitude of db_z, 7.1e-3; 3 % bounds it with margin)
    db = s.bfield[2] - ref["b"][2]
    assert np.max(np.abs(db)) < 0.03 * np.max(np.abs(ref["b"][2]))


def test_uniform_field_stays_at_rest_in_the_gradient_form():
    _, m = run_scene("mhd/uniform_field.toml", "time.t_end=0.5", "output.times=[]", "output.plots=false")
    e = m["errors"]
    assert e["db_max"] == 0.0 and e["v_rms"] == 0.0, e


def test_uniform_field_on_the_conservative_form_plain_and_balanced():
    # plain conservative form: a uniform stress pushes disordered particles (the zeroth-order
    # error SPMHD shares): measured |b - b0|/b0 rms 0.05 and v_rms 0.04 c_s by t = 0.25, beta = 1;
    # balanced (scheme.balance): the pair vectors sum to zero at every particle, so the state
    # stays at rest to round-off (measured 1e-13)
    out = {}
    for bal in ("false", "true"):
        _, m = run_scene("mhd/uniform_field.toml", "scheme.form=conservative", f"scheme.balance={bal}",
                         "time.t_end=0.25", "output.times=[]", "output.plots=false")
        out[bal] = m["errors"]
    assert out["false"]["db_rms"] > 1e-3 and out["false"]["v_rms"] > 1e-3, out
    assert out["true"]["db_max"] < 1e-10 and out["true"]["v_rms"] < 1e-10, out


def test_plain_conservative_form_is_unstable_on_the_lattice_at_low_beta():
    # on the lattice the plain conservative form is force-free (R = 0), but a displaced particle
    # feels the uniform Maxwell stress through R != 0 and the tension pulls it further: growth
    # from round-off at ~v_A/h (measured |b - b0|/b0 8e-7 at t = 0.5, 0.93 at t = 1, beta = 0.1;
    # the Brio-Wu right state at 800 x 20 dies of it); the balanced form stays at rest
    out = {}
    for bal in ("false", "true"):
        _, m = run_scene("mhd/uniform_field.toml", "particles.arrangement=lattice", "problem.beta=0.1",
                         "scheme.form=conservative", f"scheme.balance={bal}", "time.t_end=1.0", "output.times=[]",
                         "output.plots=false")
        out[bal] = m["errors"]
    assert out["false"]["db_rms"] > 0.1, out
    assert out["true"]["db_max"] < 1e-10 and out["true"]["v_rms"] < 1e-10, out


def test_vortex_winds_the_field_as_the_kinematic_solution():
    # 32^2 pseudo-random particles as in fig. 10, a tenth of a turn of the core; no artificial
    # viscosity: with the paper's alpha = 0.05 the shear flow loses 11 % of its kinetic energy
    # per unit time to q (see the README), which is not what this test is about
    _, m = run_scene("mhd/vortex.toml", "time.t_end=0.6", "output.times=[]", "output.plots=false",
                     "physics.alpha=0", "physics.beta=0")
    e = m["errors"]
    # measured: b error rms 0.04 b0 (the exact field's rms is ~1.1 b0 here), energy 0.999
    assert e["b_err_rms"] < 0.1, e
    assert e["kinetic_energy_left"] > 0.99 and abs(e["angular_momentum_left"] - 1.0) < 2e-3, e


@pytest.mark.parametrize(("scene", "overrides"), [
    ("mhd/brio_wu_2d.toml", ("particles.n=[200,4]", "smoothing.h=0.04")),
    ("mhd/brio_wu_3d.toml", ("particles.n=[80,3,3]", "domain.box=[2.0,0.075,0.075]", "smoothing.h=0.0625")),
])
def test_brio_wu_against_the_reference(scene, overrides):
    # 200 x 4 (2-D) and 80 x 3 x 3 (3-D) particles, conservative order 2 as the scenes; measured
    # L1(rho) 0.019 and 0.020 (0.012 at 400 x 10, see the README); a scheme that loses the compound
    # structure or the plateaus (e.g. b_y not evolved, or the Lorentz force off) gives > 0.05
    _, m = run_scene(scene, *overrides, "output.times=[]", "output.plots=false")
    e = m["errors"]
    assert e["rho_L1"] < 0.03 and e["by_L1"] < 0.3, e


@pytest.mark.parametrize(("scene", "overrides"), [
    ("mhd/orszag_tang_2d.toml", ("particles.n=[32,32]", "smoothing.h=0.09375")),
    ("mhd/orszag_tang_3d.toml", ("particles.n=[24,24,2]", "domain.box=[1.0,1.0,0.08333333333333333]",
                                 "smoothing.h=0.1")),
])
def test_orszag_tang_conserves_energy_and_symmetry(scene, overrides):
    _, m = run_scene(scene, *overrides, "time.t_end=0.1", "output.times=[]", "output.plots=false")
    e = m["errors"]
    # the conservative form conserves the total to the time integration's error (measured 2e-6)
    assert abs(e["total_rel"]) < 1e-4, e
    # the lattice is symmetric under the rotation by pi and so is every kernel sum: exactly
    assert e["density_symmetry"] < 1e-12, e
    # the flow feeds the field first (every published history): kinetic down, magnetic up
    assert e["kinetic_over_initial"] < 0.95 and e["magnetic_over_initial"] > 1.02, e


@pytest.mark.parametrize(("field", "arrangement"), [("v", "lattice"), ("b", "pseudorandom")])
def test_explicit_dissipation_decays_the_wave(field, arrangement):
    # three e-folds (t = 0.76 for D = 0.1, k = 2 pi); measured amplitude errors: +0.020 per e-fold
    # on the lattice (the second-order fit's Laplacian at k h = 0.63 is 2 % short), +0.05 at three
    # e-folds on pseudo-random particles
    _, m = run_scene("mhd/diffusion.toml", f"problem.field={field}", f"particles.arrangement={arrangement}",
                     "time.t_end=0.76", "output.times=[]", "output.plots=false")
    e = m["errors"]
    assert abs(e["efolds"] - 3.0) < 0.01
    assert 0.0 < e["decay_rel"] < 0.08, e


def test_residual_rate_keeps_ten_efolds_on_pseudorandom_particles():
    # the least-squares Laplacian alone grows on disordered particles (+0.2 nu/h^2: amplitude x85
    # at ten e-folds, the semi-discrete operator's figure; tests/unit/test_explicit_laplacian.py);
    # with the default dissipation.residual_rate = 1 the wave keeps decaying: measured +0.30 at
    # ten e-folds at this k h = 0.63 (the fit's (kh)^2 error and the noise the random sampling leaves)
    _, m = run_scene("mhd/diffusion.toml", "particles.arrangement=pseudorandom", "dissipation.diffusion_cfl=0.5",
                     "output.times=[]", "output.plots=false")
    e = m["errors"]
    assert abs(e["efolds"] - 10.0) < 0.01
    assert 0.0 < e["decay_rel"] < 0.4, e


def test_balsara_switch_spares_the_vortex():
    # the paper's alpha = 0.05 raises q on every approaching pair of the shear flow: the vortex
    # loses 11 % of its kinetic energy per unit time (measured 0.895 left at t = 1); the Balsara
    # switch scales q by |div v|/(|div v| + |curl v|), ~0 in a divergence-free vortex
    out = {}
    for sw in ("none", "balsara"):
        _, m = run_scene("mhd/vortex.toml", "time.t_end=0.6", "output.times=[]", "output.plots=false",
                         f"physics.viscosity_switch={sw}")
        out[sw] = m["errors"]["kinetic_energy_left"]
    assert out["none"] < 0.96 and out["balsara"] > 0.99, out
