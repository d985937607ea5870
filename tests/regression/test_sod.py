"""Sod shock tube (fig. 11) at reduced resolution, against the exact Riemann solution."""

from __future__ import annotations

import pytest
from conftest import run_scene

COARSE = ("particles.n=[200,5]", "smoothing.h=0.03", "output.times=[]")
FINE = ("particles.n=[400,10]", "smoothing.h=0.015", "output.times=[]")


@pytest.fixture(scope="module")
def runs():
    return run_scene("hydro/sod_2d.toml", *COARSE), run_scene("hydro/sod_2d.toml", *FINE)


def test_l1_errors_converge(runs):
    (_, mc), (_, mf) = runs
    ec, ef = mc["errors"], mf["errors"]
    # L1 errors must fall as h falls.  For a captured contact the classical rate is h^(1/2)
    # (ratio 1.41 per halving); the measured rate here is h^0.4-0.5 for all four fields
    # (ratios 1.30-1.39: the plateau wiggles behind the rarefaction and the shock, not the
    # shock width, dominate p and v; see the closing note).  We require at least h^0.25.
    for key in ("rho_L1", "p_L1", "v_L1", "e_L1"):
        assert ec[key] / ef[key] > 2**0.25, (key, ec[key], ef[key])
    # absolute bound at the fine level: the full 2-D scene (h = 0.0075) measures 8.5e-3; twice
    # the h gives at most twice the error
    assert ef["rho_L1"] < 2 * 8.5e-3


def test_no_cross_field_dispersion(runs):
    (_, _), (_, mf) = runs
    # the lattice is symmetric in y: the scatter of rho across y must be far below the jumps
    # (0.14-0.16); it is only seeded by round-off and the discontinuities' smoothing
    assert mf["errors"]["rho_scatter_redundant"] < 1e-2


def test_conservation(runs):
    (_, _), (_, mf) = runs
    c = mf["conservation"]
    assert abs(c["momentum_x_rel"]) < 1e-4      # symmetric set-up: the two tubes' momenta cancel
    # GPM forces are not pairwise antisymmetric: total energy is conserved only to the
    # accuracy of the viscous-heating match at the shocks; measured 1.7e-3 at both resolutions
    # (independent of h: it scales with the energy dissipated).  Report bound: 1 %.
    assert abs(c["energy_rel"]) < 1e-2
