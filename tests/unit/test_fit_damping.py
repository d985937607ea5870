"""The fit damping of the GPM gradient form (scheme.fit_damping; fortran/gpm.f90 gpm_hydro).

v and b relax toward their fitted values at g_i = C v_sig,i/h_i.  Claims tested:

* polynomial fields the fit reproduces (linear at order 1, quadratic at order 2) are not
  damped: the rates are those of C = 0 to round-off, on random particles;
* each particle's total energy is kept: m (v.dv + b.db/(4 pi rho) + du) of the damping terms
  vanishes to round-off at every particle;
* the mechanism it exists for: on the pseudo-random particles of the linear-wave scene the
  fitted gradient is far from antisymmetric, and the linear Alfven operator
  d(v +- b/sqrt(4 pi rho))/dt = (+-v_A b.D - g (I - V)) (v +- ...) has eigenvalues with positive
  real parts (growth up to 6.5 per unit time at order 2); with C = 2 none is left above
  round-off, while a resolved wave is damped at < 1e-4 of its frequency.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUNS, brute_csr
from test_gpm_conservative import ALPHA, BETA, EPS, random_state

from gpmtree import kernels

FOUR_PI = 4.0 * np.pi


def gradient_rates(order, pos, vel, mass, rho, pres, cs, h, b, damping):
    gof, gix = brute_csr(pos, h)
    return kernels.gpm_hydro(order, pos, vel, mass, rho, pres, cs, h, gof, gix, ALPHA, BETA, EPS, b=b,
                             fit_damping=damping)


def polynomial(rng, pos, order, ncomp):
    """ncomp random polynomials of total degree order in the coordinates, at the particles."""
    ndim = pos.shape[0]
    out = rng.normal(size=(ncomp, 1)) + rng.normal(size=(ncomp, ndim)) @ pos
    if order >= 2:
        for d in range(ndim):
            for e in range(d, ndim):
                out += rng.normal(size=(ncomp, 1)) * pos[d] * pos[e]
    return np.asfortranarray(out)


@pytest.mark.parametrize("ndim,order", [(2, 1), (2, 2), (3, 1), (3, 2)])
def test_resolved_fields_are_not_damped(rng, ndim, order):
    pos, _, mass, rho, pres, cs, h = random_state(rng, ndim)
    vel = polynomial(rng, pos, order, ndim)
    b = polynomial(rng, pos, order, ndim)
    plain = gradient_rates(order, pos, vel, mass, rho, pres, cs, h, b, 0.0)
    damped = gradient_rates(order, pos, vel, mass, rho, pres, cs, h, b, 2.0)
    # the fitted value of a reproduced polynomial is the particle's own to the solve's round-off
    # (condition numbers < 1e4: 1e-12 of the rates' scale); the damping rate g ~ 2 v_sig/h ~ 10
    for name in ("acc", "db", "du", "drho"):
        a, c = getattr(plain, name), getattr(damped, name)
        assert np.max(np.abs(a - c)) < 1e-10 * np.max(np.abs(a)), name


@pytest.mark.parametrize("ndim,order", [(2, 2), (3, 1), (3, 2)])
def test_damping_keeps_each_particles_energy(rng, ndim, order):
    pos, vel, mass, rho, pres, cs, h = random_state(rng, ndim)
    b = np.asfortranarray(rng.normal(size=(ndim, pos.shape[1])))  # noisy: strongly damped
    plain = gradient_rates(order, pos, vel, mass, rho, pres, cs, h, b, 0.0)
    damped = gradient_rates(order, pos, vel, mass, rho, pres, cs, h, b, 1.0)
    dacc, ddb, ddu = damped.acc - plain.acc, damped.db - plain.db, damped.du - plain.du
    kin = np.sum(vel * dacc, axis=0)
    mag = np.sum(b * ddb, axis=0) / (FOUR_PI * rho)
    assert np.max(np.abs(kin + mag)) > 1e-2 * np.max(np.abs(plain.du))  # the damping acts
    assert np.max(np.abs(kin + mag + ddu)) < 1e-12 * np.max(np.abs(kin) + np.abs(mag))


def alfven_operators():
    """b.D (the fitted gradient along the field) and V (the fitted value) as dense matrices
    over the local particles of the pseudo-random linear-wave scene (ghost columns folded
    onto their owners), with v_A and the damping rate per unit C."""
    from gpmtree.driver import Simulation
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    ov = ("particles.arrangement=pseudorandom", "problem.mode=alfven", "problem.angle=45")
    sim = Simulation(load_scene(RUNS / "mhd" / "linear_wave.toml", ov, problem_schema=problem_schema))
    p, nl, q = sim.p, sim.nl, sim.scene["problem"]
    n, ntot = p.nloc, p.ntot
    owner = {int(i): k for k, i in enumerate(p.ids[:n])}
    own = np.array([owner[int(i)] for i in p.ids[:ntot]])
    unit = np.zeros((n, ntot), order="F")
    unit[own, np.arange(ntot)] = 1.0   # field k: 1 on particle k and its images
    fit = kernels.gpm_fit(2, p.pos, p.mass, p.h, unit, nl.offsets, nl.indices)
    angle = np.radians(q["angle"])
    bhat = np.array([np.cos(angle), np.sin(angle), 0.0])
    bd = np.tensordot(bhat, np.transpose(fit.grad, (0, 2, 1)), 1)
    va = q["va"]
    rate = np.sqrt(q["cs"] ** 2 + va**2) / float(np.mean(p.h[:n]))
    return bd, fit.value.T, va, rate, p.pos[0, :n]


def test_damping_removes_the_growing_alfven_modes_of_disordered_particles():
    bd, value, va, rate, x = alfven_operators()
    n = bd.shape[0]
    resid = np.eye(n) - value

    def growth(c):
        return max(np.linalg.eigvals(s * va * bd - c * rate * resid).real.max() for s in (1.0, -1.0))

    # measured 6.5 per unit time: the wave's crossing time is 0.7, so unstable by far
    assert growth(0.0) > 3.0
    # with C = 2 the largest real part is that of the constant fields (0) up to round-off
    # (measured 2e-13 against eigenvalues of size v_A |b.D| ~ 70)
    assert growth(2.0) < 1e-9
    # a resolved wave (k = 2 pi, along x) is damped at a tiny fraction of its frequency
    f = np.sin(2.0 * np.pi * x)
    damping = 2.0 * rate * (f @ resid @ f) / (f @ f)
    omega = va * 2.0 * np.pi * np.cos(np.pi / 4.0)
    assert 0.0 <= damping < 1e-4 * omega
