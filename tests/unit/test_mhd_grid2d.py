"""Tests of the 2-D ideal-MHD grid solver (gpmtree.analysis.mhd_grid2d), the Orszag-Tang
reference's solver: 1-D problems agree with mhd_riemann bit for bit, conservation, the
Orszag-Tang rotation symmetry, second-order convergence on a circularly polarised Alfven wave."""

from __future__ import annotations

import numpy as np
import pytest

from gpmtree.analysis import mhd_grid2d as g2
from gpmtree.analysis import mhd_riemann as mr

# 1-D (rho, v_n, v_t1, v_t2, P, B_t1, B_t2) of mhd_riemann -> 2-D slots, x sweep and y sweep
# (the y frame (n, t1, t2) = (y, x, z): the fields reflected about the diagonal x = y)
_TO_X = (g2.RHO, g2.VX, g2.VY, g2.VZ, g2.P, g2.BY, g2.BZ)
_TO_Y = (g2.RHO, g2.VY, g2.VX, g2.VZ, g2.P, g2.BX, g2.BZ)


def test_hlld_flux_per_face_field_equals_scalar():
    """hlld_flux with B_x an array of the faces' shape gives the scalar's result exactly."""
    g = mr.shock_tube(64)
    w = g.prim()
    wl, wr = w[:, :-1], w[:, 1:]
    f_scalar = mr.hlld_flux(wl, wr, g.bx, g.gamma)
    f_array = mr.hlld_flux(wl, wr, np.full(wl.shape[1], g.bx), g.gamma)
    np.testing.assert_array_equal(f_array, f_scalar)
    # a negative B_x: the sign enters eqs. 59-63 (sgn) and the star speeds (|B_x|)
    f_neg = mr.hlld_flux(wl, wr, -g.bx, g.gamma)
    np.testing.assert_array_equal(mr.hlld_flux(wl, wr, np.full(wl.shape[1], -g.bx), g.gamma), f_neg)


def _brio_wu_2d(g1: mr.Grid, along: int) -> g2.Grid2D:
    """g1's state on an n x 4 (along x) or 4 x n (along y) periodic grid of the same spacing."""
    n = g1.n
    w1 = g1.prim()
    w = np.zeros((g2.NVAR, n, 4))
    for k, slot in enumerate(_TO_X if along == 0 else _TO_Y):
        w[slot] = w1[k][:, None]
    w[g2.BX if along == 0 else g2.BY] = g1.bx
    if along == 0:
        return g2.Grid2D(g2.prim_to_cons(w, g1.gamma), g1.gamma, 1.0, 4.0 / n)
    return g2.Grid2D(g2.prim_to_cons(w.transpose(0, 2, 1).copy(), g1.gamma), g1.gamma, 4.0 / n, 1.0)


@pytest.mark.parametrize("along", [0, 1])
def test_brio_wu_through_2d_solver_equals_1d(along):
    """Brio-Wu (periodic: two tubes back to back) along x on n x 4 cells, and along y on 4 x n
    with the fields reflected about the diagonal, step by step with mhd_riemann's time steps:
    the same slopes, face states and HLLD fluxes, so the same numbers bit for bit (the y slopes
    and y flux differences are exactly zero, B_n is uniform so GLM's face B_m = B_n and psi
    stays exactly 0; sums of two non-zero squares are order-independent)."""
    n = 64
    g1 = mr.shock_tube(n)
    g1.periodic = True
    g = _brio_wu_2d(g1, along)
    assert g.dx == g.dy == g1.dx
    for _ in range(40):
        w = g1.prim()
        dt = 0.8 * g1.dx / float(np.max(np.abs(w[mr._VX]) + mr.fast_speed(w, g1.bx, g1.gamma)))
        mr.step(g1, dt)
        g2.step(g, dt, ch=4.0)  # any c_h: the (B_n, psi) system is at rest
    u = g.u if along == 0 else g.u.transpose(0, 2, 1)
    ix = (g2.RHO, g2.MX, g2.MY, g2.MZ, g2.BY, g2.BZ, g2.EN) if along == 0 else (
        g2.RHO, g2.MY, g2.MX, g2.MZ, g2.BX, g2.BZ, g2.EN)
    np.testing.assert_array_equal(u[list(ix)], np.broadcast_to(g1.u[:, :, None], (7, n, 4)))
    assert np.all(g.u[g2.PSI] == 0.0)
    assert np.all(g.u[g2.BX if along == 0 else g2.BY] == g1.bx)
    # and it moved: the fast rarefactions have left their cells
    assert g1.steps == 40 and np.ptp(g1.u[0]) > 0.8


@pytest.fixture(scope="module")
def ot_run():
    g = g2.orszag_tang(32)
    t0 = g2.totals(g)
    g2.run(g, 0.1)
    return g, t0


def test_orszag_tang_conservation(ot_run):
    """Mass, momenta, B_x, B_y and E change only by flux differences: on the periodic grid
    their totals stay to round-off.  ~20 steps of sums of 1024 O(1) terms: drifts ~1e-16
    each step; 1e-14 of the scale (the mass, |E|) leaves margin."""
    g, t0 = ot_run
    t1 = g2.totals(g)
    assert g.steps >= 15
    scale = {"mass": t0["mass"], "energy": t0["energy"]}
    mom = t0["mass"] * 1.0  # |v| <= 1
    bsc = 1.0 / g2.SQRT_4PI  # |B| <= 1/sqrt(4 pi) initially
    for k, s in (("mass", scale["mass"]), ("energy", scale["energy"]), ("momentum_x", mom),
                 ("momentum_y", mom), ("momentum_z", mom), ("Bx", bsc), ("By", bsc)):
        assert abs(t1[k] - t0[k]) <= 1.0e-14 * s, (k, t1[k] - t0[k])
    # and energy moved between its parts (the run is not trivially at rest)
    assert t1["kinetic"] < 0.97 * t0["kinetic"]
    assert t1["thermal"] > t0["thermal"] + 0.01 * t0["kinetic"]
    # psi's energy, outside E, stays small against E (GLM damps it)
    assert 0.0 < t1["psi_energy"] < 1.0e-4 * t0["energy"]


def test_orszag_tang_rotation_symmetry(ot_run):
    """Rotation by pi about the box centre (cell i -> n-1-i, j -> n-1-j; scalars and psi even,
    vectors odd) is an exact symmetry of the discrete scheme up to the order of floating-point
    operations (the HLLD formulae are not written mirror-symmetrically), so after ~20 steps the
    departure is round-off: 1e-15 per step amplified by a smooth flow; 1e-12 of each field's
    largest value leaves margin (a broken symmetry, e.g. a one-sided slope, gives 1e-3)."""
    g, _ = ot_run
    f = g2.fields(g)
    for k, s in (("rho", 1), ("P", 1), ("psi", 1), ("vx", -1), ("vy", -1), ("bx", -1), ("by", -1)):
        q = f[k]
        assert np.max(np.abs(q - s * q[::-1, ::-1])) <= 1.0e-12 * np.max(np.abs(q)), k


def _alfven(n: int, t: float, amp: float = 0.1):
    """Circularly polarised Alfven wave (Toth 2000, J. Comput. Phys. 161, 605, sec. 6.1) along
    the diagonal of the unit box, k = 2 pi (1, 1) (wavelength 1/sqrt 2), HL units: rho = 1,
    P = 0.1, B_par = 1, B_perp = amp (sin phi, cos phi) in (e_perp, z), v = -B_perp/sqrt(rho);
    an exact nonlinear solution moving at v_A = 1 along k.  Returns the fields at time t on
    the n x n cell centres (Gaussian b)."""
    x = (np.arange(n) + 0.5) / n
    xx, yy = np.meshgrid(x, x, indexing="ij")
    phi = 2.0 * np.pi * (xx + yy - np.sqrt(2.0) * t)
    ep = np.array([-1.0, 1.0]) / np.sqrt(2.0)
    ek = np.array([1.0, 1.0]) / np.sqrt(2.0)
    bpar, bp, bz = 1.0, amp * np.sin(phi), amp * np.cos(phi)
    b = np.array([bpar * ek[0] + bp * ep[0], bpar * ek[1] + bp * ep[1], bz])
    vel = np.array([-bp * ep[0], -bp * ep[1], -bz])
    return np.ones((n, n)), vel, b * g2.SQRT_4PI, np.full((n, n), 0.1)


def _alfven_error(n: int, t_end: float) -> float:
    rho, vel, b, p = _alfven(n, 0.0)
    g = g2.from_primitive(rho, vel, b, p, 5.0 / 3.0)
    g2.run(g, t_end)
    f = g2.fields(g)
    _, vel1, b1, _ = _alfven(n, t_end)
    err = [np.mean(np.abs(f[k] - vel1[i])) for i, k in enumerate(("vx", "vy", "vz"))]
    err += [np.mean(np.abs(f[k] - b1[i])) / g2.SQRT_4PI for i, k in enumerate(("bx", "by", "bz"))]
    return float(np.mean(err))


def test_alfven_wave_second_order():
    """L1 error of v and B of the circularly polarised Alfven wave after 0.2 of its period on
    16^2, 32^2, 64^2: second order, the van Leer limiter clipping the extrema at the coarse
    end.  Measured orders 1.92 and 1.96, error 1.06e-4 on 64^2 (amplitude 0.1, t = 0.2/sqrt 2);
    an order below 1.8 on the finer pair is a first-order error somewhere (first order gives
    ~1); the 64^2 bound is the measured error with a factor 2 of margin."""
    t_end = 0.2 / np.sqrt(2.0)
    e = [_alfven_error(n, t_end) for n in (16, 32, 64)]
    orders = [np.log2(a / b) for a, b in zip(e[:-1], e[1:])]
    assert orders[1] > 1.8, (e, orders)
    assert orders[0] > 1.6, (e, orders)
    assert e[2] < 2.0e-4, e  # 0.2 % of the amplitude on 64^2


# ------------------------------------------------------------------ the stored OT reference


def test_stored_orszag_tang_reference():
    """The stored reference (benchmarks/orszag_tang_reference.py) starts from the exact t = 0
    energies (cell-centre sampling of the initial trigonometric fields integrates them exactly),
    keeps the total energy to round-off (~800 steps of flux differences: 1e-13 of E), keeps the
    mean density RHO0 (float32 map: 1e-6), and the interpolation returns the map at the cell
    centres (weights 0 or 1 up to round-off) and the comparison gives 0 there."""
    from gpmtree.analysis import orszag_tang as ot

    ref = ot.load_reference()
    e0 = ot.initial_energies()
    assert ref["t"][0] == 0.0 and ref["t"][-1] == pytest.approx(0.5, abs=1e-12)
    for k in ot.REFERENCE_ENERGIES:
        assert ref[k][0] == pytest.approx(e0[k], rel=1e-13), k
    assert np.max(np.abs(ref["energy"] - e0["total"])) <= 1.0e-13 * e0["total"]
    n = int(ref["n"])
    rho = np.asarray(ref["rho"], dtype=float)
    assert rho.shape == (n, n)
    assert np.mean(rho) == pytest.approx(ot.RHO0, rel=1e-6)
    x = (np.arange(n) + 0.5) / n
    xx, yy = np.meshgrid(x, x, indexing="ij")
    pos = np.array([xx.ravel(), yy.ravel()])
    np.testing.assert_allclose(ot.reference_density(pos, ref=ref), rho.ravel(), rtol=1e-12)
    # the box scales the map: the same points in a box of side 2
    np.testing.assert_allclose(ot.reference_density(2.0 * pos, box=2.0, ref=ref), rho.ravel(),
                               rtol=1e-12)
    c = ot.compare_density(pos, rho.ravel(), np.full(n * n, 1.0 / n**2), ref=ref)
    assert c["L1_particle"] < 1e-12 and c["L1_volume"] < 1e-12
    # midway between centres: the mean of the two neighbours (bilinear), periodic wrap at x = 0
    mid = np.array([[0.0], [x[3]]])
    expect = 0.5 * (rho[0, 3] + rho[-1, 3])
    assert ot.reference_density(mid, ref=ref)[0] == pytest.approx(expect, rel=1e-12)
    e = ot.reference_energies(ref["t"], ref=ref)
    for k in ot.REFERENCE_ENERGIES:
        np.testing.assert_array_equal(e[k], ref[k])
