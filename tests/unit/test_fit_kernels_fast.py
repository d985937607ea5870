"""The fast GPM fit kernels (module gpm_gpm of fortran/gpm.f90, issue 13) against the kernels they
replaced (module gpm_gpm_ref, kept callable for this test and benchmarks/bench_fits.py).

Every moment, right-hand side and solve sums the same products in the same (row) order as the
old kernels, so without fused multiply-adds the outputs are bit-identical.  A build that
contracts products into FMAs (-march=native) rounds some of them differently; 1e-11 relative
bounds that: each product differs by <= 1 ulp (1.1e-16) and the scaled solves amplify it by
their condition number, which is below 1e4 on these well-filled neighbourhoods (C(ndim+order,
order) basis terms, >= 3x as many neighbours), so 1e-11 leaves a margin of ~10 and still catches
any wrong term (O(1) errors).  Each lane of arithmetic belongs to one particle: the outputs of a
particle do not depend on which other particles share the call (checked on a subset).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import brute_csr

from gpmtree import _kernels as _k
from gpmtree import kernels

RTOL = 1e-11  # see the module docstring
ALPHA, BETA, EPS = 0.5, 1.0, 0.1


def hydro(order, pos, vel, mass, rho, pres, cs, h, wc, *rest):
    """The fast gradient-form kernel without a field (MHD's nbf = 0), its outputs in the old
    kernel's order (db, divb dropped)."""
    out = _k.gpm_hydro_api(order, pos, vel, mass, rho, pres, cs, h, wc, np.zeros((0, pos.shape[1]), order="F"),
                           *rest, 0.0, 0.0, 0, 0.0)   # no explicit viscosity, resistivity, switch, fit damping
    return out[:4] + out[6:]


def conservative(order, pos, vel, mass, rho, pres, cs, h, wc, bop, *rest):
    none = np.zeros((0, pos.shape[1]), order="F")   # no field, no balance, no reconstructed viscosity
    out = _k.gpm_hydro_conservative_api(order, pos, vel, mass, rho, pres, cs, h, wc, bop, none, none, none, *rest)
    return out[:4] + out[6:]


def state(rng, ndim, order):
    n = {1: 80, 2: 500, 3: 1200}[ndim]
    pos = np.asfortranarray(rng.random((ndim, n)))
    target = 3 * kernels.nbasis(ndim, order) + 5
    vol = {1: 2.0, 2: np.pi, 3: 4 * np.pi / 3}[ndim]
    h = (target / (n * vol)) ** (1.0 / ndim) * rng.uniform(0.9, 1.1, n)
    vel = np.asfortranarray(rng.normal(scale=0.3, size=(ndim, n)) - 0.5 * (pos - 0.5))
    mass = rng.uniform(0.5, 1.5, n)
    rho = rng.uniform(0.8, 1.2, n)
    pres = rng.uniform(0.5, 1.5, n)
    cs = np.sqrt(1.4 * pres / rho)
    return pos, vel, mass, rho, pres, cs, h


def close(new, old):
    for a, b in zip(new, old):
        a, b = np.asarray(a, float), np.asarray(b, float)
        scale = max(float(np.max(np.abs(b))), 1e-300)
        assert np.max(np.abs(a - b)) <= RTOL * scale


@pytest.mark.parametrize("wname", sorted(kernels.WEIGHTS))
@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("ndim", [1, 2, 3])
def test_fast_kernels_match_old(ndim, order, wname, rng):
    pos, vel, mass, rho, pres, cs, h = state(rng, ndim, order)
    wc = kernels.weight_cut(wname)
    rc = kernels.RCOND_MIN
    off, idx = brute_csr(pos, h)
    fields = np.asfortranarray(np.vstack([pres, vel, rho]))
    close(_k.gpm_fit_api(order, pos, mass, h, wc, fields, off, idx, rc),
          _k.gpm_fit_ref_api(order, pos, mass, h, wc, fields, off, idx, rc))
    args = (order, pos, vel, mass, rho, pres, cs, h, wc, off, idx, ALPHA, BETA, EPS, rc)
    close(hydro(*args), _k.gpm_hydro_ref_api(*args))
    nb = kernels.nbasis(ndim, order)
    nofield = np.zeros((0, pos.shape[1]), order="F")   # no gradients
    bop = _k.gpm_operators_api(order, pos, mass, h, wc, off, idx, rc, nb, nofield)[:3]
    close(bop, _k.gpm_operators_ref_api(order, pos, mass, h, wc, off, idx, rc, nb))
    sof, six = brute_csr(pos, h, mode="symmetric")
    cargs = (order, pos, vel, mass, rho, pres, cs, h, wc, bop[0], sof, six, ALPHA, BETA, EPS)
    close(conservative(*cargs), _k.gpm_hydro_conservative_ref_api(*cargs))


def test_outputs_do_not_depend_on_the_batch(rng):
    """A particle's rates are bit-identical whether it is evaluated with all others or alone with
    a few (the lists of the first nq particles are a prefix of the CSR lists)."""
    pos, vel, mass, rho, pres, cs, h = state(rng, 3, 2)
    off, idx = brute_csr(pos, h)
    wc, rc = kernels.weight_cut("gaussian_c0"), kernels.RCOND_MIN
    full = hydro(2, pos, vel, mass, rho, pres, cs, h, wc, off, idx, ALPHA, BETA, EPS, rc)
    nq = 7
    part = hydro(2, pos, vel, mass, rho, pres, cs, h, wc, np.ascontiguousarray(off[:nq + 1]),
                 np.ascontiguousarray(idx[:off[nq]]), ALPHA, BETA, EPS, rc)
    for a, b in zip(full[:7], part[:7]):
        assert np.array_equal(a[..., :nq], b)


@pytest.mark.parametrize("eps", [EPS, 0.0])
@pytest.mark.parametrize("order", [1, 2])
def test_fast_kernels_match_old_with_skin_and_ghosts(order, eps, rng):
    """3-D (the specialised paths: the inline basis of gather, the conservative first-order pass
    kernel) with lists of radius 1.3 h, as in a run with smoothing.skin = 0.3, so that the skin
    entries are dropped by the compaction, and the last 300 particles ghosts (queried by nobody,
    seen by all).  eps = 0 makes the self pair's D_ii = 0/0, which the selection must drop."""
    pos, vel, mass, rho, pres, cs, h = state(rng, 3, order)
    n, nloc = pos.shape[1], pos.shape[1] - 300
    wc, rc = kernels.weight_cut("gaussian_c0"), kernels.RCOND_MIN
    off, idx = brute_csr(pos, 1.3 * h, nloc)
    args = (order, pos, vel, mass, rho, pres, cs, h, wc, off, idx, ALPHA, BETA, eps, rc)
    close(hydro(*args), _k.gpm_hydro_ref_api(*args))
    nb = kernels.nbasis(3, order)
    offa, idxa = brute_csr(pos, 1.3 * h)
    nofield = np.zeros((0, pos.shape[1]), order="F")   # no gradients
    bop = _k.gpm_operators_api(order, pos, mass, h, wc, offa, idxa, rc, nb, nofield)[:3]
    close(bop, _k.gpm_operators_ref_api(order, pos, mass, h, wc, offa, idxa, rc, nb))
    sof, six = brute_csr(pos, 1.3 * h, nloc, mode="symmetric")
    cargs = (order, pos, vel, mass, rho, pres, cs, h, wc, bop[0], sof, six, ALPHA, BETA, eps)
    close(conservative(*cargs), _k.gpm_hydro_conservative_ref_api(*cargs))
