"""GPM in conservative form (scheme.form = "conservative", fortran/gpm.f90).

* its operators are the fits: sum_j G_ij (f_j - f_i) is the fitted gradient, so the
  divergence (and with it drho/dt) equals the gradient form's to round-off, at every order;
* the pressure force is the negative adjoint of that divergence: total momentum and total
  energy (kinetic + internal) are conserved to round-off on disordered particles with unequal
  masses, unequal h and artificial viscosity acting (pairs approaching);
* on a symmetric neighbourhood it equals the gradient form (uniform lattice, linear P).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import brute_csr

from gpmtree import kernels

ALPHA, BETA, EPS = 0.5, 1.0, 0.1


def random_state(rng, ndim: int, n: int = 400, h0: float = 0.35):
    pos = np.asfortranarray(rng.random((ndim, n)))
    vel = np.asfortranarray(rng.normal(scale=0.3, size=(ndim, n)) - 0.5 * (pos - 0.5))  # converging
    mass = rng.uniform(0.5, 1.5, n)
    rho = rng.uniform(0.8, 1.2, n)
    pres = rng.uniform(0.5, 1.5, n)
    cs = np.sqrt(1.4 * pres / rho)
    h = h0 * rng.uniform(0.8, 1.2, n)
    return pos, vel, mass, rho, pres, cs, h


def conservative(order, pos, vel, mass, rho, pres, cs, h, weight="gaussian"):
    gof, gix = brute_csr(pos, h)
    bop, nfall, nfail = kernels.gpm_operators(order, pos, mass, h, gof, gix, weight=weight)
    assert nfail == 0
    sof, six = brute_csr(pos, h, mode="symmetric")
    return kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six,
                                          ALPHA, BETA, EPS, weight=weight)


def gradient(order, pos, vel, mass, rho, pres, cs, h, weight="gaussian"):
    gof, gix = brute_csr(pos, h)
    return kernels.gpm_hydro(order, pos, vel, mass, rho, pres, cs, h, gof, gix, ALPHA, BETA, EPS,
                             weight=weight)


WEIGHTS = sorted(kernels.WEIGHTS)


@pytest.mark.parametrize("weight", WEIGHTS)
@pytest.mark.parametrize("ndim,order", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_divergence_is_the_fitted_one(rng, ndim, order, weight):
    s = random_state(rng, ndim)
    c, g = conservative(order, *s, weight=weight), gradient(order, *s, weight=weight)
    scale = np.max(np.abs(g.drho))
    assert np.max(np.abs(c.drho - g.drho)) < 1e-11 * scale
    assert np.array_equal(c.nneigh, g.nneigh)


@pytest.mark.parametrize("weight", WEIGHTS)
@pytest.mark.parametrize("ndim,order", [(2, 1), (3, 1), (3, 2)])
def test_momentum_and_energy_conserved_to_round_off(rng, ndim, order, weight):
    pos, vel, mass, rho, pres, cs, h = s = random_state(rng, ndim)
    r = conservative(order, *s, weight=weight)
    force = r.acc * mass                                  # m_k dv_k/dt
    fscale = np.sum(np.abs(force))
    assert np.max(np.abs(force.sum(axis=1))) < 1e-13 * fscale
    # d/dt sum m (v^2/2 + e) = sum (v . F + m de/dt); the viscosity is active (approaching pairs)
    work = np.sum(vel * force, axis=0)
    heat = mass * r.du
    assert np.sum(np.abs(work)) > 0 and np.any(heat > 0)
    assert abs(np.sum(work) + np.sum(heat)) < 1e-12 * np.sum(np.abs(heat))
    # the gradient form does not conserve either: the test can tell the difference
    gr = gradient(order, *s, weight=weight)
    assert np.max(np.abs((gr.acc * mass).sum(axis=1))) > 1e-6 * fscale


def test_equals_gradient_form_on_a_lattice_with_linear_pressure():
    # interior of a uniform 2-D lattice, equal h off the lattice shells, no viscosity: the
    # symmetric neighbourhood makes the adjoint force -V sum_j (P_j + P_k) G_kj = -V grad P
    n = 24
    g1 = (np.arange(n) + 0.5) / n
    x, y = np.meshgrid(g1, g1, indexing="ij")
    pos = np.asfortranarray(np.vstack([x.ravel(), y.ravel()]))
    npart = pos.shape[1]
    h = np.full(npart, 3.1 / n)
    mass = np.full(npart, 1.0 / npart)
    rho = np.ones(npart)
    pres = 1.0 + 0.3 * pos[0] - 0.2 * pos[1]
    cs = np.sqrt(1.4 * pres)
    vel = np.zeros((2, npart), order="F")
    c = conservative(1, pos, vel, mass, rho, pres, cs, h)
    g = gradient(1, pos, vel, mass, rho, pres, cs, h)
    inner = np.all((pos > 7.0 / n) & (pos < 1.0 - 7.0 / n), axis=0)  # j's sphere symmetric too
    assert np.max(np.abs(c.acc[:, inner] - g.acc[:, inner])) < 1e-12
    assert np.allclose(g.acc[:, inner], np.array([[-0.3], [0.2]]), atol=1e-12)
