"""Two-dimensional periodic ideal-MHD finite-volume solver (the Orszag-Tang grid reference).

The 2-D extension of gpmtree.analysis.mhd_riemann, with the same reconstruction and fluxes:

* cell-centred conserved U = (rho, rho v_x, rho v_y, rho v_z, B_x, B_y, B_z, E, psi) on a
  periodic nx x ny grid of a box [0, Lx) x [0, Ly), Heaviside-Lorentz field B inside
  (magnetic pressure B^2/2), E = P/(gamma - 1) + rho v^2/2 + B^2/2; every public function takes
  and returns the paper's Gaussian b = sqrt(4 pi) B (keys "bx", "by", "bz");
* unsplit MUSCL-Hancock (Toro 2009, sec. 14.4 and 16.7): primitive slopes along x and along y
  limited by van Leer's harmonic limiter, the four face states of a cell advanced half a step
  by the cell's own x- and y-flux differences, one Riemann problem per face;
* fluxes by mhd_riemann.hlld_flux (Miyoshi & Kusano 2005, J. Comput. Phys. 208, 315) in x and
  in y, the y problem solved in the rotated frame (normal, t1, t2) = (y, x, z) (a reflection
  about the diagonal, a symmetry of the MHD equations), with the face's own normal field;
* divergence control by GLM cleaning (Dedner et al. 2002, J. Comput. Phys. 175, 645, their
  "GLM" mixed hyperbolic-parabolic system without the non-conservative source terms): the
  linear (B_n, psi) subsystem d_t B_n + d_n psi = 0, d_t psi + c_h^2 d_n B_n = 0 solved
  exactly at each face (their eq. 42: B_m = (B_L + B_R)/2 - (psi_R - psi_L)/(2 c_h),
  psi_m = (psi_L + psi_R)/2 - c_h (B_R - B_L)/2), the HLLD problem then solved with B_n = B_m
  (the face states keep their pressure: E += (B_m^2 - B_n^2)/2), and the parabolic damping
  psi <- psi exp(-alpha c_h dt/h) applied after each step (operator split as in Mignone &
  Tzeferacos 2010, J. Comput. Phys. 229, 2117, eq. 27; alpha = 0.4, h = min(dx, dy));
  c_h = the step's fastest signal speed max(|v_n| + c_f,n) over cells and both directions;
* time step dt = cfl h / (2 c_h) (so c_h dt (1/dx + 1/dy) = cfl for dx = dy).

Conservation.  Mass, the three momenta, B_x, B_y and E change only by flux differences, so on
the periodic grid their totals are conserved to round-off.  psi carries an energy psi^2/2 that
is not part of E (the GLM system without sources does not conserve E + psi^2/2; Dedner et al.
sec. 4): `totals` reports it separately.

Divergence.  `divergence` measures the centred-difference div B of the cell-centred field, in
|div B| h/|B| (max and mean), the figure the particle code reports.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gpmtree.analysis import mhd_riemann as mr

SQRT_4PI = mr.SQRT_4PI
RHO, MX, MY, MZ, BX, BY, BZ, EN, PSI = range(9)  # conserved U
VX, VY, VZ, P = MX, MY, MZ, EN  # primitive W = (rho, vx, vy, vz, B..., P, psi): same slots
NVAR = 9
# 1-D frame (rho, v_n, v_t1, v_t2, P, B_t1, B_t2) of mhd_riemann, and the normal field, per
# direction: x sweep (n, t1, t2) = (x, y, z), y sweep (y, x, z).
_W7 = ((RHO, VX, VY, VZ, P, BY, BZ), (RHO, VY, VX, VZ, P, BX, BZ))
_U7 = ((RHO, MX, MY, MZ, BY, BZ, EN), (RHO, MY, MX, MZ, BX, BZ, EN))
_BN = (BX, BY)
GLM_ALPHA = 0.4


def cons_to_prim(u: np.ndarray, gamma: float) -> np.ndarray:
    """W = (rho, vx, vy, vz, Bx, By, Bz, P, psi) in the slots of U (the arithmetic of
    mhd_riemann.cons_to_prim, so that 1-D problems agree bit for bit)."""
    w = np.empty_like(u)
    rho = u[RHO]
    vx, vy, vz = u[MX] / rho, u[MY] / rho, u[MZ] / rho
    bx, by, bz = u[BX], u[BY], u[BZ]
    w[RHO], w[VX], w[VY], w[VZ] = rho, vx, vy, vz
    w[BX], w[BY], w[BZ], w[PSI] = bx, by, bz, u[PSI]
    w[P] = (gamma - 1.0) * (
        u[EN] - 0.5 * rho * (vx * vx + vy * vy + vz * vz) - 0.5 * (bx * bx + by * by + bz * bz)
    )
    return w


def prim_to_cons(w: np.ndarray, gamma: float) -> np.ndarray:
    u = np.empty_like(w)
    rho, vx, vy, vz = w[RHO], w[VX], w[VY], w[VZ]
    bx, by, bz = w[BX], w[BY], w[BZ]
    u[RHO], u[MX], u[MY], u[MZ] = rho, rho * vx, rho * vy, rho * vz
    u[BX], u[BY], u[BZ], u[PSI] = bx, by, bz, w[PSI]
    u[EN] = (
        w[P] / (gamma - 1.0)
        + 0.5 * rho * (vx * vx + vy * vy + vz * vz)
        + 0.5 * (bx * bx + by * by + bz * bz)
    )
    return u


def _flux(w: np.ndarray, u: np.ndarray, d: int, ch: float) -> np.ndarray:
    """Physical flux along direction d (0: x, 1: y) of the GLM-MHD system, slots of U."""
    f = np.empty_like(u)
    f7 = mr._flux(w[list(_W7[d])], u[list(_U7[d])], w[_BN[d]])
    f[list(_U7[d])] = f7
    f[_BN[d]] = w[PSI]
    f[PSI] = ch * ch * w[_BN[d]]
    return f


def fast_speed(w: np.ndarray, d: int, gamma: float) -> np.ndarray:
    """Fast magnetosonic speed along direction d (HL units)."""
    return mr.fast_speed(w[list(_W7[d])], w[_BN[d]], gamma)


def _slope(w: np.ndarray, axis: int) -> np.ndarray:
    """Van Leer's harmonic limiter of the one-sided differences along `axis` (periodic)."""
    dm = w - np.roll(w, 1, axis=axis)
    dp = np.roll(w, -1, axis=axis) - w
    prod = dm * dp
    return np.where(prod > 0.0, 2.0 * prod / np.where(prod > 0.0, dm + dp, 1.0), 0.0)


def _face_flux(ul: np.ndarray, ur: np.ndarray, d: int, ch: float, gamma: float) -> np.ndarray:
    """GLM + HLLD flux between conserved face states ul (left) and ur (right) along d."""
    wl, wr = cons_to_prim(ul, gamma), cons_to_prim(ur, gamma)
    bn = _BN[d]
    bl, br, pl, pr = wl[bn], wr[bn], wl[PSI], wr[PSI]
    bm = 0.5 * (bl + br) - 0.5 * (pr - pl) / ch  # Dedner et al. 2002, eq. 42
    psim = 0.5 * (pl + pr) - 0.5 * ch * (br - bl)
    i7 = list(_U7[d])
    ul7, ur7 = ul[i7], ur[i7]
    # the face states with B_n = B_m, pressure kept (exactly the same states when B_m = B_n)
    ul7[6] = ul7[6] + 0.5 * (bm * bm - bl * bl)
    ur7[6] = ur7[6] + 0.5 * (bm * bm - br * br)
    f = np.empty_like(ul)
    f[i7] = mr.hlld_flux(wl[list(_W7[d])], wr[list(_W7[d])], bm, gamma, ul7, ur7)
    f[bn] = psim
    f[PSI] = ch * ch * bm
    return f


@dataclass
class Grid2D:
    """Periodic grid of nx x ny cells on [0, lx) x [0, ly); `u` (9, nx, ny), HL units."""

    u: np.ndarray
    gamma: float
    lx: float = 1.0
    ly: float = 1.0
    t: float = 0.0
    steps: int = 0
    alpha: float = GLM_ALPHA

    @property
    def shape(self) -> tuple[int, int]:
        return self.u.shape[1], self.u.shape[2]

    @property
    def dx(self) -> float:
        return self.lx / self.u.shape[1]

    @property
    def dy(self) -> float:
        return self.ly / self.u.shape[2]

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinates x, y (nx, ny) each."""
        x = (np.arange(self.shape[0]) + 0.5) * self.dx
        y = (np.arange(self.shape[1]) + 0.5) * self.dy
        return np.meshgrid(x, y, indexing="ij")

    def prim(self) -> np.ndarray:
        return cons_to_prim(self.u, self.gamma)


def signal_speed(g: Grid2D) -> float:
    """max over cells and both directions of |v_n| + c_f,n (HL units): c_h of the step."""
    w = g.prim()
    return float(
        max(np.max(np.abs(w[VX]) + fast_speed(w, 0, g.gamma)),
            np.max(np.abs(w[VY]) + fast_speed(w, 1, g.gamma)))
    )


def step(g: Grid2D, dt: float, ch: float) -> None:
    """One unsplit MUSCL-Hancock step of length dt with GLM speed ch, then psi's damping."""
    gam = g.gamma
    w = cons_to_prim(g.u, gam)
    dwx, dwy = _slope(w, 1), _slope(w, 2)
    wxm, wxp, wym, wyp = w - 0.5 * dwx, w + 0.5 * dwx, w - 0.5 * dwy, w + 0.5 * dwy
    uxm, uxp = prim_to_cons(wxm, gam), prim_to_cons(wxp, gam)
    uym, uyp = prim_to_cons(wym, gam), prim_to_cons(wyp, gam)
    dfx = _flux(wxp, uxp, 0, ch) - _flux(wxm, uxm, 0, ch)
    dfy = _flux(wyp, uyp, 1, ch) - _flux(wym, uym, 1, ch)
    du = 0.5 * dt / g.dx * dfx + 0.5 * dt / g.dy * dfy
    for a in (uxm, uxp, uym, uyp):
        a -= du
    # face i+1/2 along x: left state uxp of cell i, right state uxm of cell i+1
    fx = _face_flux(uxp, np.roll(uxm, -1, axis=1), 0, ch, gam)
    fy = _face_flux(uyp, np.roll(uym, -1, axis=2), 1, ch, gam)
    g.u = g.u - (
        dt / g.dx * (fx - np.roll(fx, 1, axis=1)) + dt / g.dy * (fy - np.roll(fy, 1, axis=2))
    )
    if g.alpha > 0.0:
        g.u[PSI] *= np.exp(-g.alpha * ch * dt / min(g.dx, g.dy))
    g.t += dt
    g.steps += 1


def run(
    g: Grid2D,
    t_end: float,
    cfl: float = 0.8,
    times: Sequence[float] = (),
    record: Callable[[Grid2D], None] | None = None,
) -> Grid2D:
    """Advance g to t_end with dt = cfl h/(2 c_h), landing on each of `times` exactly and
    calling record(g) there (and at the start if 0 is among them)."""
    stops = sorted({float(t) for t in times if g.t <= t <= t_end} | {float(t_end)})
    h = min(g.dx, g.dy)
    for ts in stops:
        while g.t < ts * (1.0 - 1.0e-14):
            ch = signal_speed(g)
            dt = min(cfl * h / (2.0 * ch), ts - g.t)
            step(g, dt, ch)
            if not np.all(np.isfinite(g.u)):
                raise RuntimeError(f"2-D MHD solver: non-finite state at t = {g.t}")
        if record is not None and ts in times:
            record(g)
    return g


def from_primitive(
    rho: np.ndarray,
    vel: np.ndarray,
    b_gauss: np.ndarray,
    pres: np.ndarray,
    gamma: float,
    lx: float = 1.0,
    ly: float = 1.0,
) -> Grid2D:
    """A grid from cell-centre primitives: rho, P (nx, ny), vel (3, nx, ny), b (3, nx, ny)
    in Gaussian units; psi = 0."""
    rho = np.asarray(rho, dtype=float)
    w = np.zeros((NVAR, *rho.shape))
    w[RHO], w[P] = rho, pres
    w[VX], w[VY], w[VZ] = vel
    w[BX], w[BY], w[BZ] = np.asarray(b_gauss, dtype=float) / SQRT_4PI
    return Grid2D(prim_to_cons(w, gamma), float(gamma), float(lx), float(ly))


def fields(g: Grid2D) -> dict[str, np.ndarray]:
    """Cell-centre primitives, field in Gaussian units: rho, vx, vy, vz, P, bx, by, bz, psi."""
    w = g.prim()
    out = {k: w[i] for k, i in (("rho", RHO), ("vx", VX), ("vy", VY), ("vz", VZ), ("P", P))}
    out.update({k: w[i] * SQRT_4PI for k, i in (("bx", BX), ("by", BY), ("bz", BZ))})
    out["psi"] = w[PSI]
    return out


def totals(g: Grid2D) -> dict[str, float]:
    """Volume integrals: mass, momenta, B_x, B_y (HL), total energy E (without psi), the
    kinetic, magnetic (B^2/2 = b^2/8pi) and thermal parts, and psi's energy psi^2/2."""
    u, w = g.u, g.prim()
    dv = g.dx * g.dy
    s = {k: float(np.sum(u[i]) * dv) for k, i in
         (("mass", RHO), ("momentum_x", MX), ("momentum_y", MY), ("momentum_z", MZ),
          ("Bx", BX), ("By", BY), ("energy", EN))}
    s["kinetic"] = float(np.sum(0.5 * w[RHO] * (w[VX] ** 2 + w[VY] ** 2 + w[VZ] ** 2)) * dv)
    s["magnetic"] = float(np.sum(0.5 * (w[BX] ** 2 + w[BY] ** 2 + w[BZ] ** 2)) * dv)
    s["thermal"] = float(np.sum(w[P]) / (g.gamma - 1.0) * dv)
    s["psi_energy"] = float(np.sum(0.5 * w[PSI] ** 2) * dv)
    return s


def divergence(g: Grid2D) -> dict[str, float]:
    """Centred-difference |div B| h/|B| of the cell-centred field: max and mean over cells, and
    "divb_l1" = sum |div B| h / sum |B| (not dominated by the cells near field nulls)."""
    bx, by = g.u[BX], g.u[BY]
    div = (np.roll(bx, -1, 0) - np.roll(bx, 1, 0)) / (2.0 * g.dx) + (
        np.roll(by, -1, 1) - np.roll(by, 1, 1)
    ) / (2.0 * g.dy)
    bmag = np.sqrt(bx * bx + by * by + g.u[BZ] ** 2)
    r = np.abs(div) * min(g.dx, g.dy) / np.maximum(bmag, 1.0e-300)
    return {"divb_max": float(np.max(r)), "divb_mean": float(np.mean(r)),
            "divb_l1": float(np.sum(np.abs(div)) * min(g.dx, g.dy) / np.sum(bmag))}


def orszag_tang(n: int) -> Grid2D:
    """The Orszag-Tang vortex (gpmtree.analysis.orszag_tang) on an n x n grid of the unit box."""
    from gpmtree.analysis import orszag_tang as ot

    g = Grid2D(np.zeros((NVAR, n, n)), ot.GAMMA)
    x, y = g.centres()
    s = ot.initial_state(np.array([x.ravel(), y.ravel()]))
    vel = np.zeros((3, n * n))
    vel[:2] = s["vel"]
    return from_primitive(
        s["rho"].reshape(n, n), vel.reshape(3, n, n), s["b"].reshape(3, n, n),
        s["P"].reshape(n, n), ot.GAMMA,
    )
