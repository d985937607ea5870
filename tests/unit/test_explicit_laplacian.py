"""The explicit viscosity's Laplacian and its residual stabilisation (dissipation.residual_rate;
fortran/gpm.f90 gpm_hydro, lstab).

Claims tested, with the operator assembled from the kernel itself (dv_y/dt for a unit v_y on
each particle of the periodic diffusion scene, ghost columns folded onto their owners):

* the paper's least-squares Laplacian (gamma = 0) has eigenvalues with positive real parts,
  ~ +0.47/h^2 on the lattice and ~ +0.2/h^2 on pseudo-random particles: real viscosity makes
  the modes the fit cannot represent grow (the paper's "slowly growing instability");
* with gamma = 1 no eigenvalue is left above round-off, on the lattice and on pseudo-random
  and random particles, while the decay rate of the resolved wave moves by < 1e-3;
* the added relaxation keeps each particle's energy (m v.dv + m du = 0 for its terms) and
  leaves the fields the fit reproduces (quadratics at order 2) untouched.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import RUNS, brute_csr
from test_gpm_conservative import random_state

from gpmtree import kernels

NU = 0.1


def viscous_operator(arrangement: str, gamma: float):
    """dv_y/dt = M v_y over the local particles of runs/mhd/diffusion.toml (v field, no
    artificial viscosity), M assembled column by column from gpm_hydro; and the mean h, x."""
    from gpmtree.driver import Simulation
    from gpmtree.problems import problem_schema
    from gpmtree.scene import load_scene

    sim = Simulation(load_scene(RUNS / "mhd" / "diffusion.toml", (f"particles.arrangement={arrangement}",),
                                problem_schema=problem_schema))
    p, nl = sim.p, sim.nl
    n, ntot = p.nloc, p.ntot
    owner = {int(i): k for k, i in enumerate(p.ids[:n])}
    own = np.array([owner[int(i)] for i in p.ids[:ntot]])
    pres = np.full(ntot, float(np.mean(p.pres[:n])))
    m = np.empty((n, n))
    for k in range(n):
        vel = np.zeros((p.pos.shape[0], ntot), order="F")
        vel[1, own == k] = 1.0
        r = kernels.gpm_hydro(2, p.pos, vel, p.mass, p.rho, pres, p.cs, p.h, nl.offsets, nl.indices,
                              0.0, 0.0, 0.0, nu=NU, residual_rate=gamma)
        m[:, k] = r.acc[1]
    return m, float(np.mean(p.h[:n])), p.pos[0, :n].copy()


@pytest.mark.parametrize("arrangement,growth", [("lattice", 0.4), ("pseudorandom", 0.15)])
def test_least_squares_laplacian_grows_and_the_residual_rate_removes_it(arrangement, growth):
    plain, h, x = viscous_operator(arrangement, 0.0)
    stab, _, _ = viscous_operator(arrangement, 1.0)
    scale = NU / h**2
    # measured +0.47 (lattice), +0.20 (pseudo-random) in units of nu/h^2
    assert np.linalg.eigvals(plain).real.max() > growth * scale
    # gamma = 1: the largest real part is the constant field's 0, up to round-off
    assert np.linalg.eigvals(stab).real.max() < 1e-10 * scale
    # the resolved wave (k = 2 pi): its Rayleigh quotient, nu k^2 to the fit's (kh)^2 error
    # (-2 % at k h = 0.63), moves by less than 1e-3 relative
    f = np.sin(2.0 * np.pi * x)
    rate = [-(f @ a @ f) / (f @ f) / (NU * (2.0 * np.pi) ** 2) for a in (plain, stab)]
    assert abs(rate[0] - 1.0) < 0.03
    assert abs(rate[1] - rate[0]) < 1e-3


def test_residual_rate_on_random_particles():
    stab, h, _ = viscous_operator("random", 1.0)
    assert np.linalg.eigvals(stab).real.max() < 1e-10 * NU / h**2


@pytest.mark.parametrize("ndim", [2, 3])
def test_residual_relaxation_keeps_energy_and_resolved_fields(rng, ndim):
    pos, vel, mass, rho, pres, cs, h = random_state(rng, ndim)
    n = pos.shape[1]
    b = np.asfortranarray(rng.normal(size=(ndim, n)))
    gof, gix = brute_csr(pos, h)

    def rates(v, bb, gamma):
        return kernels.gpm_hydro(2, pos, v, mass, rho, pres, cs, h, gof, gix, 0.0, 0.0, 0.0, b=bb, nu=NU,
                                 eta=0.3, residual_rate=gamma)

    a, c = rates(vel, b, 0.0), rates(vel, b, 1.0)   # noisy fields: the relaxation acts
    dacc, ddb, ddu = c.acc - a.acc, c.db - a.db, c.du - a.du
    kin = np.sum(vel * dacc, axis=0)
    mag = np.sum(b * ddb, axis=0) / (4.0 * np.pi * rho)
    # it is the relaxation toward the fitted value (gpm_fit's, the same weights) at nu/h^2, eta/h^2
    fit = kernels.gpm_fit(2, pos, mass, h, np.asfortranarray(np.vstack([vel, b])), gof, gix)
    relax = (fit.value - np.vstack([vel, b])) / h**2
    assert np.max(np.abs(relax)) > 1e-2 * np.max(np.abs(np.vstack([vel, b]))) / np.max(h) ** 2
    assert np.allclose(dacc, NU * relax[:ndim], rtol=0.0, atol=1e-9 * np.max(np.abs(NU * relax)))
    assert np.allclose(ddb, 0.3 * relax[ndim:], rtol=0.0, atol=1e-9 * np.max(np.abs(0.3 * relax)))
    assert np.max(np.abs(kin + mag + ddu)) < 1e-12 * np.max(np.abs(kin) + np.abs(mag))
    # quadratic fields are reproduced by the order-2 fit: nothing to relax
    q = np.asfortranarray(np.stack([1.0 + pos[0] * pos[-1] - 0.3 * pos[d] ** 2 for d in range(ndim)]))
    a, c = rates(q, q, 0.0), rates(q, q, 1.0)
    for name in ("acc", "db", "du"):
        x, y = getattr(a, name), getattr(c, name)
        assert np.max(np.abs(x - y)) < 1e-10 * np.max(np.abs(x)), name
