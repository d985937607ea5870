"""Ideal MHD in the GPM kernels (fortran/gpm.f90; eqs. 6-7, 17 of Maron & Howes 2003).

* the field adds right-hand sides to the same fit: with b absent or b = 0 the hydrodynamic
  rates are the same bits;
* gradient form: the fitted gradients are exact for linear fields on any particle arrangement,
  so the Lorentz force ((b.grad)b - grad(b^2/2))/(4 pi rho), the induction (b.grad)v - b div v
  and div b match the analytic values to round-off; a uniform field at rest exerts no force and
  does not change (the property SPMHD lacks, sec. 2.1);
* conservative form: momentum is conserved pair by pair and kinetic + thermal + magnetic energy
  by the semi-discrete equations, to round-off, on disordered particles with unequal masses and
  h; its induction and div b use the same fitted gradient as the gradient form.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import brute_csr
from test_gpm_conservative import ALPHA, BETA, EPS, random_state

from gpmtree import kernels

FOUR_PI = 4.0 * np.pi


def rates(form, order, pos, vel, mass, rho, pres, cs, h, b):
    gof, gix = brute_csr(pos, h)
    if form == "gradient":
        return kernels.gpm_hydro(order, pos, vel, mass, rho, pres, cs, h, gof, gix, ALPHA, BETA, EPS, b=b)
    bop, _, nfail = kernels.gpm_operators(order, pos, mass, h, gof, gix)
    assert nfail == 0
    sof, six = brute_csr(pos, h, mode="symmetric")
    return kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, ALPHA, BETA,
                                          EPS, b=b)


FORMS = ("gradient", "conservative")


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("ndim,order", [(2, 2), (3, 1), (3, 2)])
def test_zero_field_is_hydrodynamics(rng, form, ndim, order):
    s = random_state(rng, ndim)
    hyd = rates(form, order, *s, None)
    mhd = rates(form, order, *s, np.zeros((ndim, s[0].shape[1]), order="F"))
    for name in ("acc", "drho", "du", "snn", "vrel", "nneigh"):
        assert np.array_equal(getattr(hyd, name), getattr(mhd, name)), name
    assert hyd.db is None and np.array_equal(mhd.db, np.zeros_like(mhd.db))


@pytest.mark.parametrize("ndim,order", [(2, 1), (2, 2), (3, 1), (3, 2), (3, 3)])
def test_gradient_form_exact_for_linear_fields(rng, ndim, order):
    """b = b0 + B x, v = A x: Lorentz (B b - B^T b)/(4 pi rho) plus the pressure force,
    db = A b - b tr A, div b = tr B at every particle (boundary ones too: a least-squares fit
    of linear data is exact on any non-degenerate neighbourhood)."""
    pos, _, mass, rho, _, cs, h = random_state(rng, ndim)
    n = pos.shape[1]
    A = rng.normal(size=(ndim, ndim))
    B = rng.normal(size=(ndim, ndim))
    b0 = rng.normal(size=ndim)
    vel = np.asfortranarray(A @ pos)
    b = np.asfortranarray(b0[:, None] + B @ pos)
    pres = np.ones(n)
    r = rates("gradient", order, pos, vel, mass, rho, pres, cs, h, b)
    # the artificial viscosity acts too (A is not a pure rotation): compare with b = 0's force
    hyd = rates("gradient", order, pos, vel, mass, rho, pres, cs, h, None)
    lorentz = (B @ b - B.T @ b) / (FOUR_PI * rho)
    # round-off relative to the largest force (the pressure-plus-viscosity one is subtracted):
    # the solves lose up to their condition number (< 1e4 here, order 3 included) of 16 digits
    scale = max(np.max(np.abs(lorentz)), np.max(np.abs(hyd.acc)))
    assert np.max(np.abs(r.acc - hyd.acc - lorentz)) < 1e-10 * scale
    dbx = A @ b - b * np.trace(A)
    assert np.max(np.abs(r.db - dbx)) < 1e-10 * np.max(np.abs(dbx))
    assert np.max(np.abs(r.divb - np.trace(B))) < 1e-10 * np.max(np.abs(B))


@pytest.mark.parametrize("ndim,order", [(2, 2), (3, 2)])
def test_uniform_field_at_rest_exerts_no_force(rng, ndim, order):
    """Random particles, uniform P and b, v = 0: the gradient form's force, induction and div b
    vanish exactly (every difference f_j - f_i is zero), whatever the arrangement."""
    pos, _, mass, rho, _, cs, h = random_state(rng, ndim)
    n = pos.shape[1]
    b = np.asfortranarray(np.tile(rng.normal(size=(ndim, 1)), (1, n)))
    r = rates("gradient", order, pos, np.zeros((ndim, n), order="F"), mass, rho, np.ones(n), cs, h, b)
    assert not np.any(r.acc) and not np.any(r.db) and not np.any(r.divb)


@pytest.mark.parametrize("ndim,order", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_conservative_form_conserves_momentum_and_energy(rng, ndim, order):
    pos, vel, mass, rho, pres, cs, h = random_state(rng, ndim)
    b = np.asfortranarray(rng.normal(size=pos.shape))
    r = rates("conservative", order, pos, vel, mass, rho, pres, cs, h, b)
    force = mass * r.acc
    fscale = np.sum(np.abs(force))
    assert np.all(np.abs(np.sum(force, axis=1)) < 1e-13 * fscale)
    vol = mass / rho
    b2 = np.sum(b * b, axis=0)
    divv = -r.drho / rho
    # d/dt (m b^2 / (8 pi rho)) = V (b . db) / (4 pi) + V b^2 div v / (8 pi)
    emag = vol * (np.sum(b * r.db, axis=0) + 0.5 * b2 * divv) / FOUR_PI
    parts = [np.sum(mass * np.sum(vel * r.acc, axis=0)), np.sum(mass * r.du), np.sum(emag)]
    escale = sum(np.sum(np.abs(x)) for x in (mass * np.sum(vel * r.acc, axis=0), mass * r.du, emag))
    assert abs(sum(parts)) < 1e-13 * escale, parts


@pytest.mark.parametrize("ndim,order", [(2, 2), (3, 1), (3, 2)])
def test_conservative_induction_uses_the_fitted_gradient(rng, ndim, order):
    s = random_state(rng, ndim)
    b = np.asfortranarray(rng.normal(size=s[0].shape))
    c, g = rates("conservative", order, *s, b), rates("gradient", order, *s, b)
    assert np.max(np.abs(c.db - g.db)) < 1e-11 * np.max(np.abs(g.db))
    assert np.max(np.abs(c.divb - g.divb)) < 1e-11 * np.max(np.abs(g.divb))
