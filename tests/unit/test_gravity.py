"""Tests of the gravity kernels (gpmtree.gravity, fortran/gravity.f90): tree walk against
direct summation, the direct sum against an independent numpy evaluation, node multipoles
(masses and signed charges) against sums over their members, and the external potentials
(paper eq. 19) against their formulas and -grad Phi = F.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpmtree import gravity as G
from gpmtree import tree as T

# --------------------------------------------------------------------------- particle sets


def _f(a):
    return np.asfortranarray(a, dtype=np.float64)


def uniform(n, seed=1):
    return _f(np.random.default_rng(seed).random((3, n)))


def plummer(n, seed=2, a=1.0):
    """Plummer sphere of scale a (truncated at 20 a)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(0.0, 0.9989, n)              # mass fraction: r < 20 a
    r = a / np.sqrt(u ** (-2.0 / 3.0) - 1.0)
    v = rng.normal(size=(3, n))
    return _f(r * v / np.linalg.norm(v, axis=0))


def clustered(n, seed=3):
    """Five Gaussian clumps of widths 0.005..0.1 plus a 20 % uniform background."""
    rng = np.random.default_rng(seed)
    nb = n // 5
    parts = [rng.random((3, nb))]
    widths = [0.005, 0.01, 0.03, 0.06, 0.1]
    sizes = np.diff(np.linspace(0, n - nb, len(widths) + 1).astype(int))
    for w, k in zip(widths, sizes, strict=True):
        c = rng.random(3)[:, None]
        parts.append(c + w * rng.normal(size=(3, k)))
    return _f(np.concatenate(parts, axis=1))


SETS = {"uniform": uniform, "plummer": plummer, "clustered": clustered}


def setup(name, n=3000, eps=None, seed=None):
    pos = SETS[name](n) if seed is None else SETS[name](n, seed)
    m = np.full(n, 1.0 / n)
    if eps is None:                              # 1 % of the mean spacing of the bounding box
        eps = 0.01 * np.ptp(pos, axis=1).prod() ** (1 / 3) / n ** (1 / 3)
    tree = T.build_tree(pos, np.zeros(n))
    return pos, m, eps, tree


def rel_err(acc, ref):
    return np.linalg.norm(acc - ref, axis=0) / np.linalg.norm(ref, axis=0)


# --------------------------------------------------------------------------- spline kernel


def spline_numpy(r, h):
    """GADGET-2 (Springel 2005, eq. 4) spline kernel, written independently: (fac, wp) with
    acceleration -fac dx and potential wp for a unit source (G = 1)."""
    r = np.asarray(r, float)
    u = r / h
    fac = np.where(
        u < 0.5, (32 / 3 - 192 / 5 * u**2 + 32 * u**3) / h**3,
        np.where(u < 1.0,
                 (64 / 3 - 48 * u + 192 / 5 * u**2 - 32 / 3 * u**3 - 1 / (15 * u**3 + 1e-300))
                 / h**3, 1 / r**3))
    wp = np.where(
        u < 0.5, (-14 / 5 + 16 / 3 * u**2 - 48 / 5 * u**4 + 32 / 5 * u**5) / h,
        np.where(u < 1.0,
                 (-16 / 5 + 1 / (15 * u + 1e-300) + 32 / 3 * u**2 - 16 * u**3 + 48 / 5 * u**4
                  - 32 / 15 * u**5) / h, -1 / r))
    return fac, wp


def test_spline_kernel_formula_continuity_and_force():
    h = 0.7
    r = np.linspace(1e-3, 1.5, 2001)
    fac, wp = G.spline_kernel(r, h)
    ref_f, ref_w = spline_numpy(r, h)
    # the same polynomials evaluated in another order: agreement to a few ulp of 1/h**3
    np.testing.assert_allclose(fac, ref_f, rtol=1e-12, atol=0)
    np.testing.assert_allclose(wp, ref_w, rtol=1e-12, atol=0)
    # Newtonian beyond h, exactly
    out = r >= h
    np.testing.assert_allclose(fac[out], r[out] ** -3, rtol=1e-15)
    np.testing.assert_allclose(wp[out], -1 / r[out], rtol=1e-15)
    # Plummer-equivalent: Phi(0) = -1/eps with h = 2.8 eps
    _, w0 = G.spline_kernel(np.array([0.0]), h)
    assert w0[0] == pytest.approx(-G.SPLINE_H_PER_EPS / h, rel=1e-15)
    # force = -dPhi/dr: fac r = dwp/dr (central differences, step 1e-5: error ~ 1e-10 h^-3)
    d = 1e-5
    rr = np.array([0.1, 0.3, 0.349, 0.351, 0.5, 0.69, 0.71, 1.2])
    _, wp_p = G.spline_kernel(rr + d, h)
    _, wp_m = G.spline_kernel(rr - d, h)
    f_r, _ = G.spline_kernel(rr, h)
    np.testing.assert_allclose(f_r * rr, (wp_p - wp_m) / (2 * d), rtol=1e-8)
    # continuity at u = 1/2 and u = 1 (both pieces meet to round-off)
    for u0 in (0.5, 1.0):
        a = G.spline_kernel(np.array([u0 * h * (1 - 1e-12), u0 * h * (1 + 1e-12)]), h)
        np.testing.assert_allclose(a[0][0], a[0][1], rtol=1e-9)
        np.testing.assert_allclose(a[1][0], a[1][1], rtol=1e-9)


# --------------------------------------------------------------------------- direct sum


def direct_numpy(pos, m, eps, nq):
    """O(n^2) numpy reference with the documented softening max(2.8 eps_i, 2.8 eps_j)."""
    eps = np.broadcast_to(eps, m.shape)
    dx = pos[:, :nq, None] - pos[:, None, :]          # x_i - x_j, (3, nq, n)
    r = np.sqrt((dx**2).sum(0))
    h = G.SPLINE_H_PER_EPS * np.maximum(eps[:nq, None], eps[None, :])
    fac, wp = spline_numpy(np.where(r > 0, r, 1.0), h)
    fac[np.arange(nq), np.arange(nq)] = 0.0
    wp[np.arange(nq), np.arange(nq)] = 0.0
    acc = -(fac * m[None, :] * dx).sum(2)
    pot = (wp * m[None, :]).sum(1)
    return acc, pot


def test_direct_matches_numpy_with_per_particle_eps():
    pos, m, _, _ = setup("clustered", 600)
    rng = np.random.default_rng(7)
    eps = rng.uniform(0.001, 0.03, pos.shape[1])      # many pairs inside the spline
    m = rng.uniform(0.5, 2.0, pos.shape[1])
    acc, pot = G.direct(pos, m, eps, G=2.5, nquery=400)
    ref_a, ref_p = direct_numpy(pos, m, eps, 400)
    # same pair terms summed in another order: round-off, ~1e-14 of the largest terms
    np.testing.assert_allclose(acc, 2.5 * ref_a, rtol=1e-10, atol=1e-10 * np.abs(ref_a).max())
    np.testing.assert_allclose(pot, 2.5 * ref_p, rtol=1e-11)


def test_direct_conserves_momentum():
    pos, _, _, _ = setup("plummer", 2000)
    rng = np.random.default_rng(4)
    m = rng.uniform(0.1, 1.0, 2000)
    eps = rng.uniform(0.01, 0.2, 2000)               # variable softening: max() is symmetric
    acc, _ = G.direct(pos, m, eps)
    total = (m * acc).sum(axis=1)
    scale = (m * np.linalg.norm(acc, axis=0)).sum()
    # pairwise antisymmetric forces: the net force vanishes to round-off (1e-16 per term)
    assert np.abs(total).max() < 1e-13 * scale


# --------------------------------------------------------------------------- tree vs direct


@pytest.mark.parametrize("name", list(SETS))
def test_theta_zero_is_the_direct_sum(name):
    pos, m, eps, tree = setup(name)
    rng = np.random.default_rng(5)
    eps_i = eps * rng.uniform(0.5, 5.0, pos.shape[1])  # per-particle softening too
    for e in (eps, eps_i):
        mp = G.multipoles(tree, m, e)
        res = G.accelerations(tree, mp, 2000, G=1.7, theta=0.0)
        ref_a, ref_p = G.direct(pos, m, e, G=1.7, nquery=2000)
        # theta = 0 opens every node: the same pair sum in another order (round-off only)
        assert rel_err(res.acc, ref_a).max() < 1e-10
        assert np.abs(res.pot / ref_p - 1).max() < 1e-10
        assert np.all(res.npn == 0) and np.all(res.npp == pos.shape[1] - 1)


@pytest.mark.parametrize("name", list(SETS))
def test_force_error_falls_with_theta(name):
    pos, m, eps, tree = setup(name)
    mp = G.multipoles(tree, m, eps)
    ref_a, ref_p = G.direct(pos, m, eps, nquery=pos.shape[1])
    med, p99, cost = [], [], []
    for theta in (1.0, 0.7, 0.5, 0.3):
        res = G.accelerations(tree, mp, pos.shape[1], theta=theta)
        e = rel_err(res.acc, ref_a)
        med.append(np.median(e))
        p99.append(np.percentile(e, 99))
        cost.append(res.interactions.mean())
    assert np.all(np.diff(med) < 0) and np.all(np.diff(p99) < 0), (med, p99)
    assert np.all(np.diff(cost) > 0)
    # quadrupole order at theta = 0.5: the error terms are O(theta^3) ~ 1e-2 of the force at
    # worst; measured p99 1.6e-3..1.8e-3 on these sets -- 1 % leaves room for other seeds
    assert p99[2] < 1e-2


@pytest.mark.parametrize("name", list(SETS))
def test_quadrupole_beats_monopole(name):
    pos, m, eps, tree = setup(name)
    mp = G.multipoles(tree, m, eps)
    ref_a, _ = G.direct(pos, m, eps, nquery=pos.shape[1])
    e1 = rel_err(G.accelerations(tree, mp, pos.shape[1], theta=0.7, order=1).acc, ref_a)
    e2 = rel_err(G.accelerations(tree, mp, pos.shape[1], theta=0.7, order=2).acc, ref_a)
    assert np.median(e2) < 0.5 * np.median(e1)     # one order in theta better (~0.7x or less)
    assert np.percentile(e2, 99) < np.percentile(e1, 99)


def test_potential_energy_matches_direct():
    pos, m, eps, tree = setup("plummer", 4000)
    mp = G.multipoles(tree, m, eps)
    _, ref_p = G.direct(pos, m, eps)
    w_ref = G.potential_energy(m, ref_p)
    for theta, tol in ((0.0, 1e-12), (0.5, 1e-4), (0.8, 1e-3)):
        w = G.potential_energy(m, G.accelerations(tree, mp, pos.shape[1], theta=theta).pot)
        # theta = 0: round-off; else the potential errors (one order of r smaller than the
        # force errors) partly average out in the sum: measured 1.5e-5 (0.5), 7.9e-5 (0.8)
        assert abs(w / w_ref - 1) < tol, (theta, w, w_ref)


def test_relative_criterion():
    pos, m, eps, tree = setup("clustered", 4000)
    n = pos.shape[1]
    mp = G.multipoles(tree, m, eps)
    ref_a, _ = G.direct(pos, m, eps)
    # first step: no previous |a| -> the geometric criterion with theta, bit for bit
    geo = G.accelerations(tree, mp, n, theta=0.6)
    first = G.accelerations(tree, mp, n, theta=0.6, criterion="relative", alpha=0.001)
    np.testing.assert_array_equal(first.acc, geo.acc)
    aold = np.linalg.norm(geo.acc, axis=0)
    med, p99, cost = [], [], []
    for alpha in (0.01, 0.003, 0.001):
        res = G.accelerations(tree, mp, n, criterion="relative", alpha=alpha, aold=aold)
        e = rel_err(res.acc, ref_a)
        med.append(np.median(e))
        p99.append(np.percentile(e, 99))
        cost.append(res.interactions.mean())
    # the median falls with alpha (measured 3.0e-4, 1.1e-4, 4.6e-5); the tail flattens below
    # alpha ~ 0.003 (p99 2.0e-3, 1.1e-3, 1.1e-3: the worst targets are set by the group's
    # smallest |a_old|), so only the ends are compared there
    assert np.all(np.diff(med) < 0) and np.all(np.diff(cost) > 0), (med, cost)
    assert p99[-1] < p99[0], p99
    # GADGET-2's criterion bounds the error of a node's monopole by ~alpha |a|; at quadrupole
    # order and alpha = 0.001 the p99 force error is well below 1 % (measured 1.1e-3)
    assert p99[-1] < 1e-2


@pytest.mark.parametrize("ngroup", [1, 7, 16, 64])
def test_groups_and_oversized_leaves(ngroup):
    """Any group size gives the direct sum at theta = 0, also with coincident particles (a
    leaf of 40 equal keys, split into chunks of ngroup targets) and nquery < n."""
    pos = uniform(1500)
    pos[:, 100:140] = pos[:, [100]]                  # 40 coincident particles
    pos = _f(pos)
    m = np.random.default_rng(3).uniform(0.5, 1.0, 1500)
    tree = T.build_tree(pos, np.zeros(1500))
    assert tree.node_count[: tree.nnodes][tree.node_child[: tree.nnodes] == 0].max() >= 40
    mp = G.multipoles(tree, m, 0.003)
    res = G.accelerations(tree, mp, 1000, theta=0.0, ngroup=ngroup)
    ref_a, ref_p = G.direct(pos, m, 0.003, nquery=1000)
    scale = np.linalg.norm(ref_a, axis=0).max()      # coincident members: some |a| ~ 0 exactly
    assert np.abs(res.acc - ref_a).max() < 1e-10 * scale
    assert np.abs(res.pot / ref_p - 1).max() < 1e-10
    res = G.accelerations(tree, mp, 1000, theta=0.6, ngroup=ngroup)
    e = np.linalg.norm(res.acc - ref_a, axis=0) / scale
    assert np.percentile(e, 99) < 1e-2               # as test_force_error_falls_with_theta


def test_arbitrary_targets():
    pos, m, eps, tree = setup("plummer")
    tgt = _f(np.random.default_rng(9).normal(scale=2.0, size=(3, 700)))
    mp = G.multipoles(tree, m, eps)
    ref_a, ref_p = G.direct(pos, m, eps, targets=tgt, eps_targets=0.02)
    res0 = G.accelerations_at(tree, mp, tgt, 0.02, theta=0.0)
    assert rel_err(res0.acc, ref_a).max() < 1e-10    # everything opened: round-off
    assert np.abs(res0.pot / ref_p - 1).max() < 1e-10
    assert np.all(res0.npp == pos.shape[1])           # nothing excluded
    res = G.accelerations_at(tree, mp, tgt, 0.02, theta=0.5)
    assert np.percentile(rel_err(res.acc, ref_a), 99) < 1e-2   # as test_force_error_falls


# --------------------------------------------------------------------------- multipoles


def members(tree, p):
    """Particle indices (0-based) of node p (0-based)."""
    a = tree.node_first[p] - 1
    return tree.perm[a:a + tree.node_count[p]] - 1


@pytest.mark.parametrize("signed", [False, True])
def test_multipoles_against_member_sums(signed):
    pos, _, _, tree = setup("clustered", 2000)
    rng = np.random.default_rng(11)
    w = rng.uniform(0.5, 1.5, 2000)
    if signed:
        w *= np.where(rng.random(2000) < 0.5, -1.0, 1.0)
        w -= w.mean()                                # zero net charge: the monopole vanishes
    eps = rng.uniform(0.0, 0.01, 2000)
    mp = G.multipoles(tree, w, eps)
    for p in range(tree.nnodes):
        idx = members(tree, p)
        x, ww = pos[:, idx], w[idx]
        aw = np.abs(ww).sum()
        c = (np.abs(ww) * x).sum(1) / aw
        s = x - c[:, None]
        d = (ww * s).sum(1)
        q = (ww[None, None, :] * (3 * s[:, None, :] * s[None, :, :]
                                 - (s**2).sum(0)[None, None, :] * np.eye(3)[:, :, None])).sum(2)
        scale = aw * np.abs(s).max() ** 2 + 1e-300
        assert mp.node_mass[p] == pytest.approx(ww.sum(), abs=1e-13 * aw)
        assert mp.node_absw[p] == pytest.approx(aw, rel=1e-13)
        np.testing.assert_allclose(mp.node_cen[:, p], c, rtol=0, atol=1e-13)
        # children combined by the shift formulas: round-off of the member sums
        np.testing.assert_allclose(mp.node_dip[:, p], d, rtol=0, atol=1e-12 * aw)
        np.testing.assert_allclose(mp.node_quad[:, p], q[[0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]],
                                   rtol=0, atol=1e-11 * scale)
        assert mp.node_ext[p] == pytest.approx(np.sqrt((s**2).sum(0)).max(), rel=1e-13)
        assert mp.node_hmax[p] == pytest.approx(G.SPLINE_H_PER_EPS * eps[idx].max(), rel=1e-15)
        if not signed:                # centre of mass: no dipole (round-off of w |x| sums)
            assert np.abs(mp.node_dip[:, p]).max() < 1e-13 * aw * np.abs(x).max()
    if signed:
        assert abs(mp.node_mass[0]) < 1e-12 * mp.node_absw[0]


def test_signed_charges_walk_against_direct():
    pos, _, _, tree = setup("uniform", 3000)
    rng = np.random.default_rng(12)
    # a neutral, smoothly varying charge density (the kind divergence cleaning sees)
    q = np.sin(2 * np.pi * pos[0]) * np.cos(2 * np.pi * pos[1]) + 0.3 * rng.normal(size=3000)
    q -= q.mean()
    mp = G.multipoles(tree, q, 0.002)
    ref_a, ref_p = G.direct(pos, q, 0.002)
    rms = np.sqrt((ref_a**2).sum(0).mean())
    res0 = G.accelerations(tree, mp, 3000, theta=0.0)
    assert np.abs(res0.acc - ref_a).max() < 1e-10 * rms
    errs = []
    for theta in (0.9, 0.6, 0.4):
        res = G.accelerations(tree, mp, 3000, theta=theta)
        errs.append(np.percentile(np.linalg.norm(res.acc - ref_a, axis=0), 99) / rms)
    assert np.all(np.diff(errs) < 0), errs
    # the dipole and quadrupole terms carry a neutral node's field: without them the error
    # would be O(1) of the rms field; with them it falls like a quadrupole expansion
    assert errs[-1] < 1e-2


# --------------------------------------------------------------------------- external


def point_mass_quadrature(r, gm, r0):
    """Phi(r) = -int_r^inf GM/s^2 (1 - e^-(s/r0)^3) ds by Gauss-Legendre in t = r/s in (0, 1]:
    the integrand GM/r (1 - e^-(r/(t r0))^3) is smooth in t (flat near t = 0)."""
    t, wq = np.polynomial.legendre.leggauss(200)
    out = []
    for ri in np.atleast_1d(r):
        # split at the kernel's scale t ~ ri/r0 so that both pieces are smooth
        edges = np.unique(np.clip([0.0, 0.5 * ri / r0, ri / r0, 2 * ri / r0, 1.0], 0, 1))
        tot = 0.0
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            s = 0.5 * (b - a) * t + 0.5 * (a + b)
            tot += 0.5 * (b - a) * np.sum(wq * -np.expm1(-(ri / (s * r0)) ** 3))
        out.append(-gm / ri * tot)
    return np.array(out)


def test_point_mass_eq19():
    gm, r0 = 2.0, 0.3
    c = np.array([0.1, -0.2, 0.3])
    r = np.geomspace(1e-3, 30.0, 60)
    dirs = np.random.default_rng(13).normal(size=(3, 60))
    dirs /= np.linalg.norm(dirs, axis=0)
    pos = _f(c[:, None] + r * dirs)
    acc, pot = G.external_point_mass(pos, gm, r0, c)
    f_ref = -gm / r**2 * -np.expm1(-(r / r0) ** 3)
    np.testing.assert_allclose(acc, f_ref * dirs, rtol=1e-13, atol=1e-15)
    # the closed form with Gamma(2/3, X) against an independent quadrature of the force
    np.testing.assert_allclose(pot, point_mass_quadrature(r, gm, r0), rtol=1e-12)
    # -grad Phi = F by central differences, step s = 1e-5 max(r, r0): truncation ~s^2 ~ 1e-10
    # relative, round-off 1e-16 |Phi| / s <~ 1e-10 GM/r0^2
    for k in range(0, 60, 7):
        x = pos[:, k]
        s = 1e-5 * max(r[k], r0)
        grad = np.zeros(3)
        for d in range(3):
            xp, xm = _f((x + s * np.eye(3)[d])[:, None]), _f((x - s * np.eye(3)[d])[:, None])
            grad[d] = (G.external_point_mass(xp, gm, r0, c)[1][0]
                       - G.external_point_mass(xm, gm, r0, c)[1][0]) / (2 * s)
        np.testing.assert_allclose(-grad, acc[:, k], rtol=1e-7, atol=1e-8 * gm / r0**2)
    # finite at the centre: a = 0, Phi(0) = -GM Gamma(2/3) / r0; Newtonian far out
    a0, p0 = G.external_point_mass(_f(c[:, None]), gm, r0, c)
    assert np.all(a0 == 0.0) and p0[0] == pytest.approx(-gm * math.gamma(2 / 3) / r0, rel=1e-14)
    assert pot[-1] == pytest.approx(-gm / r[-1], rel=1e-14)
    # the small-X series and the exponential branch meet (X = 1e-3)
    rb = r0 * 1e-1 * np.array([1 - 1e-9, 1 + 1e-9])
    pb = G.point_mass_potential(rb, gm, r0)
    assert pb[0] == pytest.approx(pb[1], rel=1e-9)


def test_uniform_and_harmonic():
    pos = uniform(50)
    g = np.array([0.0, -9.8, 1.0])
    acc, pot = G.external_uniform(pos, g)
    np.testing.assert_array_equal(acc, np.repeat(g[:, None], 50, axis=1))
    np.testing.assert_allclose(pot, -(g @ pos), rtol=1e-15)
    c = np.array([0.5, 0.5, 0.2])
    acc, pot = G.external_harmonic(pos, 3.0, c)
    np.testing.assert_allclose(acc, -9.0 * (pos - c[:, None]), rtol=1e-15)
    np.testing.assert_allclose(pot, 4.5 * ((pos - c[:, None]) ** 2).sum(0), rtol=1e-15)
    # -grad Phi = F (Phi quadratic: central differences are exact up to round-off)
    for fn, args in ((G.external_uniform, (g,)), (G.external_harmonic, (3.0, c))):
        a, _ = fn(pos[:, :1].copy(order="F"), *args)
        grad = [(fn(_f(pos[:, :1] + 1e-4 * np.eye(3)[:, [d]]), *args)[1][0]
                 - fn(_f(pos[:, :1] - 1e-4 * np.eye(3)[:, [d]]), *args)[1][0]) / 2e-4
                for d in range(3)]
        np.testing.assert_allclose(-np.array(grad), a[:, 0], rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------- input checks


def test_bad_inputs():
    pos, m, eps, tree = setup("uniform", 200)
    with pytest.raises(TypeError):
        G.multipoles(tree, m.astype(np.float32), eps)
    with pytest.raises(ValueError):
        G.multipoles(tree, m[:100], eps)
    with pytest.raises(ValueError):
        G.multipoles(tree, m, -1.0)
    mp = G.multipoles(tree, m, eps)
    with pytest.raises(ValueError):
        G.accelerations(tree, mp, 200, criterion="fancy")
    with pytest.raises(ValueError):
        G.accelerations(tree, mp, 200, order=3)
    with pytest.raises(ValueError):
        G.accelerations(tree, mp, 201)
    with pytest.raises(ValueError):                   # C-ordered (3, n) targets
        G.accelerations_at(tree, mp, np.ascontiguousarray(np.ones((3, 5))))
    with pytest.raises(ValueError):
        G.direct(np.ascontiguousarray(pos), m)
    pos2 = _f(np.random.default_rng(0).random((2, 50)))
    with pytest.raises(ValueError):
        G.multipoles(T.build_tree(pos2, np.zeros(50)), np.ones(50))


@pytest.mark.parametrize("name", list(SETS))
def test_refitted_tree_keeps_the_criterion(name):
    """Node updates between rebuilds (sec. 3.4, gpmtree.tree.refit_tree): a tree built on the
    old positions, its boxes refitted to particles moved by 0.3 of their nearest-neighbour
    distance (more than a run's particles move between rebuilds: the lists' skin), gives forces
    as accurate as a fresh build at the same theta for about the same cost, and theta = 0 is
    still the direct sum; the refitted boxes are the tight boxes of each node's particles.
    Measured p99 refitted / fresh: 1.02-1.27 (theta 0.8), 0.79-1.02 (0.5); interactions within
    10 %.  (Moved by one nearest distance: the same accuracy for up to 1.7x the interactions.)"""
    pos, m, eps, tree = setup(name)
    n = pos.shape[1]
    d2 = np.sum((pos[:, :, None] - pos[:, None, :]) ** 2, axis=0)
    np.fill_diagonal(d2, np.inf)
    v = np.random.default_rng(7).normal(size=pos.shape)
    moved = _f(pos + 0.3 * np.sqrt(d2.min(axis=1)) * v / np.linalg.norm(v, axis=0))
    T.refit_tree(tree, moved)
    assert np.array_equal(tree.spos, moved[:, tree.perm - 1].T)
    for k in range(tree.nnodes):                     # tight boxes of the members
        a, c = tree.node_first[k] - 1, tree.node_count[k]
        mem = tree.spos[a:a + c]
        assert np.array_equal(tree.node_bmin[:, k], mem.min(axis=0))
        assert np.array_equal(tree.node_bmax[:, k], mem.max(axis=0))
    ref_a, _ = G.direct(moved, m, eps, nquery=n)
    mp = G.multipoles(tree, m, eps)
    assert rel_err(G.accelerations(tree, mp, n, theta=0.0).acc, ref_a).max() < 1e-10
    fresh = T.build_tree(moved, np.zeros(n))
    mpf = G.multipoles(fresh, m, eps)
    for theta in (0.5, 0.8):
        a, b = G.accelerations(tree, mp, n, theta=theta), G.accelerations(fresh, mpf, n, theta=theta)
        e_ref, e_new = np.percentile(rel_err(a.acc, ref_a), 99), np.percentile(rel_err(b.acc, ref_a), 99)
        assert e_ref < 1.5 * e_new, (theta, e_ref, e_new)
        assert a.interactions.mean() < 1.25 * b.interactions.mean()


@pytest.mark.parametrize("name", sorted(SETS))
@pytest.mark.parametrize("mode", ["gather", "symmetric"])
def test_combined_walk_gives_the_walk_and_the_search(name, mode):
    """Sec. 3.4's one walk (gravity.walk = "combined"): the gravity of the same walk is
    accelerations()' bit for bit, and its neighbour lists are gpmtree.tree.neighbours' entry
    for entry (rows in a given order), here for a store that holds the sources permuted and
    without some (a rank's halo: those out of every target's reach), variable radii."""
    pos, m, eps, tree = setup(name, n=4000)
    n, nq = pos.shape[1], 2500
    rng = np.random.default_rng(7)
    spacing = np.ptp(pos, axis=1).prod() ** (1 / 3) / n ** (1 / 3)
    rad = np.ascontiguousarray(3.0 * spacing * rng.uniform(0.5, 1.5, n))
    mp = G.multipoles(tree, m, eps)
    ref = G.accelerations(tree, mp, nq, theta=0.6)
    # the store: the first nq sources (the targets) in place, the others shuffled after them,
    # and the sources no target can reach left out
    full = T.build_tree(pos, rad)
    o_all, i_all = T.neighbours(full, pos, rad, nq, mode=mode)
    reach = np.zeros(n, dtype=bool)
    reach[i_all] = True
    reach[:nq] = True
    others = np.flatnonzero(reach[nq:]) + nq
    held = np.concatenate([np.arange(nq), rng.permutation(others)])
    store = np.full(n, -1, dtype=np.int32)
    store[held] = np.arange(held.size, dtype=np.int32)
    rank = rng.permutation(held.size).astype(np.int32)       # the store's row order
    res, off, idx = G.accelerations_and_lists(tree, mp, nq, rad, mode, store, rank, theta=0.6,
                                              capacity=10)   # too short: the call is repeated
    for a in ("acc", "pot", "npn", "npp"):
        assert np.array_equal(getattr(res, a), getattr(ref, a)), a
    # the search over the store itself, rows in the same order
    spos = np.asfortranarray(pos[:, held])
    o2, i2 = T.neighbours(T.build_tree(spos, rad[held]), spos, np.ascontiguousarray(rad[held]), nq, mode=mode,
                          row_order=rank)
    assert np.array_equal(off, o2) and np.array_equal(idx, i2)
    assert off[-1] > 20 * nq                                   # real lists (measured: ~30-60 per row)
    # a neighbour outside the store is an error, not a silent omission
    store[others[0]] = -1
    with pytest.raises(RuntimeError, match="not in the store"):
        G.accelerations_and_lists(tree, mp, nq, rad, mode, store, rank, theta=0.6)
