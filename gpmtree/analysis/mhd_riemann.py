"""One-dimensional ideal-MHD finite-volume solver and the Brio-Wu shock-tube reference.

No exact Riemann solver is simple for Brio & Wu (1988, J. Comput. Phys. 75, 400): the
coplanar problem has a compound slow wave (a slow shock with an attached slow rarefaction).
So the reference is a converged grid solution of the project's own compact solver:

* conserved U = (rho, rho v_x, rho v_y, rho v_z, b_y, b_z, E), b_x constant, with the
  Heaviside-Lorentz field B of the solver's internal units (magnetic pressure B^2/2),
  E = P/(gamma - 1) + rho v^2/2 + B^2/2;
* fluxes by HLLD (Miyoshi & Kusano 2005, J. Comput. Phys. 208, 315, eqs. 38-67; their
  degenerate case rho (S - u)(S - S_M) = B_x^2 handled as there, by keeping the tangential
  velocity and field);
* second order by MUSCL-Hancock (Toro 2009, sec. 14.4): primitive slopes limited by van Leer's
  harmonic limiter, face states advanced half a step by the cell's own flux difference;
* time step dt = cfl dx / max(|v_x| + c_f), boundaries outflow (zero gradient) or periodic.

Units.  The paper's Gaussian field is b = sqrt(4 pi) B (magnetic pressure b^2/8pi = B^2/2,
v_A = b/sqrt(4 pi rho) = B/sqrt(rho)); everything else is the same in both.  Every public
function here takes and returns Gaussian b (keys "bx", "by", "bz"); the HL field is internal.
Brio-Wu in the usual HL units: gamma = 2, (rho, P, B_y) = (1, 1, 1) left, (0.125, 0.1, -1)
right, B_x = 0.75, v = 0, interface at x = 0.5 of [0, 1], t = 0.1; in Gaussian units
b_x = 0.75 sqrt(4 pi) = 2.6587, b_y = +-sqrt(4 pi) = +-3.5449.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from gpmtree.analysis.stored import stored_arrays

SQRT_4PI = float(np.sqrt(4.0 * np.pi))
# Brio & Wu (1988) in HL units: (rho, v_x, v_y, v_z, P, B_y, B_z), B_x, gamma, x0, t.
BRIO_WU_LEFT = (1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0)
BRIO_WU_RIGHT = (0.125, 0.0, 0.0, 0.0, 0.1, -1.0, 0.0)
BRIO_WU_BX = 0.75
BRIO_WU_GAMMA = 2.0
BRIO_WU_X0 = 0.5
BRIO_WU_T = 0.1
DATA_FILE = "brio_wu_reference.npz"

# primitive W = (rho, vx, vy, vz, P, By, Bz); conserved U = (rho, mx, my, mz, By, Bz, E)
_RHO, _VX, _VY, _VZ, _P, _BY, _BZ = range(7)


def prim_to_cons(w: np.ndarray, bx: float, gamma: float) -> np.ndarray:
    rho, vx, vy, vz, p, by, bz = w
    e = (
        p / (gamma - 1.0)
        + 0.5 * rho * (vx * vx + vy * vy + vz * vz)
        + 0.5 * (bx * bx + by * by + bz * bz)
    )
    return np.array([rho, rho * vx, rho * vy, rho * vz, by, bz, e])


def cons_to_prim(u: np.ndarray, bx: float, gamma: float) -> np.ndarray:
    rho, mx, my, mz, by, bz, e = u
    vx, vy, vz = mx / rho, my / rho, mz / rho
    p = (gamma - 1.0) * (
        e - 0.5 * rho * (vx * vx + vy * vy + vz * vz) - 0.5 * (bx * bx + by * by + bz * bz)
    )
    return np.array([rho, vx, vy, vz, p, by, bz])


def _flux(w: np.ndarray, u: np.ndarray, bx: float) -> np.ndarray:
    _, vx, vy, vz, p, by, bz = w
    pt = p + 0.5 * (bx * bx + by * by + bz * bz)
    vb = vx * bx + vy * by + vz * bz
    return np.array(
        [
            u[1],
            u[1] * vx + pt - bx * bx,
            u[2] * vx - bx * by,
            u[3] * vx - bx * bz,
            by * vx - bx * vy,
            bz * vx - bx * vz,
            (u[6] + pt) * vx - bx * vb,
        ]
    )


def fast_speed(w: np.ndarray, bx: float, gamma: float) -> np.ndarray:
    """Fast magnetosonic speed along x (HL units, a^2 = gamma P/rho):
    c_f^2 = [a^2 + B^2/rho + sqrt((a^2 + B^2/rho)^2 - 4 a^2 B_x^2/rho)]/2."""
    rho, p, by, bz = w[_RHO], w[_P], w[_BY], w[_BZ]
    a2 = gamma * p / rho
    b2 = (bx * bx + by * by + bz * bz) / rho
    return np.sqrt(
        0.5 * (a2 + b2 + np.sqrt(np.maximum((a2 + b2) ** 2 - 4.0 * a2 * bx * bx / rho, 0.0)))
    )


def slow_speed(w: np.ndarray, bx: float, gamma: float) -> np.ndarray:
    """Slow magnetosonic speed along x: c_s^2 = a^2 B_x^2 / (rho c_f^2), from
    c_f^2 c_s^2 = a^2 B_x^2/rho (no cancellation)."""
    cf = fast_speed(w, bx, gamma)
    return np.sqrt(gamma * w[_P] / w[_RHO] * bx * bx / w[_RHO]) / cf


def hlld_flux(
    wl: np.ndarray,
    wr: np.ndarray,
    bx: float,
    gamma: float,
    ul: np.ndarray | None = None,
    ur: np.ndarray | None = None,
) -> np.ndarray:
    """HLLD flux (Miyoshi & Kusano 2005) between primitive states wl, wr (7, n) with normal field
    B_x: a scalar (the 1-D solver's constant B_x) or an array of the faces' shape (the 2-D
    solver's per-face field, gpmtree.analysis.mhd_grid2d); same arithmetic for both.

    ul, ur: the same states in conserved form, if the caller has them."""
    ul = prim_to_cons(wl, bx, gamma) if ul is None else ul
    ur = prim_to_cons(wr, bx, gamma) if ur is None else ur
    fl, fr = _flux(wl, ul, bx), _flux(wr, ur, bx)
    cfl, cfr = fast_speed(wl, bx, gamma), fast_speed(wr, bx, gamma)
    cmax = np.maximum(cfl, cfr)
    sl = np.minimum(wl[_VX], wr[_VX]) - cmax  # MK eq. 67
    sr = np.maximum(wl[_VX], wr[_VX]) + cmax
    b2l = bx * bx + wl[_BY] ** 2 + wl[_BZ] ** 2
    b2r = bx * bx + wr[_BY] ** 2 + wr[_BZ] ** 2
    ptl, ptr = wl[_P] + 0.5 * b2l, wr[_P] + 0.5 * b2r
    dl = (sl - wl[_VX]) * wl[_RHO]
    dr = (sr - wr[_VX]) * wr[_RHO]
    sm = (dr * wr[_VX] - dl * wl[_VX] - ptr + ptl) / (dr - dl)  # eq. 38
    pts = (dr * ptl - dl * ptr + dl * dr * (wr[_VX] - wl[_VX])) / (dr - dl)  # eq. 41

    def star(w, u, s, d):
        rho_s = d / (s - sm)  # eq. 43
        den = d * (s - sm) - bx * bx
        tiny = np.abs(den) < 1.0e-12 * np.maximum(bx * bx, 1.0e-300) + 1.0e-300
        den_safe = np.where(tiny, 1.0, den)
        fv = np.where(tiny, 0.0, bx * (sm - w[_VX]) / den_safe)  # eqs. 44, 46
        fb = np.where(tiny, 1.0, (d * (s - w[_VX]) - bx * bx) / den_safe)  # eqs. 45, 47
        vy, vz = w[_VY] - w[_BY] * fv, w[_VZ] - w[_BZ] * fv
        by, bz = w[_BY] * fb, w[_BZ] * fb
        vb = w[_VX] * bx + w[_VY] * w[_BY] + w[_VZ] * w[_BZ]
        vbs = sm * bx + vy * by + vz * bz
        pt = w[_P] + 0.5 * (bx * bx + w[_BY] ** 2 + w[_BZ] ** 2)
        e = ((s - w[_VX]) * u[6] - pt * w[_VX] + pts * sm + bx * (vb - vbs)) / (s - sm)  # eq. 48
        return rho_s, vy, vz, by, bz, e

    rl, vyl, vzl, byl, bzl, el = star(wl, ul, sl, dl)
    rr, vyr, vzr, byr, bzr, er = star(wr, ur, sr, dr)
    sql, sqr = np.sqrt(rl), np.sqrt(rr)
    sgn = np.sign(bx)
    sls = sm - np.abs(bx) / sql  # eq. 51
    srs = sm + np.abs(bx) / sqr
    inv = 1.0 / (sql + sqr)
    vyss = (sql * vyl + sqr * vyr + (byr - byl) * sgn) * inv  # eqs. 59-62
    vzss = (sql * vzl + sqr * vzr + (bzr - bzl) * sgn) * inv
    byss = (sql * byr + sqr * byl + sql * sqr * (vyr - vyl) * sgn) * inv
    bzss = (sql * bzr + sqr * bzl + sql * sqr * (vzr - vzl) * sgn) * inv
    vbss = sm * bx + vyss * byss + vzss * bzss
    ell = el - sql * (sm * bx + vyl * byl + vzl * bzl - vbss) * sgn  # eq. 63
    err = er + sqr * (sm * bx + vyr * byr + vzr * bzr - vbss) * sgn

    def cons(rho, vy, vz, by, bz, e):
        return np.array([rho, rho * sm, rho * vy, rho * vz, by, bz, e])

    usl, usr = cons(rl, vyl, vzl, byl, bzl, el), cons(rr, vyr, vzr, byr, bzr, er)
    ussl, ussr = cons(rl, vyss, vzss, byss, bzss, ell), cons(rr, vyss, vzss, byss, bzss, err)
    fsl = fl + sl * (usl - ul)  # eq. 64
    fsr = fr + sr * (usr - ur)
    fssl = fsl + sls * (ussl - usl)  # eq. 65
    fssr = fsr + srs * (ussr - usr)
    return np.where(
        sl > 0.0,
        fl,
        np.where(
            sls >= 0.0,
            fsl,
            np.where(sm >= 0.0, fssl, np.where(srs >= 0.0, fssr, np.where(sr >= 0.0, fsr, fr))),
        ),
    )


def _limited_slope(w: np.ndarray) -> np.ndarray:
    """Van Leer's harmonic limiter of the one-sided differences (interior cells 1..n-2)."""
    dm = w[:, 1:-1] - w[:, :-2]
    dp = w[:, 2:] - w[:, 1:-1]
    prod = dm * dp
    return np.where(prod > 0.0, 2.0 * prod / np.where(prod > 0.0, dm + dp, 1.0), 0.0)


@dataclass
class Grid:
    """Cell-centred grid on [x_lo, x_hi] with n cells; `u` the conserved state (7, n), HL units."""

    x_lo: float
    x_hi: float
    u: np.ndarray
    bx: float
    gamma: float
    periodic: bool = False
    t: float = 0.0
    steps: int = 0

    @property
    def n(self) -> int:
        return self.u.shape[1]

    @property
    def dx(self) -> float:
        return (self.x_hi - self.x_lo) / self.n

    @property
    def x(self) -> np.ndarray:
        return self.x_lo + (np.arange(self.n) + 0.5) * self.dx

    def prim(self) -> np.ndarray:
        return cons_to_prim(self.u, self.bx, self.gamma)


def _pad(u: np.ndarray, periodic: bool, ng: int = 2) -> np.ndarray:
    if periodic:
        return np.concatenate([u[:, -ng:], u, u[:, :ng]], axis=1)
    return np.concatenate(
        [np.repeat(u[:, :1], ng, axis=1), u, np.repeat(u[:, -1:], ng, axis=1)], axis=1
    )


def step(g: Grid, dt: float) -> None:
    """One MUSCL-Hancock step of length dt (two ghost cells each side)."""
    bx, gam = g.bx, g.gamma
    up = _pad(g.u, g.periodic)
    w = cons_to_prim(up, bx, gam)
    dw = _limited_slope(w)  # cells 1..n+2 of the padded array
    wc = w[:, 1:-1]
    wm, wp = wc - 0.5 * dw, wc + 0.5 * dw  # face values at the left and right faces
    um, upl = prim_to_cons(wm, bx, gam), prim_to_cons(wp, bx, gam)
    dfl = _flux(wp, upl, bx) - _flux(wm, um, bx)
    half = 0.5 * dt / g.dx
    um -= half * dfl
    upl -= half * dfl
    wm, wp = cons_to_prim(um, bx, gam), cons_to_prim(upl, bx, gam)
    # face i+1/2 between padded cells: left state wp[:, j], right state wm[:, j+1]
    f = hlld_flux(
        wp[:, :-1], wm[:, 1:], bx, gam, upl[:, :-1], um[:, 1:]
    )  # n+1 faces of the real cells
    g.u = g.u - dt / g.dx * (f[:, 1:] - f[:, :-1])
    g.t += dt
    g.steps += 1


def run(g: Grid, t_end: float, cfl: float = 0.8) -> Grid:
    """Advance g to t_end with dt = cfl dx / max(|v_x| + c_f)."""
    while g.t < t_end * (1.0 - 1.0e-14):
        w = g.prim()
        smax = float(np.max(np.abs(w[_VX]) + fast_speed(w, g.bx, g.gamma)))
        dt = min(cfl * g.dx / smax, t_end - g.t)
        step(g, dt)
        if not np.all(np.isfinite(g.u)):
            raise RuntimeError(f"1-D MHD solver: non-finite state at t = {g.t}")
    return g


def shock_tube(
    n: int,
    left=BRIO_WU_LEFT,
    right=BRIO_WU_RIGHT,
    bx: float = BRIO_WU_BX,
    gamma: float = BRIO_WU_GAMMA,
    x_lo: float = 0.0,
    x_hi: float = 1.0,
    x0: float = BRIO_WU_X0,
) -> Grid:
    """A Riemann problem on n cells; states (rho, v_x, v_y, v_z, P, B_y, B_z) in HL units."""
    if n < 8:
        raise ValueError(f"need at least 8 cells, got {n}")
    g = Grid(x_lo, x_hi, np.zeros((7, n)), float(bx), float(gamma))
    w = np.where(
        g.x[None, :] < x0, np.asarray(left, float)[:, None], np.asarray(right, float)[:, None]
    )
    g.u = prim_to_cons(w, g.bx, g.gamma)
    return g


def profiles(g: Grid) -> dict[str, np.ndarray]:
    """x and the primitive profiles of a grid, field in Gaussian units."""
    w = g.prim()
    return {
        "x": g.x,
        "rho": w[_RHO],
        "vx": w[_VX],
        "vy": w[_VY],
        "vz": w[_VZ],
        "P": w[_P],
        "bx": np.full(g.n, g.bx * SQRT_4PI),
        "by": w[_BY] * SQRT_4PI,
        "bz": w[_BZ] * SQRT_4PI,
    }


# Brio-Wu's outermost waves at t = 0.1 are the fast rarefaction heads at x = 0.5 - 0.179 and
# 0.5 + 0.368 (c_f of the outer states, 1.792 and 3.684): a window [0.25, 0.95] with outflow
# boundaries holds the whole solution of [0, 1] at 70 % of the cost.
BRIO_WU_WINDOW = (0.25, 0.95)


def brio_wu_grid(
    n: int, cfl: float = 0.8, window: tuple[float, float] = (0.0, 1.0)
) -> dict[str, np.ndarray]:
    """Brio-Wu solved with n cells per unit length on `window` of [0, 1] to t = 0.1 (Gaussian b)."""
    lo, hi = window
    cells = round(n * (hi - lo))
    return profiles(run(shock_tube(cells, x_lo=lo, x_hi=lo + cells / n), BRIO_WU_T, cfl))


# ----------------------------------------------------------------------------------------------
# The stored reference (benchmarks/make_brio_wu_reference.py writes it).

STORED = ("rho", "P", "vx", "vy", "by")


def load_reference() -> dict[str, np.ndarray]:
    """The stored Brio-Wu profiles (read-only arrays, read once): "xi" = (x - 0.5)/0.1 of the
    grid run, rho, P, v_x, v_y, b_y (Gaussian), and "n" (the grid's cells per unit length)."""
    return dict(stored_arrays(DATA_FILE))


def brio_wu_initial(x: np.ndarray, x0: float = BRIO_WU_X0) -> dict[str, np.ndarray]:
    """Brio-Wu's initial state at positions x (left for x < x0), Gaussian b, gamma = 2:
    rho, P, vel (3, N) = 0, b (3, N) and the specific internal energy u = P/((gamma-1) rho)."""
    x = np.asarray(x, dtype=float)
    left = x < x0
    wl, wr = np.array(BRIO_WU_LEFT), np.array(BRIO_WU_RIGHT)
    w = np.where(left[None, :], wl[:, None], wr[:, None])
    b = np.array([np.full(x.shape, BRIO_WU_BX), w[_BY], w[_BZ]]) * SQRT_4PI
    return {
        "rho": w[_RHO],
        "P": w[_P],
        "vel": w[[_VX, _VY, _VZ]],
        "b": b,
        "u": w[_P] / ((BRIO_WU_GAMMA - 1.0) * w[_RHO]),
    }


def brio_wu(
    x: np.ndarray, t: float, x0: float = BRIO_WU_X0, ref: dict | None = None
) -> dict[str, np.ndarray]:
    """Reference Brio-Wu profiles at positions x and time t > 0, interface at x0.

    The solution is self-similar in xi = (x - x0)/t, so any box and time map onto the stored
    run by xi (valid while no wave has reached the scene's boundaries; the outermost waves move
    at xi = -1.89 and +3.75 for |xi| beyond 5 the outer states are returned).  Units as the
    stored run: gamma = 2, states of the module docstring, b in Gaussian units; b_x, v_z, b_z
    are constant (returned too).
    """
    if not t > 0.0:
        raise ValueError(f"brio_wu needs t > 0, got {t}")
    ref = ref or load_reference()
    xi = (np.asarray(x, dtype=float) - x0) / t
    out = {k: np.interp(xi, ref["xi"], ref[k]) for k in STORED}
    out["vz"] = np.zeros_like(xi)
    out["bz"] = np.zeros_like(xi)
    out["bx"] = np.full_like(xi, BRIO_WU_BX * SQRT_4PI)
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [i, j] (inclusive sample indices) of True in mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.nonzero(edges == 1)[0].tolist(), (np.nonzero(edges == -1)[0] - 1).tolist()))


def _zero_crossing(xi: np.ndarray, q: np.ndarray, near: int) -> float:
    """xi where q changes sign, the crossing nearest the sample `near`, linearly interpolated."""
    k = np.nonzero(np.sign(q[:-1]) * np.sign(q[1:]) < 0.0)[0]
    if k.size == 0:
        return float("nan")
    k = int(k[np.argmin(np.abs(k - near))])
    return float(xi[k] - q[k] * (xi[k + 1] - xi[k]) / (q[k + 1] - q[k]))


def brio_wu_structure(ref: dict | None = None, flat: float = 0.1, depart: float = 1.0e-3) -> dict:
    """Plateau values and wave positions (in xi = (x - 0.5)/t) extracted from the reference.

    Left to right: fast rarefaction (head, tail), plateau 1, compound slow wave (an intermediate
    shock followed by an attached slow rarefaction, whose tail ends it), plateau 2, contact,
    plateau 3, slow shock, plateau 4, fast rarefaction (tail, head).

    * the three discontinuities are the three largest local maxima of |d rho| between samples,
      in order compound shock, contact, slow shock; the contact's and slow shock's positions
      are where rho crosses the mean of the plateaus on either side, the compound shock's
      (an intermediate shock) where b_y changes sign;
    * a sample is flat where every field's |dq/dxi| is below `flat` times the field's range
      (the fast-rarefaction slopes are above 0.15 in those units, the grid solution's
      oscillations on the plateaus below 0.05); each plateau is the longest flat run between
      its two neighbouring waves, its values the run's medians, and the rarefaction tails the
      ends of those runs;
    * the fast-rarefaction heads are the first and last samples departing from the outer
      states by more than `depart` times the field's range.

    Those are "waves_measured".  "waves" holds the positions that follow from the plateaus:
    rarefaction heads and tails at the characteristic speeds v_x -+ c_f (fast) and v_x - c_s
    (slow, the compound wave's tail) of the adjacent states, the contact at v_x, the slow shock
    at the Rankine-Hugoniot speed of the mass flux, (rho3 v3 - rho4 v4)/(rho3 - rho4); the
    compound shock's is the measured one (it moves with the slow characteristic of its
    downstream state, which the grid does not resolve as a plateau).
    """
    ref = ref or load_reference()
    xi = ref["xi"]
    q = np.array([ref[k] for k in STORED])
    span = np.ptp(q, axis=1)[:, None]
    slope = np.abs(np.diff(q, axis=1)) / np.diff(xi)[None, :] / span
    flat_pt = np.zeros(xi.size, dtype=bool)
    flat_pt[1:-1] = np.all(np.maximum(slope[:, 1:], slope[:, :-1]) < flat, axis=0)
    drho = np.abs(np.diff(ref["rho"]))
    peaks = np.nonzero((drho[1:-1] >= drho[:-2]) & (drho[1:-1] > drho[2:]))[0] + 1
    jumps = np.sort(peaks[np.argsort(drho[peaks])[-3:]])
    if jumps.size != 3:
        raise RuntimeError("the Brio-Wu reference does not show three discontinuities")
    off_l = np.any(np.abs(q - q[:, :1]) > depart * span, axis=0)
    off_r = np.any(np.abs(q - q[:, -1:]) > depart * span, axis=0)
    head_l, head_r = int(np.argmax(off_l)), int(xi.size - 1 - np.argmax(off_r[::-1]))
    bounds = [head_l, *jumps.tolist(), head_r]

    plateaus, runs = [], []
    for a, b in pairwise(bounds):
        cand = [(i + a + 1, j + a + 1) for i, j in _runs(flat_pt[a + 1 : b])]
        if not cand:
            raise RuntimeError(f"no plateau between xi = {xi[a]:.3f} and {xi[b]:.3f}")
        r = max(cand, key=lambda ij: xi[ij[1]] - xi[ij[0]])
        runs.append(r)
        plateaus.append({k: float(np.median(ref[k][r[0] : r[1] + 1])) for k in STORED})

    def crossing(k: int, lo: float, hi: float) -> float:
        """xi where rho crosses (lo + hi)/2 near the jump between samples k and k + 1."""
        mid = 0.5 * (lo + hi)
        r = ref["rho"]
        j = k
        for j in range(max(k - 8, 0), min(k + 9, xi.size - 1)):
            if (r[j] - mid) * (r[j + 1] - mid) <= 0.0 and r[j] != r[j + 1]:
                break
        f = (mid - r[j]) / (r[j + 1] - r[j])
        return float(xi[j] + f * (xi[j + 1] - xi[j]))

    c1, c2, c3 = jumps.tolist()
    peak = float(np.max(ref["rho"][c1 : runs[1][0] + 1]))
    measured = {
        "fast_rarefaction_left_head": float(xi[head_l]),
        "fast_rarefaction_left_tail": float(xi[runs[0][0]]),
        "compound_shock": _zero_crossing(xi, ref["by"], c1),
        "compound_rarefaction_tail": float(xi[runs[1][0]]),
        "contact": crossing(c2, plateaus[1]["rho"], plateaus[2]["rho"]),
        "slow_shock": crossing(c3, plateaus[2]["rho"], plateaus[3]["rho"]),
        "fast_rarefaction_right_tail": float(xi[runs[3][1]]),
        "fast_rarefaction_right_head": float(xi[head_r]),
    }

    def w(pl):
        return np.array([pl["rho"], pl["vx"], pl["vy"], 0.0, pl["P"], pl["by"] / SQRT_4PI, 0.0])

    left = {k: float(ref[k][0]) for k in STORED}
    right = {k: float(ref[k][-1]) for k in STORED}
    wl, w1, w2, _, w4, wr = (w(s) for s in (left, *plateaus, right))
    g, bx = BRIO_WU_GAMMA, BRIO_WU_BX

    def cf(s):
        return float(fast_speed(s, bx, g))

    p3, p4 = plateaus[2], plateaus[3]
    waves = {
        "fast_rarefaction_left_head": wl[_VX] - cf(wl),
        "fast_rarefaction_left_tail": w1[_VX] - cf(w1),
        "compound_shock": measured["compound_shock"],
        "compound_rarefaction_tail": float(w2[_VX] - slow_speed(w2, bx, g)),
        "contact": 0.5 * (p3["vx"] + plateaus[1]["vx"]),
        "slow_shock": (p3["rho"] * p3["vx"] - p4["rho"] * p4["vx"]) / (p3["rho"] - p4["rho"]),
        "fast_rarefaction_right_tail": w4[_VX] + cf(w4),
        "fast_rarefaction_right_head": wr[_VX] + cf(wr),
    }
    return {
        "plateaus": plateaus,
        "waves": {k: float(v) for k, v in waves.items()},
        "waves_measured": measured,
        "compound_peak_rho": peak,
        "left": left,
        "right": right,
    }


# Plateau k lies between these waves of brio_wu_structure()["waves"].
PLATEAU_BOUNDS = (
    ("fast_rarefaction_left_tail", "compound_shock"),
    ("compound_rarefaction_tail", "contact"),
    ("contact", "slow_shock"),
    ("slow_shock", "fast_rarefaction_right_tail"),
)
# Discontinuities located in the particle data: (wave, field, plateaus on either side); the
# compound (intermediate) shock is where b_y changes sign.
JUMPS = (("compound_shock", "by", None), ("contact", "rho", (1, 2)), ("slow_shock", "rho", (2, 3)))


def compare_brio_wu(
    x: np.ndarray,
    t: float,
    fields: dict[str, np.ndarray],
    bin_width: float,
    x0: float = BRIO_WU_X0,
    red=None,
) -> dict:
    """Particle (or cell) data of a Brio-Wu run against the reference, at time t, interface x0.

    x: positions along the tube (N,); fields: any of rho, P, vx, vy, by (Gaussian) at x.
    Returns "L1" {field: mean |q - q_ref|}, "plateau_rel" {field: [4 relative errors]} (the
    mean over the particles in the central half of each plateau, against the reference's),
    and "jump_dx" {wave: x_measured - x_reference} for the compound shock, contact and slow
    shock: the measured position is where the x-binned mean (bins of `bin_width`) of rho
    crosses the mean of the two reference plateaus on either side (contact, slow shock), or
    where that of b_y changes sign (compound shock), the crossing nearest the reference
    position within 0.05 in xi of it (NaN when there is none, or the field is not given).
    `red`: reductions over ranks (.sum), None for serial.
    """
    if not t > 0.0:
        raise ValueError(f"compare_brio_wu needs t > 0, got {t}")
    x = np.asarray(x, dtype=float)
    s = brio_wu_structure()
    ref = brio_wu(x, t, x0)
    xi = (x - x0) / t
    names = [k for k in STORED if k in fields]
    sums = [np.sum(np.abs(np.asarray(fields[k], dtype=float) - ref[k])) for k in names]
    sums.append(float(x.size))
    plateau_sums = []
    for lo, hi in PLATEAU_BOUNDS:
        a, b = s["waves"][lo], s["waves"][hi]
        sel = (xi > a + 0.25 * (b - a)) & (xi < b - 0.25 * (b - a))
        plateau_sums += [np.sum(np.asarray(fields[k], dtype=float)[sel]) for k in names]
        plateau_sums.append(float(np.count_nonzero(sel)))
    tot = np.array(sums + plateau_sums)
    if red is not None:
        tot = np.asarray(red.sum(tot))
    nf = len(names)
    out: dict = {"L1": {k: float(tot[i] / tot[nf]) for i, k in enumerate(names)}}
    pl = tot[nf + 1 :].reshape(4, nf + 1)
    out["plateau_rel"] = {
        k: [float(pl[j, i] / pl[j, nf] / s["plateaus"][j][k] - 1.0) for j in range(4)]
        for i, k in enumerate(names)
    }
    out["jump_dx"] = {}
    for wave, field, sides in JUMPS:
        if field not in fields:
            out["jump_dx"][wave] = float("nan")
            continue
        xr = x0 + t * s["waves"][wave]
        lo, hi = xr - 0.05 * t, xr + 0.05 * t
        nb = max(int(np.ceil((hi - lo) / bin_width)), 2)
        idx = np.floor((x - lo) / (hi - lo) * nb).astype(int)
        ok = (idx >= 0) & (idx < nb)
        q = np.asarray(fields[field], dtype=float)[ok]
        acc = np.concatenate(
            [
                np.bincount(idx[ok], weights=q, minlength=nb),
                np.bincount(idx[ok], minlength=nb).astype(float),
            ]
        )
        if red is not None:
            acc = np.asarray(red.sum(acc))
        cnt = acc[nb:]
        keep = cnt > 0
        mean = acc[:nb][keep] / cnt[keep]
        xc = (lo + (np.arange(nb) + 0.5) * (hi - lo) / nb)[keep]
        mid = 0.0 if sides is None else 0.5 * sum(s["plateaus"][j][field] for j in sides)
        d = mean - mid
        k = np.nonzero(np.sign(d[:-1]) != np.sign(d[1:]))[0]
        if k.size == 0:
            out["jump_dx"][wave] = float("nan")
            continue
        k = k[np.argmin(np.abs(xc[k] - xr))]
        xm = xc[k] + (mid - mean[k]) / (mean[k + 1] - mean[k]) * (xc[k + 1] - xc[k])
        out["jump_dx"][wave] = float(xm - xr)
    return out
