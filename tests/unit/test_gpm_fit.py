"""GPM least-squares gradients (Maron & Howes 2003 sec. 2.1-2.2) against exact answers.

* exactness: an order-p fit reproduces any polynomial of degree <= p, so its gradient (and,
  for p >= 2, Laplacian) must equal the analytic one to round-off on random particles;
* convergence: on a smooth field the gradient error must fall as h^p (measured slope);
* fig. 1: with a background value and irregular particles the plain kernel gradient (eq. 1)
  fails (case 4), GPM does not.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import brute_csr

from gpmtree import kernels


def fit(order, pos, h, fields, mass=None, nquery=None, weight="gaussian"):
    n = pos.shape[1]
    mass = np.ones(n) if mass is None else mass
    hh = np.full(n, h) if np.isscalar(h) else h
    off, idx = brute_csr(pos, hh, nquery)
    return kernels.gpm_fit(order, np.asfortranarray(pos), mass, hh, np.asfortranarray(fields), off, idx,
                           weight=weight)


def poly_field(pos, degree, rng):
    """A random polynomial of the given total degree, its gradient and Laplacian (analytic)."""
    ndim = pos.shape[0]
    c0 = rng.normal()
    lin = rng.normal(size=ndim)
    f = c0 + lin @ pos
    grad = np.repeat(lin[:, None], pos.shape[1], axis=1).astype(float)
    lap = np.zeros(pos.shape[1])
    if degree >= 2:
        q = rng.normal(size=(ndim, ndim))
        q = 0.5 * (q + q.T)
        f = f + np.einsum("in,ij,jn->n", pos, q, pos)
        grad = grad + 2.0 * q @ pos
        lap = lap + 2.0 * np.trace(q)
    if degree >= 3:
        cub = rng.normal(size=ndim)
        f = f + cub @ pos**3
        grad = grad + 3.0 * cub[:, None] * pos**2
        lap = lap + 6.0 * cub @ pos
    return f, grad, lap


# neighbours needed: comfortably above the basis size C(ndim+order, order)
CASES = [(ndim, order) for ndim in (1, 2, 3) for order in (1, 2, 3)]


@pytest.mark.parametrize("weight", sorted(kernels.WEIGHTS))
@pytest.mark.parametrize(("ndim", "order"), CASES)
def test_exact_on_polynomials(ndim, order, weight, rng):
    n = {1: 60, 2: 400, 3: 1500}[ndim]
    pos = rng.uniform(0.0, 1.0, size=(ndim, n))
    target = 4 * kernels.nbasis(ndim, order)
    vol = {1: 2.0, 2: np.pi, 3: 4 * np.pi / 3}[ndim]
    h = (target / (n * vol)) ** (1.0 / ndim)
    # query the particles at least h from the open boundary (first in storage order), so that
    # every fit has its full neighbourhood; the others are neighbours only
    inner = np.all((pos > h) & (pos < 1.0 - h), axis=0)
    pos = np.asfortranarray(np.hstack([pos[:, inner], pos[:, ~inner]]))
    nq = int(inner.sum())
    f, grad, lap = poly_field(pos, order, rng)
    res = fit(order, pos, h, f[None, :], nquery=nq, weight=weight)
    f, grad, lap = f[:nq], grad[:, :nq], lap[:nq]
    assert res.nfail == 0 and res.nfall == 0
    scale = np.max(np.abs(grad))
    # round-off: the scaled normal equations lose ~cond digits; 1e-8 is far below any
    # truncation error (a wrong basis term gives O(1) errors) yet above round-off.
    assert np.max(np.abs(res.grad[:, 0, :] - grad)) < 1e-8 * scale
    assert np.max(np.abs(res.value[0] - f)) < 1e-9 * np.max(np.abs(f))
    if order >= 2:
        assert np.max(np.abs(res.lap[0] - lap)) < 1e-6 * max(np.max(np.abs(lap)), 1.0)
    if order < 3:
        # one degree more is not reproduced: the test can tell orders apart
        f2, grad2, _ = poly_field(pos, order + 1, rng)
        res2 = fit(order, pos, h, f2[None, :], nquery=nq, weight=weight)
        assert np.max(np.abs(res2.grad[:, 0, :] - grad2[:, :nq])) > 1e-4


def smooth_error(order, nper, rng):
    """Max gradient error of sin(2 pi x) cos(2 pi y) on a jittered 2-D lattice, h = 3 s."""
    s = 1.0 / nper
    g = (np.arange(nper) + 0.5) * s
    x, y = np.meshgrid(g, g, indexing="ij")
    pos = np.vstack([x.ravel(), y.ravel()]) + rng.uniform(-0.3 * s, 0.3 * s, size=(2, nper * nper))
    f = np.sin(2 * np.pi * pos[0]) * np.cos(2 * np.pi * pos[1])
    gx = 2 * np.pi * np.cos(2 * np.pi * pos[0]) * np.cos(2 * np.pi * pos[1])
    gy = -2 * np.pi * np.sin(2 * np.pi * pos[0]) * np.sin(2 * np.pi * pos[1])
    res = fit(order, pos, 3.0 * s, f[None, :])
    inner = np.all((pos > 0.2) & (pos < 0.8), axis=0)  # away from the open boundary
    err = np.hypot(res.grad[0, 0] - gx, res.grad[1, 0] - gy)[inner]
    return float(np.sqrt(np.mean(err**2)))


@pytest.mark.parametrize("order", [1, 2])
def test_convergence_order(order, rng):
    ns = (16, 32, 64)
    errs = [smooth_error(order, n, rng) for n in ns]
    slope = np.polyfit(np.log(1.0 / np.asarray(ns)), np.log(errs), 1)[0]
    # order p reproduces degree p, so the gradient error is O(h^p) on disordered particles;
    # allow 0.3 for the finite resolution ladder
    assert slope > order - 0.3, (errs, slope)


def kernel_gradient(x, q, w):
    """The plain kernel gradient of eq. (1): sum q x W / sum x^2 W."""
    return np.sum(q * x * w) / np.sum(x * x * w)


@pytest.mark.parametrize(("case", "xs", "background"), [
    (1, [-1.0, 1.0], 0.0), (2, [-1.0, 1.0, 1.0], 0.0), (3, [-1.0, 1.0], 10.0), (4, [-1.0, 1.0, 1.0], 10.0)])
def test_figure1_cases(case, xs, background):
    """Fig. 1: true gradient 1 everywhere; only the kernel gradient of case 4 is wrong."""
    x = np.array([0.0, *xs])
    q = background + x
    h = 1.5
    w = np.exp(-4 * x**2 / h**2)
    res = fit(1, x[None, :], h, q[None, :])
    assert abs(res.grad[0, 0, 0] - 1.0) < 1e-12      # GPM: exact in every case
    kg = kernel_gradient(x[1:], q[1:], w[1:])
    if case == 4:
        assert abs(kg - 1.0) > 1.0                      # eq. (1) obliterated by the background
    elif case in (1, 3):
        assert abs(kg - 1.0) < 1e-12


@pytest.mark.parametrize("order", [1, 2])
def test_c0_weight_makes_the_fit_continuous_at_h(order, rng):
    # one neighbour moved across r = h by 2e-8 h: with the paper's weight (e^-4 at r = h, 0
    # beyond) the fitted gradient of a non-polynomial field jumps by a finite amount; with
    # gaussian_c0 it changes by O(2e-8), as for any other small displacement
    h = 0.3
    pos = rng.uniform(-0.35, 0.35, size=(2, 60))
    pos[:, 0] = 0.0
    pos[:, 1] = [h * np.cos(0.7), h * np.sin(0.7)]
    jumps = {}
    for weight in sorted(kernels.WEIGHTS):
        grads = []
        for r in (1.0 - 1e-8, 1.0 + 1e-8):
            q = pos.copy()
            q[:, 1] *= r
            f = np.sin(3.0 * q[0]) * np.cos(2.0 * q[1])
            res = fit(order, q, np.full(60, h), f[None, :], nquery=1, weight=weight)
            grads.append(res.grad[:, 0, 0])
        jumps[weight] = np.max(np.abs(grads[1] - grads[0])) / np.max(np.abs(grads[0]))
    assert jumps["gaussian"] > 1e-4       # e^-4 of one weight in ~30: ~1e-3 relative
    assert jumps["gaussian_c0"] < 1e-6    # O(1e-8) times the fit's sensitivity


def test_unknown_weight_rejected():
    with pytest.raises(ValueError, match="unknown GPM weight 'cubic'"):
        kernels.weight_cut("cubic")


def test_degenerate_fit_is_counted():
    """Collinear neighbours in 2-D: no second-order fit exists; the fallback is counted."""
    x = np.linspace(-1, 1, 9)
    pos = np.vstack([x, np.zeros_like(x)])
    res = fit(2, pos, 1.5, (pos[0] * 2.0)[None, :])
    assert res.nfail == pos.shape[1]            # even first order is singular (no y extent)
    assert np.all(res.grad == 0.0)


def test_outputs_are_float64():
    pos = np.asfortranarray(np.random.default_rng(1).uniform(size=(2, 50)))
    res = fit(1, pos, 0.4, pos[:1].copy())
    assert res.grad.dtype == np.float64 and res.value.dtype == np.float64


def test_wrong_dtype_rejected():
    pos = np.asfortranarray(np.random.default_rng(1).uniform(size=(2, 20)).astype(np.float32))
    off, idx = brute_csr(pos.astype(float), np.full(20, 0.5))
    with pytest.raises(TypeError, match="float64"):
        kernels.gpm_fit(1, pos, np.ones(20), np.full(20, 0.5), np.ones((1, 20), order="F"), off, idx)
