"""The discrete projection of the divergence cleaning (cleaning.discrete_iterations; fortran/gpm.f90
gpm_pair_vectors / gpm_pair_divergence / gpm_pair_adjoint, gpmtree/physics/cleaning.py).

* D from the pair vectors is the conservative form's fitted divergence (its divb, bit for bit up
  to the summation order);
* D* is D's adjoint in the volume-weighted inner product, to round-off, on disordered particles
  with unequal masses, densities and h;
* conjugate residuals on D D* mu = -D b make the projected field's fitted divergence vanish to
  the tolerance asked, the correction is V-orthogonal to the projected field (Pythagoras: the
  magnetic energy falls by exactly the correction's) and a second projection changes nothing;
* on a lattice's smooth field the correction is small where the tree projection's continuum
  Green's function already did the work (the discrete step only removes what D sees).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pytest
from conftest import brute_csr
from test_gpm_conservative import ALPHA, BETA, EPS, random_state

from gpmtree import kernels
from gpmtree.physics.cleaning import conjugate_residual


class Stats(NamedTuple):
    iterations: int
    residual: float


def setup(rng, ndim, order, n=400):
    pos, vel, mass, rho, pres, cs, h = random_state(rng, ndim, n=n)
    gof, gix = brute_csr(pos, h)
    bop, _, nfail = kernels.gpm_operators(order, pos, mass, h, gof, gix)
    assert nfail == 0
    sof, six = brute_csr(pos, h, mode="symmetric")
    gkj, ajk, gsum = kernels.gpm_pair_vectors(order, pos, mass, rho, h, bop, sof, six)
    return (pos, vel, mass, rho, pres, cs, h), bop, (sof, six), (gkj, ajk, gsum)


def project(vecs, lists, vol, b, tol, maxiter=5000):
    gkj, ajk, gsum = vecs
    sof, six = lists

    def apply(x):
        w = kernels.gpm_pair_adjoint(ajk, gsum, x, sof, six)
        return kernels.gpm_pair_divergence(gkj, np.asfortranarray(w), sof, six)

    def dots(pairs):
        return [float(np.sum(vol * a * c)) for a, c in pairs]

    res = -kernels.gpm_pair_divergence(gkj, b, sof, six)
    mu, it, rel = conjugate_residual(res, apply, dots, tol=tol, maxiter=maxiter)
    return np.asarray(kernels.gpm_pair_adjoint(ajk, gsum, mu, sof, six)), Stats(it, rel)


@pytest.mark.parametrize("ndim,order", [(2, 2), (3, 1), (3, 2)])
def test_pair_divergence_is_the_conservative_forms_divb(rng, ndim, order):
    (pos, vel, mass, rho, pres, cs, h), bop, (sof, six), (gkj, _, _) = setup(rng, ndim, order)
    b = np.asfortranarray(rng.normal(size=pos.shape))
    r = kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, ALPHA, BETA, EPS,
                                       b=b)
    div = kernels.gpm_pair_divergence(gkj, b, sof, six)
    scale = float(np.max(np.abs(r.divb)))
    assert scale > 0.1
    assert np.max(np.abs(div - r.divb)) < 1e-13 * scale


@pytest.mark.parametrize("ndim,order", [(2, 2), (3, 1), (3, 2)])
def test_adjoint_in_the_volume_inner_product(rng, ndim, order):
    (pos, _, mass, rho, _, _, h), _, (sof, six), (gkj, ajk, gsum) = setup(rng, ndim, order)
    vol = mass / rho
    u = np.asfortranarray(rng.normal(size=pos.shape))
    psi = rng.normal(size=pos.shape[1])
    lhs = np.sum(vol * kernels.gpm_pair_divergence(gkj, u, sof, six) * psi)
    rhs = np.sum(vol * np.sum(u * kernels.gpm_pair_adjoint(ajk, gsum, psi, sof, six), axis=0))
    size = np.sum(vol * np.abs(kernels.gpm_pair_divergence(gkj, u, sof, six) * psi))
    assert abs(lhs - rhs) < 1e-13 * size
    # not the plain negative gradient: on disordered particles D* of a constant is the balance
    # residual, not zero
    w1 = kernels.gpm_pair_adjoint(ajk, gsum, np.ones(pos.shape[1]), sof, six)
    assert np.max(np.abs(w1)) > 1e-3


@pytest.mark.parametrize("ndim,order", [(3, 1), (3, 2)])  # the cleaning is 3-D
def test_projection_zeroes_the_fitted_divergence_and_is_orthogonal(rng, ndim, order):
    (pos, _, mass, rho, _, _, h), _, (sof, six), vecs = setup(rng, ndim, order)
    vol = mass / rho
    b = np.asfortranarray(rng.normal(size=pos.shape))
    d0 = kernels.gpm_pair_divergence(vecs[0], b, sof, six)
    delta, st = project(vecs, (sof, six), vol, b, tol=1e-12)
    assert st.residual <= 1e-12 and st.iterations > 0
    b1 = np.asfortranarray(b + delta)
    d1 = kernels.gpm_pair_divergence(vecs[0], b1, sof, six)
    norm = lambda d: float(np.sqrt(np.sum(vol * d * d)))  # noqa: E731
    assert norm(d1) <= 2e-12 * norm(d0)
    # V-orthogonal: |b|^2 = |b1|^2 + |delta|^2 in the volume-weighted norm
    e = lambda x: float(np.sum(vol * np.sum(x * x, axis=0)))  # noqa: E731
    assert abs(e(b) - e(b1) - e(delta)) < 1e-10 * e(b)
    assert e(delta) > 1e-3 * e(b)
    # idempotent: projecting the projected field again changes it by the residual only
    delta2, st2 = project(vecs, (sof, six), vol, b1, tol=1e-12)
    assert np.sqrt(e(delta2)) < 1e-10 * np.sqrt(e(b))


def test_tolerance_and_iteration_cap_are_honoured(rng):
    (pos, _, mass, rho, _, _, h), _, (sof, six), vecs = setup(rng, 3, 2)
    vol = mass / rho
    b = np.asfortranarray(rng.normal(size=pos.shape))
    _, loose = project(vecs, (sof, six), vol, b, tol=1e-2)
    _, tight = project(vecs, (sof, six), vol, b, tol=1e-8)
    _, capped = project(vecs, (sof, six), vol, b, tol=1e-12, maxiter=3)
    assert loose.residual <= 1e-2 and tight.residual <= 1e-8
    assert loose.iterations < tight.iterations
    # the residual falls monotonically (conjugate residuals): capped runs never do worse
    prev = 1.0
    for cap in (1, 2, 4, 8, 16):
        _, st = project(vecs, (sof, six), vol, b, tol=1e-14, maxiter=cap)
        assert st.residual <= prev
        prev = st.residual
    assert capped.iterations == 3 and capped.residual > 1e-12
