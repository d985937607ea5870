"""Linear ideal-MHD eigenmodes (Maron & Howes 2003 sec. 4.2, figs. 7-9, appendix C) and their
measurement from particle data.

Units are the paper's Gaussian ones: magnetic pressure b^2/8pi, Lorentz force
(curl b) x b / (4 pi rho), Alfven speed v_A = |b0| / sqrt(4 pi rho0).

Geometry (the scene's): the wave vector k is along +x, the background field lies in the x-y
plane at the angle theta from k, b0 = |b0| (cos theta, sin theta, 0), the fluid is at rest with
density rho0 and pressure P0 = rho0 c_s^2 / gamma (c_s the adiabatic sound speed).

Derivation.  Linearise eqs. 6-9 (no viscosity) about that state, every perturbation a function
of x - u t only (u = omega/k, the phase speed).  With q = (drho, dv_x, dv_y, dv_z, db_x, db_y,
db_z, dP) the 1-D linear system is dq/dt + A dq/dx = 0 with

    d_t drho + rho0 d_x dv_x                                   = 0      (eq. 8)
    d_t dv_x + d_x dP / rho0 + d_x (b_y db_y + b_z db_z)/(4 pi rho0) = 0
    d_t dv_y - b_x d_x db_y / (4 pi rho0)                      = 0      (eq. 6: the Lorentz
    d_t dv_z - b_x d_x db_z / (4 pi rho0)                      = 0       force (curl db) x b0 / 4pi)
    d_t db_x                                                   = 0      (div b = 0)
    d_t db_y - b_x d_x dv_y + b_y d_x dv_x                     = 0      (eq. 7: (b.grad) v
    d_t db_z - b_x d_x dv_z + b_z d_x dv_x                     = 0       - b div v)
    d_t dP + rho0 c_s^2 d_x dv_x                               = 0      (eqs. 9-10, adiabatic)

(`linear_matrix` returns A).  A right-going wave dq = q_hat f(x - u t) needs A q_hat = u q_hat.
Eliminating drho, db and dP gives u^2 dv = M dv with the symmetric
M = (c_s^2 + v_A^2) k k^T - (k.v_A)(k v_A^T + v_A k^T) + (k.v_A)^2 I (k the unit wave vector,
v_A the Alfven velocity vector), whose eigenvalues are

    Alfven       u_a^2   = v_A^2 cos^2 theta                 (dv, db along z: k x b0)
    fast/slow    u_f,s^2 = [c_s^2 + v_A^2 +- D] / 2,
                 D = sqrt((c_s^2 - v_A^2)^2 + 4 c_s^2 v_A^2 sin^2 theta)

(the square on the cosine is the one appendix C lost).  u_s^2 is evaluated as
c_s^2 v_A^2 cos^2 theta / u_f^2 (u_f^2 u_s^2 = c_s^2 v_A^2 cos^2 theta) to avoid cancellation
near theta = 90 degrees.  The eigenvectors are written in the Roe & Balsara (1996, SIAM J. Appl.
Math. 56, 57) normalisation, which stays finite through every degeneracy:

    alpha_f^2 = (c_s^2 - u_s^2) / D,   alpha_s^2 = (u_f^2 - c_s^2) / D   (sum 1)
    fast : drho = rho0 alpha_f,  dv = ( alpha_f u_f, -alpha_s u_s sgn(b_x), 0),
           db = (0,  alpha_s c_s sqrt(4 pi rho0), 0),  dP = rho0 c_s^2 alpha_f
    slow : drho = rho0 alpha_s,  dv = ( alpha_s u_s,  alpha_f u_f sgn(b_x), 0),
           db = (0, -alpha_f c_s sqrt(4 pi rho0), 0),  dP = rho0 c_s^2 alpha_s
    Alfven: dv = (0, 0, 1),  db = (0, 0, -sgn(b_x) sqrt(4 pi rho0)),  drho = dP = 0

(the same ratios as appendix C's rho1 : v_k : v_s : b_s with its psi read as theta, and its
Alfven 0 : v_A : -1; tested), then scaled so that |dv| equals the requested amplitude (the
sign keeps dv.k >= 0, and dv_z > 0 for the Alfven mode; the vectors are continuous in theta
except where sgn(b_x) flips at 90 degrees and, at c_s = v_A, at theta = 0).
D - |c_s^2 - v_A^2| is evaluated as 4 c_s^2 v_A^2 sin^2 theta / (D + |c_s^2 - v_A^2|).
Special cases: theta = 0 and c_s != v_A gives D = |c_s^2 - v_A^2| and one of alpha_f, alpha_s
vanishes: the mode with speed c_s is the pure sound wave (dv along k, db = 0) and the one with
speed v_A a transverse Alfvenic wave with dv, db along y.  theta = 0 and c_s = v_A (D = 0, the
triple degeneracy u_f = u_a = u_s): alpha_f = alpha_s = 1/sqrt(2), the theta -> 0 limit at
c_s = v_A; any combination is then an eigenvector.  theta = 90 degrees: u_a = u_s = 0, the
"slow" and Alfven "waves" are steady structures (total pressure balance, tangential shear),
and u_f^2 = c_s^2 + v_A^2 with dv along k.  sgn(0) is taken as +1; for theta in (0, 180) the
field's y component is positive, and at theta = 0, 180 the limit theta -> 0+ fixes the
transverse direction to +y.

Measured side (`measure`): every field is fitted by least squares with c + a sin(kx) + b cos(kx)
over the particles (x the particle's current position); the mode's phase is that of the velocity
projected on the theoretical polarisation; the phase speed is the phase change over t divided by
k t, unwrapped to the branch nearest the theory; eigenvector ratios are the in-phase parts of
each field's complex amplitude relative to the projected velocity's, in the dimensionless units
drho/rho0, dv/u_f, db/(sqrt(4 pi rho0) u_f), dP/(rho0 u_f^2) (u_f > 0 whenever c_s > 0).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

# A global sum over MPI ranks of an array (gpmtree.problems.base.Reducer.sum); None: this rank.
Sum = Callable[[np.ndarray], np.ndarray] | None

MODES = ("slow", "alfven", "fast")
FIELDS = ("rho", "vx", "vy", "vz", "bx", "by", "bz", "P")
_FOUR_PI = 4.0 * np.pi


def _sgn(x: float) -> float:
    return -1.0 if x < 0.0 else 1.0


def _check(cs: float, va: float, rho0: float) -> None:
    if not (np.isfinite(cs) and cs > 0.0):
        raise ValueError(f"sound speed c_s must be > 0, got {cs}")
    if not (np.isfinite(va) and va >= 0.0):
        raise ValueError(f"Alfven speed v_A must be >= 0, got {va}")
    if not (np.isfinite(rho0) and rho0 > 0.0):
        raise ValueError(f"background density must be > 0, got {rho0}")


def _mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    return mode


@dataclass(frozen=True)
class Background:
    """Uniform state at rest: rho0, c_s, v_A, theta (degrees from +x to b0, in the x-y plane)."""

    cs: float
    va: float
    angle: float
    rho0: float = 1.0

    def __post_init__(self) -> None:
        _check(self.cs, self.va, self.rho0)

    @property
    def theta(self) -> float:
        return float(np.radians(self.angle))

    @property
    def cos_sin(self) -> tuple[float, float]:
        """(cos theta, sin theta), with exact zeros at multiples of 90 degrees."""
        c, s = float(np.cos(self.theta)), float(np.sin(self.theta))
        if self.angle % 180.0 == 0.0:
            c, s = (1.0 if self.angle % 360.0 == 0.0 else -1.0), 0.0
        elif self.angle % 180.0 == 90.0:
            c = 0.0
        return c, s

    @property
    def b0(self) -> np.ndarray:
        """Background field (Gaussian), |b0| = v_A sqrt(4 pi rho0)."""
        b = self.va * np.sqrt(_FOUR_PI * self.rho0)
        c, s = self.cos_sin
        return np.array([b * c, b * s, 0.0])

    def pressure(self, gamma: float) -> float:
        """P0 = rho0 c_s^2 / gamma."""
        return self.rho0 * self.cs**2 / gamma


def linear_matrix(bg: Background) -> np.ndarray:
    """The 8x8 matrix A of dq/dt + A dq/dx = 0, q = (drho, dv, db, dP) (module docstring)."""
    r, cs2 = bg.rho0, bg.cs**2
    bx, by, bz = bg.b0
    a = np.zeros((8, 8))
    a[0, 1] = r
    a[1, 7] = 1.0 / r
    a[1, 5] = by / (_FOUR_PI * r)
    a[1, 6] = bz / (_FOUR_PI * r)
    a[2, 5] = -bx / (_FOUR_PI * r)
    a[3, 6] = -bx / (_FOUR_PI * r)
    a[5, 1], a[5, 2] = by, -bx
    a[6, 1], a[6, 3] = bz, -bx
    a[7, 1] = r * cs2
    return a


def _speeds2(bg: Background) -> tuple[float, float, float, float, float, float]:
    """(u_s^2, u_a^2, u_f^2, D, c_s^2 - u_s^2, u_f^2 - c_s^2) without cancellation."""
    c, s = bg.cos_sin
    cs2, va2 = bg.cs**2, bg.va**2
    vax2, vat2 = va2 * c * c, va2 * s * s  # (so that c_s = v_A gives x = 0 exactly)
    x = cs2 - va2
    d = float(np.sqrt(x * x + 4.0 * cs2 * vat2))
    small = 4.0 * cs2 * vat2 / (d + abs(x)) if d > 0.0 else 0.0  # D - |x|
    # c_s^2 - u_s^2 = (x + D)/2 ; u_f^2 - c_s^2 = (D - x)/2
    cs_minus_us = 0.5 * (x + d) if x >= 0.0 else 0.5 * small
    uf_minus_cs = 0.5 * (d - x) if x <= 0.0 else 0.5 * small
    uf2 = cs2 + uf_minus_cs
    us2 = cs2 * vax2 / uf2
    return us2, vax2, uf2, d, cs_minus_us, uf_minus_cs


def phase_speeds(cs: float, va: float, angle: float) -> dict[str, float]:
    """Phase speeds u = omega/k of the slow, Alfven and fast modes (angle: degrees, k to b0)."""
    us2, ua2, uf2, *_ = _speeds2(Background(cs, va, angle))
    return {"slow": float(np.sqrt(us2)), "alfven": float(np.sqrt(ua2)), "fast": float(np.sqrt(uf2))}


def phase_speed(mode: str, cs: float, va: float, angle: float) -> float:
    return phase_speeds(cs, va, angle)[_mode(mode)]


def eigenvector(mode: str, bg: Background, amplitude: float = 1.0) -> dict[str, float]:
    """Right-going eigenvector of `mode` with |dv| = amplitude (module docstring).

    Returns the phase speed "u" and the amplitudes "rho", "vx", "vy", "vz", "bx", "by", "bz", "P"
    (absolute units: density, velocity, Gaussian field, pressure) of dq = q_hat f(x - u t).
    """
    _mode(mode)
    us2, ua2, uf2, d, cs_minus_us, uf_minus_cs = _speeds2(bg)
    r, cs = bg.rho0, bg.cs
    bx = bg.b0[0]
    sb = np.sqrt(_FOUR_PI * r)
    q = dict.fromkeys(FIELDS, 0.0)
    if mode == "alfven":
        u = float(np.sqrt(ua2))
        q.update(vz=1.0, bz=-_sgn(bx) * sb)
    else:
        if d > 0.0:
            af, as_ = np.sqrt(cs_minus_us / d), np.sqrt(uf_minus_cs / d)
        else:
            af = as_ = np.sqrt(0.5)
        uf, us = np.sqrt(uf2), np.sqrt(us2)
        if mode == "fast":
            u = float(uf)
            q.update(
                rho=r * af,
                vx=af * uf,
                vy=-as_ * us * _sgn(bx),
                by=as_ * cs * sb,
                P=r * cs * cs * af,
            )
        else:
            u = float(us)
            q.update(
                rho=r * as_,
                vx=as_ * us,
                vy=af * uf * _sgn(bx),
                by=-af * cs * sb,
                P=r * cs * cs * as_,
            )
    vnorm = float(np.sqrt(q["vx"] ** 2 + q["vy"] ** 2 + q["vz"] ** 2))
    scale = float(amplitude) / vnorm  # alpha_f, alpha_s >= 0: dv.k >= 0 already
    out = {key: float(val * scale) for key, val in q.items()}
    out["u"] = u
    return out


def eigenvector_array(ev: dict[str, float]) -> np.ndarray:
    """The eigenvector as the 8-vector q = (drho, dv, db, dP) of `linear_matrix`."""
    return np.array([ev[f] for f in FIELDS])


def wave_state(
    mode: str,
    bg: Background,
    pos: np.ndarray,
    t: float = 0.0,
    *,
    amplitude: float,
    wavelength: float,
    gamma: float,
    x0: float = 0.0,
) -> dict[str, np.ndarray]:
    """The linear wave on particle positions: q = q0 + q_hat sin(k (x - x0 - u t)),
    k = 2 pi/wavelength.

    pos is (ndim, N) or (N,) (only x is used).  Returns "rho", "vel" (3, N), "b" (3, N), "P" and
    the specific internal energy "u".  rho, v, b are the linear eigenmode; P and u follow the
    isentrope P = P0 (rho/rho0)^gamma (they differ from P0 + dP at second order in the
    amplitude, and leave no entropy mode in the initial state).  `amplitude` is |dv| in velocity
    units (the paper's 0.1 % of c_s: amplitude = 1e-3 c_s).  "displacement" (3, N) is the
    Lagrangian displacement xi = v_hat cos(k (x - x0 - u t)) / (k u) of the wave (d xi/dt = v,
    -rho0 d xi_x/dx = drho), for set-ups that carry the density perturbation in the particle
    positions rather than their masses; it is zero for the non-propagating modes (u = 0).
    """
    x = np.asarray(pos, dtype=float)
    x = x[0] if x.ndim == 2 else x
    if not (wavelength > 0.0):
        raise ValueError(f"wavelength must be > 0, got {wavelength}")
    if not gamma > 1.0:
        raise ValueError(f"gamma must be > 1, got {gamma}")
    ev = eigenvector(mode, bg, amplitude)
    k = 2.0 * np.pi / wavelength
    s = np.sin(k * (x - x0 - ev["u"] * t))
    rho = bg.rho0 + ev["rho"] * s
    vel = np.array([ev["vx"] * s, ev["vy"] * s, ev["vz"] * s])
    b = bg.b0[:, None] + np.array([ev["bx"] * s, ev["by"] * s, ev["bz"] * s])
    p0 = bg.pressure(gamma)
    pres = p0 * (rho / bg.rho0) ** gamma
    ku = k * ev["u"]
    c = np.cos(k * (x - x0 - ev["u"] * t)) / ku if ku > 0.0 else np.zeros_like(x)
    disp = np.array([ev["vx"] * c, ev["vy"] * c, ev["vz"] * c])
    u_int = pres / ((gamma - 1.0) * rho)
    return {"rho": rho, "vel": vel, "b": b, "P": pres, "u": u_int, "displacement": disp}


def initial_perturbation(
    mode: str,
    angle: float,
    pos: np.ndarray,
    *,
    cs: float,
    va: float,
    rho0: float,
    amplitude: float,
    wavelength: float,
    gamma: float,
) -> dict[str, np.ndarray]:
    """`problem.mode` / `problem.angle` (degrees) eigenmode on particle positions at t = 0."""
    return wave_state(
        mode,
        Background(cs, va, angle, rho0),
        pos,
        0.0,
        amplitude=amplitude,
        wavelength=wavelength,
        gamma=gamma,
    )


def _scales(bg: Background) -> dict[str, float]:
    """Dimensionless units of each field: rho0, u_f, sqrt(4 pi rho0) u_f, rho0 u_f^2."""
    uf = phase_speeds(bg.cs, bg.va, bg.angle)["fast"]
    sc = {"rho": bg.rho0, "P": bg.rho0 * uf * uf}
    sc.update(dict.fromkeys(("vx", "vy", "vz"), uf))
    sc.update(dict.fromkeys(("bx", "by", "bz"), np.sqrt(_FOUR_PI * bg.rho0) * uf))
    return sc


def fit_sine(x: np.ndarray, q: np.ndarray, k: float, reduce: Sum = None,
             sums: Callable[[list[np.ndarray]], np.ndarray] | None = None) -> complex:
    """Least-squares q ~ c + a sin(kx) + b cos(kx); returns the complex amplitude a - i b.

    A wave q_hat sin(kx - phi) has a = q_hat cos(phi), b = -q_hat sin(phi), hence the result
    q_hat exp(i phi) (modulus the amplitude, argument the phase lag phi).  Solved by the 3x3
    normal equations (condition number ~2 on particles filling whole periods), summed over
    ranks by `reduce`.
    """
    m = np.column_stack([np.sin(k * x), np.cos(k * x), np.ones_like(x)])
    if sums is not None:  # global sums of the per-particle products (e.g. reproducible ones)
        normal = np.asarray(sums([m[:, i] * m[:, j] for i in range(3) for j in range(3)]
                                 + [m[:, i] * q for i in range(3)]), dtype=float)
    else:
        normal = np.concatenate([(m.T @ m).ravel(), m.T @ q])
        if reduce is not None:
            normal = np.asarray(reduce(normal))
    coef = np.linalg.solve(normal[:9].reshape(3, 3), normal[9:])
    return complex(coef[0], -coef[1])


def _fields(
    vel: np.ndarray, b: np.ndarray | None, rho: np.ndarray | None, pres: np.ndarray | None
) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    vel = np.atleast_2d(np.asarray(vel, dtype=float))
    for i, name in enumerate(("vx", "vy", "vz")[: vel.shape[0]]):
        out[name] = vel[i]
    if b is not None:
        b = np.atleast_2d(np.asarray(b, dtype=float))
        for i, name in enumerate(("bx", "by", "bz")[: b.shape[0]]):
            out[name] = b[i]
    if rho is not None:
        out["rho"] = np.asarray(rho, dtype=float)
    if pres is not None:
        out["P"] = np.asarray(pres, dtype=float)
    return out


def measure(
    mode: str,
    bg: Background,
    t: float,
    pos: np.ndarray,
    vel: np.ndarray,
    *,
    wavelength: float,
    b: np.ndarray | None = None,
    rho: np.ndarray | None = None,
    pres: np.ndarray | None = None,
    initial: dict | None = None,
    amplitude: float | None = None,
    x0: float = 0.0,
    significant: float = 1.0e-3,
    reduce: Sum = None,
    sums: Callable[[list[np.ndarray]], np.ndarray] | None = None,
) -> dict:
    """Phase speed and eigenvector ratios of a linear wave from particle data at time t > 0.

    pos (ndim, N) or (N,): current positions (x used); vel (m, N), b (m', N): velocity and
    Gaussian field components present (m, m' <= 3); rho, pres optional.  `initial`: optional
    dict with "pos" and "vel" of the initial particles, from which the initial phase and
    amplitude are measured; otherwise the theory's: sin(k (x - x0)) at t = 0 with |dv| =
    `amplitude` (amplitude_rel is NaN when neither is given).

    Returns "u" (measured phase speed), "u_theory", "u_rel" (u/u_theory - 1; for u_theory = 0 the
    absolute u/u_f instead), "amplitude_rel" (|dv| at t over the initial |dv|, minus 1),
    "ratios" {field: measured}, "ratios_theory", "ratio_err" {field: error} and "ratio_err_max".
    Ratios are the in-phase parts of each field's amplitude over the projected velocity's, in
    the dimensionless units of the module docstring; the error of a field is relative to its
    theoretical ratio where that is larger than `significant` times the eigenvector's norm and
    in units of the norm elsewhere; "quadrature" holds the out-of-phase parts (norm units).
    `reduce`: a global sum over ranks (each rank passes its own particles), None in serial;
    `sums` instead: the global sums of a list of per-particle columns (fit_sine).
    """
    _mode(mode)
    if not t > 0.0:
        raise ValueError(f"measure needs t > 0, got {t}")
    k = 2.0 * np.pi / wavelength
    ev = eigenvector(mode, bg, 1.0)
    x = np.asarray(pos, dtype=float)
    x = x[0] if x.ndim == 2 else x
    fields = _fields(vel, b, rho, pres)
    vcomp = [c for c in ("vx", "vy", "vz") if c in fields]
    e = np.array([ev[c] for c in vcomp])
    if not np.any(e):
        raise ValueError(f"the {mode} mode's velocity lies in components absent from the data")
    e2 = float(e @ e)  # w = e.v has the amplitude e2 |dv|
    w = sum(ev[c] * fields[c] for c in vcomp)
    zw = fit_sine(x, w, k, reduce, sums)
    if initial is not None:
        xi = np.asarray(initial["pos"], dtype=float)
        xi = xi[0] if xi.ndim == 2 else xi
        vi = np.atleast_2d(np.asarray(initial["vel"], dtype=float))
        wi = sum(ev[c] * vi[i] for i, c in enumerate(vcomp))
        z0 = fit_sine(xi, wi, k, reduce, sums)
    else:
        z0 = complex(np.exp(1j * k * x0)) * e2 * (np.nan if amplitude is None else amplitude)
    # phase lag grows as k u t: dphi = arg(zw) - arg(z0), nearest the theory's k u_th t
    u_th = ev["u"]
    dphi = float(np.angle(zw / z0)) if np.isfinite(abs(z0)) else float(np.angle(zw) - k * x0)
    expect = k * u_th * t
    dphi += 2.0 * np.pi * np.round((expect - dphi) / (2.0 * np.pi))
    u = dphi / (k * t)
    sc = _scales(bg)
    uf = sc["vx"]
    ratios, theory, err, quad = {}, {}, {}, {}
    norm = np.sqrt(sum((ev[f] / sc[f]) ** 2 for f in FIELDS))  # = |ev| in dimensionless units
    for f, q in fields.items():
        z = fit_sine(x, q, k, reduce, sums) / zw * e2  # the field's complex amplitude per unit |dv|
        ratios[f] = z.real / sc[f] * uf
        theory[f] = ev[f] / sc[f] * uf
        quad[f] = abs(z.imag / sc[f] * uf) / (norm * uf)
        big = abs(theory[f]) > significant * norm * uf
        err[f] = abs(ratios[f] - theory[f]) / (abs(theory[f]) if big else norm * uf)
    return {
        "u": float(u),
        "u_theory": u_th,
        "u_rel": float(u / u_th - 1.0) if u_th > 0.0 else float(u / uf),
        "amplitude_rel": float(abs(zw) / abs(z0) - 1.0),
        "ratios": ratios,
        "ratios_theory": theory,
        "ratio_err": err,
        "ratio_err_max": max(err.values()),
        "quadrature": quad,
    }
