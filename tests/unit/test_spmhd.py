"""Reference SPMHD (sph_mhd_forces, fortran/sph.f90): standard conservative SPMHD on the
reference SPH's kernel average Wbar_ij and symmetric lists, Gaussian units.

* b = 0 gives sph_forces' acc, de, snn, vrel bit for bit;
* total momentum is conserved to round-off on disordered particles in a periodic box (ghosts),
  and so is the total energy sum m (v^2/2 + e + |b|^2/(8 pi rho)) when d rho/dt is the
  continuity sum with the same Wbar; with the rate of the summed density (W(H_i) alone) it is
  not, unless all H are equal; the Borve term breaks both;
* a uniform field on a cubic lattice exerts no force; on pseudo-random particles it does (the
  known SPMHD defect, ~0.5 b^2/(8 pi rho H)), and the Borve term does not shrink that force: it
  turns the tension along b into pressure (the force of an isotropic pressure b^2/(8 pi)), which
  is what cures the tensile (pairing) instability;
* induction with v = A x: db_i = -(A T_i b - b tr(A T_i))/rho_i exactly, T_i the kernel's second
  moment sum; on a cubic lattice T_i is isotropic and db = (A b - b tr A) to lattice accuracy.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import brute_csr

from gpmtree import ics, kernels

ALPHA, BETA = 0.5, 1.0
SIGMA = {1: 4.0 / 3.0, 2: 40.0 / (7.0 * np.pi), 3: 8.0 / np.pi}  # cubic spline, support radius H


def with_ghosts(pos: np.ndarray, box: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions followed by the periodic images (shifts of -1, 0, 1 boxes per axis) that lie
    within reach of the box [0, box), and the source index of every column."""
    ndim, n = pos.shape
    cols, src = [pos], [np.arange(n)]
    for s in itertools.product((-1, 0, 1), repeat=ndim):
        if not any(s):
            continue
        q = pos + (np.asarray(s, float) * box)[:, None]
        keep = np.all((q > -reach) & (q < box[:, None] + reach), axis=0)
        cols.append(q[:, keep])
        src.append(np.nonzero(keep)[0])
    return np.asfortranarray(np.hstack(cols)), np.concatenate(src)


def pair_terms(pos, h, offsets, indices):
    """(i, j, g_ij, gh_ij, x_ij) of every pair the kernels use, x_ij = x_i - x_j:
    grad_i Wbar_ij = g_ij x_ij and grad_i W(r_ij, H_i) = gh_ij x_ij (numpy, from the kernel
    definition in fortran/kernels.f90)."""
    ndim = pos.shape[0]
    nloc = offsets.size - 1
    i = np.repeat(np.arange(nloc), np.diff(offsets))
    j = indices.astype(np.intp)
    x = pos[:, i] - pos[:, j]
    r = np.sqrt(np.sum(x * x, axis=0))
    keep = (i != j) & (r > 0) & (r < np.maximum(h[i], h[j]))
    i, j, x, r = i[keep], j[keep], x[:, keep], r[keep]

    def dw(q):
        return np.where(q < 0.5, -12 * q + 18 * q * q, np.where(q < 1, -6 * (1 - q) ** 2, 0.0))

    gi = SIGMA[ndim] * dw(r / h[i]) / h[i] ** (ndim + 1)
    gj = SIGMA[ndim] * dw(r / h[j]) / h[j] ** (ndim + 1)
    return i, j, 0.5 * (gi + gj) / r, gi / r, x


def periodic_state(rng, ndim: int, n: int, nngb: float = 40.0, random_b: bool = True):
    """Random particles in the unit periodic box with ghosts: unequal masses, H varying by
    +-20 %, random rho, P, converging velocities (viscosity acts) and a random b; ghosts copy
    their source.  Returns (fields, offsets, indices, nloc) with symmetric lists."""
    box = np.ones(ndim)
    pos = np.asfortranarray(rng.random((ndim, n)))
    h0 = (nngb / (n * {1: 2.0, 2: np.pi, 3: 4.0 * np.pi / 3.0}[ndim])) ** (1.0 / ndim)
    hloc = h0 * rng.uniform(0.8, 1.2, n)
    allpos, src = with_ghosts(pos, box, 1.001 * hloc.max())
    vel = rng.normal(scale=0.3, size=(ndim, n)) - 0.5 * (pos - 0.5)
    b = rng.normal(size=(ndim, n)) if random_b else np.zeros((ndim, n))
    mass, rho, pres = rng.uniform(0.5, 1.5, n), rng.uniform(0.8, 1.2, n), rng.uniform(0.5, 1.5, n)
    cs = np.sqrt(1.4 * pres / rho)

    def col(a):
        return np.asfortranarray(a[:, src])

    f = {"pos": allpos, "vel": col(vel), "mass": mass[src], "rho": rho[src], "pres": pres[src],
         "cs": cs[src], "h": hloc[src], "b": col(b)}
    off, idx = brute_csr(allpos, f["h"], n, mode="symmetric")
    return f, off, idx, n


def mhd(f, off, idx, borve=False):
    return kernels.sph_mhd_forces(f["pos"], f["vel"], f["mass"], f["rho"], f["pres"], f["cs"],
                                  f["h"], f["b"], off, idx, ALPHA, BETA, borve=borve)


def hydro(f, off, idx, pres, alpha, beta):
    """sph_forces on the same state with the given pressure (no field)."""
    return kernels.sph_forces(f["pos"], f["vel"], f["mass"], f["rho"], pres, f["cs"], f["h"], off,
                              idx, alpha, beta)


def uniform(b0, n: int) -> np.ndarray:
    """(len(b0), n) Fortran-ordered copies of the vector b0."""
    return np.asfortranarray(np.repeat(np.asarray(b0, float)[:, None], n, 1))


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ndim", [2, 3])
def test_zero_field_is_sph_forces_bit_for_bit(rng, ndim):
    # breaks if the hydrodynamic sums of sph_mhd_forces are formed in another order than
    # sph_forces' (a fused P + |b|^2/(8 pi) stress, a different Wbar, viscosity or pair set)
    f, off, idx, _ = periodic_state(rng, ndim, 300, random_b=False)
    r = mhd(f, off, idx)
    s = hydro(f, off, idx, f["pres"], ALPHA, BETA)
    for name in ("acc", "snn", "vrel"):
        assert np.array_equal(getattr(r, name), getattr(s, name)), name
    assert np.array_equal(r.de, s.du)
    assert not np.any(r.db) and not np.any(r.divb)
    # and the field matters: the same state with a field gives other accelerations
    f["b"] = np.asfortranarray(rng.normal(size=f["b"].shape))
    assert not np.allclose(mhd(f, off, idx).acc, s.acc)


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ndim", [2, 3])
def test_momentum_and_energy_conserved_to_round_off(rng, ndim):
    f, off, idx, n = periodic_state(rng, ndim, 400 if ndim == 2 else 500)
    r = mhd(f, off, idx)
    m, v, b, rho = f["mass"][:n], f["vel"][:, :n], f["b"][:, :n], f["rho"][:n]
    force = m * r.acc
    fscale = np.sum(np.abs(force))
    # pairwise antisymmetric terms (images pair with images): breaks with any i/j asymmetry
    # in the stress sum, e.g. M_i/rho_i^2 + M_j/rho_i^2, or the Borve term (checked below)
    assert np.max(np.abs(force.sum(axis=1))) < 1e-13 * fscale

    # d/dt sum m |b|^2/(8 pi rho) = sum m [b.db/(4 pi rho) - |b|^2/(8 pi rho^2) drho/dt]
    i, j, g, gi_only, x = pair_terms(f["pos"], f["h"], off, idx)
    vij = f["vel"][:, i] - f["vel"][:, j]
    mj = f["mass"][j]

    def drho(gg):  # continuity sum  d rho_i/dt = sum_j m_j v_ij . (gg x_ij)
        return np.bincount(i, weights=mj * gg * np.sum(vij * x, axis=0), minlength=n)

    work = np.sum(v * force, axis=0)
    heat = m * r.de
    dmag_b = m * np.sum(b * r.db, axis=0) / (4 * np.pi * rho)
    b2 = np.sum(b * b, axis=0)
    terms = [work, heat, dmag_b]
    scale = sum(np.sum(np.abs(t)) for t in terms)
    assert np.any(heat > 0)   # viscosity acts (approaching pairs)

    def rate(drho_dt):
        dmag_rho = -m * b2 / (8 * np.pi * rho**2) * drho_dt
        return np.sum(work) + np.sum(heat) + np.sum(dmag_b + dmag_rho)

    # with the matching Wbar continuity sum: conserved to round-off (breaks if the induction
    # or the magnetic stress changes form: they are each other's adjoints through Wbar)
    assert abs(rate(drho(g))) < 1e-12 * scale
    # with the rate of the summed density (W(H_i) only) the residual is
    # sum_i m_i |b_i|^2/(8 pi rho_i^2) sum_j m_j v_ij.(grad Wbar - grad W(H_i)): for H varying by
    # +-20 % it is 5e-5 (2-D) and 8e-5 (3-D) of the scale measured, far above round-off, so a run
    # with summed density and unequal H conserves the total energy only to that order
    assert abs(rate(drho(gi_only))) > 1e-6 * scale
    # the Borve term does work and exerts a net force: neither total is conserved
    rb = mhd(f, off, idx, borve=True)
    assert np.max(np.abs((m * rb.acc).sum(axis=1))) > 1e-4 * fscale


# ---------------------------------------------------------------------------------------------
def cubic_lattice(ndim: int, nper: int, h_over_dx: float):
    box = np.ones(ndim)
    pos = ics.arrange("lattice", (nper,) * ndim, np.zeros(ndim), box)
    return pos, box, h_over_dx / nper


def uniform_field_state(pos, box, H, b0):
    """Equal masses and H, summed density, no pressure, b = b0, at rest; periodic ghosts."""
    ndim, n = pos.shape
    allpos, src = with_ghosts(pos, box, 1.001 * H)
    ntot = allpos.shape[1]
    h = np.full(ntot, H)
    mass = np.full(ntot, 1.0 / n)
    go, gi = brute_csr(allpos, h, n)
    rho, _ = kernels.sph_density(allpos, mass, h, go, gi)
    rho = np.ascontiguousarray(rho[src])
    off, idx = brute_csr(allpos, h, n, mode="symmetric")
    f = {"pos": allpos, "vel": np.zeros((ndim, ntot), order="F"), "mass": mass, "rho": rho,
         "pres": np.zeros(ntot), "cs": np.ones(ntot), "h": h, "b": uniform(b0, ntot)}
    return f, off, idx, n


@pytest.mark.parametrize("ndim", [2, 3])
def test_uniform_field_on_a_lattice_is_at_rest(ndim):
    # a periodic cubic lattice: every neighbourhood is reflection-symmetric, so the stress
    # divergence vanishes; breaks with missing periodic images, a self-pair term or a pair set
    # that is not symmetric.  db and divb vanish term by term here (v_ij = 0, b_i - b_j = 0).
    b0 = [0.3, -0.5, 0.8][:ndim]
    pos, box, H = cubic_lattice(ndim, 16 if ndim == 2 else 8, 2.4)
    f, off, idx, n = uniform_field_state(pos, box, H, b0)
    f["pres"][:] = 0.7
    unit = np.dot(b0, b0) / (8 * np.pi * f["rho"][:n] * H)     # b^2/(8 pi rho H): the force scale
    for borve in (False, True):
        r = mhd(f, off, idx, borve=borve)
        assert np.max(np.abs(r.acc) / unit) < 1e-12      # ~60 terms of size ~unit: round-off
        assert not np.any(r.db) and not np.any(r.divb)


def test_uniform_field_on_pseudorandom_particles():
    ndim, nper = 3, 10
    b0 = np.array([0.3, -0.5, 0.8])
    box = np.ones(ndim)
    pos = ics.arrange("pseudorandom", (nper,) * ndim, np.zeros(ndim), box, jitter=0.25, seed=3)
    H = (57 * 3 / (4 * np.pi * nper**ndim)) ** (1 / 3)          # 57 neighbours on average
    f, off, idx, n = uniform_field_state(pos, box, H, b0)
    unit = b0 @ b0 / (8 * np.pi * f["rho"][:n] * H)
    r0, r1 = mhd(f, off, idx), mhd(f, off, idx, borve=True)
    err0 = np.linalg.norm(r0.acc, axis=0) / unit
    err1 = np.linalg.norm(r1.acc, axis=0) / unit
    # the known defect: a uniform field pushes disordered particles with a force of order
    # b^2/(8 pi rho H) (measured median 0.50, max 1.26 at jitter 0.25 dx and 58 neighbours;
    # 0 on the lattice above); the bound 0.1 fails if a uniform field exerted no force on
    # disordered particles (a stress built from b_i - b_j, or one constant-stress-corrected)
    assert np.median(err0) > 0.1
    # Borve leaves the size unchanged (the two agree to round-off: for uniform b,
    # acc = (b (b.X) - |b|^2/2 X)/(4 pi) without and -|b|^2/(8 pi) X with the term,
    # X = sum_j m_j (1/rho_i^2 + 1/rho_j^2) grad Wbar): it reflects the component along b
    assert np.allclose(err1, err0, rtol=1e-12, atol=0)
    bh = b0 / np.linalg.norm(b0)
    par0, par1 = bh @ r0.acc, bh @ r1.acc
    assert np.allclose(par1, -par0, rtol=1e-12, atol=1e-14 * unit.max())
    assert np.allclose(r1.acc - np.outer(bh, par1), r0.acc - np.outer(bh, par0), rtol=0,
                       atol=1e-13 * unit.max())
    # ... which is exactly the force of an isotropic pressure |b|^2/(8 pi): no tension is left
    s = hydro(f, off, idx, np.full(f["pos"].shape[1], b0 @ b0 / (8 * np.pi)), 0.0, 0.0)
    assert np.max(np.abs(r1.acc - s.acc)) < 1e-13 * np.max(np.abs(s.acc))


def test_borve_turns_tension_along_b_into_repulsion():
    # the tensile (pairing) instability in one pair: two particles on a line along b attract
    # without the Borve term (the stress along b is the tension -|b|^2/(8 pi) < 0) and repel with
    # it; across b they repel either way.  Breaks if the Borve term's sign or factor is wrong.
    b0 = np.array([0.0, 0.0, 1.0])
    for sep, along in ((np.array([0.0, 0.0, 0.3]), True), (np.array([0.3, 0.0, 0.0]), False)):
        pos = np.asfortranarray(np.column_stack([np.zeros(3), sep]))
        f = {"pos": pos, "vel": np.zeros((3, 2), order="F"), "mass": np.ones(2), "rho": np.ones(2),
             "pres": np.zeros(2), "cs": np.ones(2), "h": np.ones(2), "b": uniform(b0, 2)}
        off, idx = brute_csr(pos, f["h"], mode="symmetric")
        push0 = -mhd(f, off, idx).acc[:, 0] @ sep              # > 0: particle 0 pushed away from 1
        push1 = -mhd(f, off, idx, borve=True).acc[:, 0] @ sep
        assert push1 > 0
        assert (push0 < 0) if along else (push0 > 0)


# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("ndim", [2, 3])
def test_induction_with_a_linear_velocity(rng, ndim):
    # open lattice, v = A x, uniform b; interior particles (all neighbours within the lattice)
    nper = 20 if ndim == 2 else 12
    hdx = 2.4
    pos, _, H = cubic_lattice(ndim, nper, hdx)
    n = pos.shape[1]
    A = rng.normal(size=(ndim, ndim))
    b0 = np.array([0.3, -0.5, 0.8])[:ndim]
    h = np.full(n, H)
    mass = np.full(n, 1.0 / n)
    go, gi = brute_csr(pos, h)
    rho, _ = kernels.sph_density(pos, mass, h, go, gi)
    off, idx = brute_csr(pos, h, mode="symmetric")
    f = {"pos": pos, "vel": np.asfortranarray(A @ pos), "mass": mass, "rho": rho,
         "pres": np.ones(n), "cs": np.ones(n), "h": h, "b": uniform(b0, n)}
    r = mhd(f, off, idx)
    # exact identity for any arrangement: with T_i = sum_j m_j g_ij x_ij x_ij^T,
    # db_i = -(A T_i b - b tr(A T_i))/rho_i (breaks with any error in the induction sum)
    i, j, g, _, x = pair_terms(pos, h, off, idx)
    T = np.zeros((n, ndim, ndim))
    np.add.at(T, i, (mass[j] * g)[:, None, None] * x.T[:, :, None] * x.T[:, None, :])
    ATb = np.einsum("ab,nbc,c->an", A, T, b0)
    trAT = np.einsum("ab,nba->n", A, T)
    pred = -(ATb - b0[:, None] * trAT) / rho
    dscale = np.max(np.abs(r.db))
    assert np.max(np.abs(r.db - pred)) < 1e-12 * dscale
    # interior: the continuum answer (b.grad)v - b div v = A b - b tr A, to lattice accuracy.
    # By the cubic symmetry T_i = t_i I exactly, so db = c (A b - b tr A) with one scalar
    # c_i = -t_i/rho_i, the lattice sum of the kernel's second moment over the summed density
    # (1 in the continuum).  That lattice error oscillates with H/dx (aliasing of the spline on
    # the lattice), measured c - 1 = +1.2, -0.9, +0.3, -0.7 % (2-D) and +2.0, -1.9, +0.8, -0.25 %
    # (3-D) at H/dx = 2.0, 2.4, 3.0, 3.6: the bound 3 % is that envelope; a wrong factor in the
    # sum (the 1/2 of Wbar, 1/rho, a lost term) would be an O(1) error.
    inner = np.all((pos > H + 0.5 / nper) & (pos < 1 - H - 0.5 / nper), axis=0)
    assert inner.sum() >= 36
    exact = (A @ b0 - b0 * np.trace(A))[:, None]
    c = np.einsum("an,a->n", r.db[:, inner], exact[:, 0]) / (exact[:, 0] @ exact[:, 0])
    assert np.max(np.abs(r.db[:, inner] - c * exact)) < 1e-12 * dscale   # parallel to A b - b tr A
    assert np.max(np.abs(c - 1.0)) < 3e-2
    assert not np.any(r.divb)                      # uniform b: every b_i - b_j is 0


def test_facade_refuses_arrays_that_would_be_copied(rng):
    # kernels.check at the boundary: a C-ordered or float32 b, or a b not shaped like vel, is
    # refused before f2py could copy it silently
    f, off, idx, _ = periodic_state(rng, 2, 60)
    bads = ((np.ascontiguousarray(f["b"]), TypeError), (f["b"].astype(np.float32), TypeError),
            (np.asfortranarray(f["b"][:, :-1]), ValueError))
    for bad, err in bads:
        with pytest.raises(err, match="b:"):
            mhd({**f, "b": bad}, off, idx)
