"""The balanced conservative form (gpmtree.balance; scheme.balance = true).

* the solve: L lam = R by conjugate gradients reaches its tolerance, and with the balanced pair
  vectors a uniform pressure (and a uniform Maxwell stress) exerts no force on disordered
  particles, to round-off — the plain conservative form's force there is O(P/(rho h));
* momentum (pair by pair) and kinetic + thermal + magnetic energy (semi-discrete) stay conserved
  to round-off with the balance, on disordered particles with unequal masses and h;
* lam = 0 is the plain form.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import brute_csr
from test_gpm_conservative import ALPHA, BETA, EPS, random_state

from gpmtree import balance, kernels

FOUR_PI = 4.0 * np.pi


def operators(order, pos, mass, h):
    gof, gix = brute_csr(pos, h)
    bop, _, nfail = kernels.gpm_operators(order, pos, mass, h, gof, gix)
    assert nfail == 0
    return bop, brute_csr(pos, h, mode="symmetric")


def solve(order, pos, mass, rho, h, bop, sof, six, tol=balance.TOLERANCE):
    """Serial solve (every particle local, no ghosts)."""
    res = kernels.gpm_balance_residual(order, pos, mass, rho, h, bop, sof, six)
    res -= res.mean(axis=1, keepdims=True)
    lam = np.zeros_like(res, order="F")
    direction = np.zeros_like(res, order="F")
    s, diag = kernels.gpm_balance_weights(pos, mass, rho, h, sof, six)

    def apply(which):
        x = lam if which == "lam" else direction
        return kernels.gpm_balance_apply(s, np.asfortranarray(x), sof, six)

    st = balance.cg(res, lam, direction, apply, lambda pairs: [float(np.sum(a * b)) for a, b in pairs], tol,
                    diag=diag)
    return lam, st, res


@pytest.mark.parametrize("ndim,order", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_uniform_state_exerts_no_force(rng, ndim, order):
    pos, _, mass, rho, _, cs, h = random_state(rng, ndim)
    n = pos.shape[1]
    bop, (sof, six) = operators(order, pos, mass, h)
    lam, st, res = solve(order, pos, mass, rho, h, bop, sof, six)
    assert st.residual <= balance.TOLERANCE and st.iterations > 0
    vel = np.zeros((ndim, n), order="F")
    pres = np.ones(n)
    b = np.asfortranarray(np.tile(rng.normal(size=(ndim, 1)), (1, n)))
    scale = 1.0 / (np.mean(rho) * np.mean(h))            # P/(rho h) for P = 1
    plain = kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, ALPHA, BETA,
                                           EPS, b=b)
    bal = kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, ALPHA, BETA,
                                         EPS, b=b, lam=lam)
    # plain: the zeroth-order error, O(1) in P/(rho h) on random particles (measured 0.1-1)
    assert np.max(np.abs(plain.acc)) > 1e-2 * scale
    # balanced: round-off; with the solve's 1e-14 residual in |R| measured 2e-14 to 9e-14 P/(rho h)
    # for P alone (the sums over O(100) pairs of O(P V/h) terms: the floor is 2e-14 to 4e-14)
    assert np.max(np.abs(bal.acc)) < 3e-13 * scale * max(1.0, float(np.max(np.sum(b * b, axis=0))))
    assert not np.any(bal.db)                             # uniform b, v = 0: no induction


@pytest.mark.parametrize("ndim,order", [(2, 2), (3, 1), (3, 2)])
def test_balanced_form_conserves_momentum_and_energy(rng, ndim, order):
    pos, vel, mass, rho, pres, cs, h = random_state(rng, ndim)
    bop, (sof, six) = operators(order, pos, mass, h)
    lam, _, _ = solve(order, pos, mass, rho, h, bop, sof, six)
    b = np.asfortranarray(rng.normal(size=pos.shape))
    r = kernels.gpm_hydro_conservative(order, pos, vel, mass, rho, pres, cs, h, bop, sof, six, ALPHA, BETA, EPS,
                                       b=b, lam=lam)
    force = mass * r.acc
    assert np.all(np.abs(np.sum(force, axis=1)) < 1e-13 * np.sum(np.abs(force)))
    vol = mass / rho
    divv = -r.drho / rho
    emag = vol * (np.sum(b * r.db, axis=0) + 0.5 * np.sum(b * b, axis=0) * divv) / FOUR_PI
    terms = [mass * np.sum(vel * r.acc, axis=0), mass * r.du, emag]
    assert abs(sum(np.sum(t) for t in terms)) < 1e-13 * sum(np.sum(np.abs(t)) for t in terms)


def test_zero_lambda_is_the_plain_form(rng):
    pos, vel, mass, rho, pres, cs, h = random_state(rng, 3)
    bop, (sof, six) = operators(2, pos, mass, h)
    args = (2, pos, vel, mass, rho, pres, cs, h, bop, sof, six, ALPHA, BETA, EPS)
    a = kernels.gpm_hydro_conservative(*args)
    z = kernels.gpm_hydro_conservative(*args, lam=np.zeros(pos.shape, order="F"))
    for name in ("acc", "drho", "du"):
        assert np.array_equal(getattr(a, name), getattr(z, name)), name
