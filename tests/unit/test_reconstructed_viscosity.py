"""The reconstructed artificial viscosity of the GPM conservative form
(``physics.viscosity_switch = "reconstruct"``; fortran/gpm.f90 reconstructed_approach, and the
velocity gradients gpm_operators makes from the same fits).

* the gradients through the operators are the conservative form's fitted gradient: exact for a
  linear field on disordered particles, and their trace is the kernel's own divergence;
* a linear velocity field (a uniform compression with shear) feels no viscosity at all: the
  rates equal those with alpha = beta = 0 to round-off, where the paper's q is O(1);
* a velocity jump still does (the two sides' slopes disagree): heating where it converges;
* it only removes viscosity: never more heating than the paper's, none on a receding pair
  (an expanding flow with curvature, where an unclipped reconstruction would approach);
* momentum and total energy stay conserved to round-off (the pair structure is untouched);
* with zero slopes the kernel gives the same bits as without them (the fast 3-D path included).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import brute_csr

from gpmtree import kernels

ALPHA, BETA, EPS = 1.0, 2.0, 0.1


def cloud(rng, ndim: int, n: int = 500, h0: float = 0.3):
    pos = np.asfortranarray(rng.random((ndim, n)))
    mass = rng.uniform(0.5, 1.5, n)
    rho = rng.uniform(0.8, 1.2, n)
    pres = rng.uniform(0.5, 1.5, n)
    cs = np.sqrt(1.4 * pres / rho)
    h = h0 * rng.uniform(0.8, 1.2, n)
    return pos, mass, rho, pres, cs, h


def operators(order, pos, mass, h, vel=None, rows=None):
    gof, gix = brute_csr(pos, h)
    bop, _, nfail, grad = kernels.gpm_operators_and_gradients(order, pos, mass, h, gof, gix, vel, rows=rows)
    assert nfail == 0
    sof, six = brute_csr(pos, h, mode="symmetric")
    return bop, sof, six, grad


def rates(order, pos, vel, mass, rho, pres, cs, h, alpha=ALPHA, beta=BETA, reconstruct=False):
    bop, sof, six, g = operators(order, pos, mass, h, vel)
    gv = None
    if reconstruct:
        ndim, n = pos.shape
        gv = np.asfortranarray(g.reshape(ndim * ndim, n, order="F"))
    return kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, alpha, beta,
                                          EPS, gradv=gv)


def interior(pos, margin=0.3):
    return np.all((pos > margin) & (pos < 1 - margin), axis=0)


@pytest.mark.parametrize("ndim,order", [(2, 1), (3, 1), (3, 2)])
def test_pair_gradient_is_exact_for_a_linear_field(rng, ndim, order):
    pos, mass, rho, pres, cs, h = cloud(rng, ndim)
    a = rng.normal(size=(ndim, ndim))          # v_e = sum_d a[e, d] x_d
    vel = np.asfortranarray(a @ pos)
    bop, sof, six, g = operators(order, pos, mass, h, vel)
    assert g.shape == (ndim, ndim, pos.shape[1])
    assert np.array_equal(bop, operators(order, pos, mass, h)[0])   # the gradients change no operator
    assert np.max(np.abs(g - a.T[:, :, None])) < 1e-11 * np.max(np.abs(a))
    # the trace is the divergence the conservative kernel uses (continuity: drho = -rho div v)
    r = kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, 0.0, 0.0, EPS)
    np.testing.assert_allclose(-r.drho / rho, np.trace(g), rtol=0, atol=1e-11 * np.max(np.abs(a)))
    # rows: the same values for a subset, compact
    rows = np.arange(3, pos.shape[1], 7, dtype=np.int32)
    gr = operators(order, pos, mass, h, vel, rows=rows)[3]
    assert np.array_equal(gr, g[:, :, rows])


@pytest.mark.parametrize("ndim,order", [(2, 1), (3, 1), (3, 2)])
def test_linear_flow_feels_no_viscosity(rng, ndim, order):
    pos, mass, rho, pres, cs, h = cloud(rng, ndim)
    a = -0.8 * np.eye(ndim) + 0.3 * rng.normal(size=(ndim, ndim))   # compression + shear
    vel = np.asfortranarray(a @ (pos - 0.5))
    inviscid = rates(order, pos, vel, mass, rho, pres, cs, h, alpha=0.0, beta=0.0)
    paper = rates(order, pos, vel, mass, rho, pres, cs, h)
    recon = rates(order, pos, vel, mass, rho, pres, cs, h, reconstruct=True)
    # every pair approaches or recedes as the linear field says: the reconstruction takes all
    # of it away (round-off of the fitted slopes is what is left)
    scale = np.max(np.abs(inviscid.acc))
    assert np.max(np.abs(paper.acc - inviscid.acc)) > 0.1 * scale      # the paper's q acts
    assert np.max(np.abs(recon.acc - inviscid.acc)) < 1e-9 * scale
    assert np.max(np.abs(recon.du - inviscid.du)) < 1e-9 * np.max(np.abs(inviscid.du))


@pytest.mark.parametrize("ndim", [2, 3])
def test_a_velocity_jump_is_still_damped(rng, ndim):
    pos, mass, rho, pres, cs, h = cloud(rng, ndim, n={2: 800, 3: 2000}[ndim], h0=0.2)
    vel = np.zeros((ndim, pos.shape[1]), order="F")
    vel[0] = np.where(pos[0] < 0.5, 1.0, -1.0)        # a converging jump at x = 0.5
    inviscid = rates(1, pos, vel, mass, rho, pres, cs, h, alpha=0.0, beta=0.0)
    paper = rates(1, pos, vel, mass, rho, pres, cs, h)
    recon = rates(1, pos, vel, mass, rho, pres, cs, h, reconstruct=True)
    near = interior(pos, 0.2) & (np.abs(pos[0] - 0.5) < 0.05)
    heat_paper = mass[near] @ (paper.du - inviscid.du)[near]
    heat_recon = mass[near] @ (recon.du - inviscid.du)[near]
    assert heat_paper > 0
    # the slopes on the two sides of the jump disagree: a large part of the paper's heating
    # remains (measured: 0.49 of it in 3-D; a linear flow keeps 1e-9, test above)
    assert heat_recon > 0.3 * heat_paper
    far = interior(pos, 0.2) & (np.abs(pos[0] - 0.5) > 0.25)   # uniform flow there: nothing
    assert np.max(np.abs((recon.du - inviscid.du)[far])) < 1e-12


@pytest.mark.parametrize("ndim", [2, 3])
def test_receding_pairs_stay_inviscid(rng, ndim):
    # a curved expansion v = x |x|^2 about the centre: every pair recedes (vdotr > 0), yet the
    # midpoint reconstruction of a convex profile approaches; the viscosity must stay off
    pos, mass, rho, pres, cs, h = cloud(rng, ndim)
    x = pos - 0.5
    vel = np.asfortranarray(4.0 * x * np.sum(x * x, axis=0))
    inviscid = rates(1, pos, vel, mass, rho, pres, cs, h, alpha=0.0, beta=0.0)
    recon = rates(1, pos, vel, mass, rho, pres, cs, h, reconstruct=True)
    assert np.array_equal(recon.acc, inviscid.acc) and np.array_equal(recon.du, inviscid.du)


@pytest.mark.parametrize("ndim,order", [(2, 1), (3, 1), (3, 2)])
def test_momentum_and_energy_conserved_to_round_off(rng, ndim, order):
    pos, mass, rho, pres, cs, h = cloud(rng, ndim)
    vel = np.asfortranarray(rng.normal(scale=0.3, size=pos.shape) - 0.5 * (pos - 0.5))
    r = rates(order, pos, vel, mass, rho, pres, cs, h, reconstruct=True)
    force = r.acc * mass
    assert np.max(np.abs(force.sum(axis=1))) < 1e-13 * np.sum(np.abs(force))
    heat = mass * r.du
    work = np.sum(vel * force, axis=0)
    assert abs(np.sum(work) + np.sum(heat)) < 1e-12 * np.sum(np.abs(heat))
    # and the viscosity is not simply off on this random flow
    inviscid = rates(order, pos, vel, mass, rho, pres, cs, h, alpha=0.0, beta=0.0)
    assert np.max(np.abs(r.du - inviscid.du)) > 1e-3 * np.max(np.abs(inviscid.du))


@pytest.mark.parametrize("ndim,order", [(2, 1), (3, 1), (3, 2)])
def test_off_gives_the_same_bits(rng, ndim, order):
    pos, mass, rho, pres, cs, h = cloud(rng, ndim)
    vel = np.asfortranarray(rng.normal(size=pos.shape))
    bop, sof, six, _ = operators(order, pos, mass, h)
    args = (order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, ALPHA, BETA, EPS)
    a = kernels.gpm_hydro_conservative(*args)
    # zero slopes: the reconstruction's path (3-D order 1: the fast kernel's) leaves the approach
    b = kernels.gpm_hydro_conservative(*args, gradv=np.zeros((ndim * ndim, pos.shape[1]), order="F"))
    rows = np.arange(0, pos.shape[1], 3, dtype=np.int32)
    c = kernels.gpm_hydro_conservative(*args, rows=rows)
    for x, y in ((a.acc, b.acc), (a.du, b.du), (a.drho, b.drho), (a.acc[:, rows], c.acc), (a.du[rows], c.du)):
        assert np.array_equal(x, y)
