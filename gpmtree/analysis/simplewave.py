"""Right-moving isentropic simple wave of an ideal gas on a periodic domain.

Reference solution for the steepening sound-wave test of Maron & Howes (2003),
obtained by the method of characteristics (e.g. Landau & Lifshitz, *Fluid
Mechanics*, section 101; Whitham, *Linear and Nonlinear Waves*, ch. 6).

Initial condition, with k = 2 pi / L and c0^2 = gamma p0 / rho0:

    v0(x) = A c0 sin(k x),
    c     = c0 + (gamma - 1)/2 v      (Riemann invariant J- = v - 2c/(gamma-1) uniform),
    rho   = rho0 (c/c0)^(2/(gamma-1)),
    p     = p0 (rho/rho0)^gamma,
    u     = p / ((gamma - 1) rho).

With J- uniform the invariant J+ is carried along the C+ characteristics
dx/dt = lambda = v + c = c0 + (gamma+1)/2 v, which are therefore straight lines
carrying constant v, so the solution is given implicitly by

    v(x, t) = v0(x - (c0 + (gamma+1)/2 v(x, t)) t).

Writing x = xi + (c0 + (gamma+1)/2 v0(xi)) t for the label xi of the
characteristic through (x, t), the map xi -> x is monotonic until the first
crossing of characteristics, at the shock (gradient-catastrophe) time

    t_s = 1 / max|d lambda0/dx| = 2 / ((gamma + 1) k |A| c0).

For A = 0.05, gamma = 5/3, c0 = 1, L = 1 this gives t_s = 3/(0.4 pi) = 2.387.
Maron & Howes (2003) quote t = 1.74 for this case; that number does not follow
from the formula above and is deliberately not reproduced here.
"""

from __future__ import annotations

import numpy as np

_TOL = 1.0e-14
_MAXITER = 200


def _wavenumber(length: float) -> float:
    if not length > 0.0:
        raise ValueError(f"length must be > 0, got {length}")
    return 2.0 * np.pi / float(length)


def _check_params(gamma: float, rho0: float, c0: float) -> None:
    if not gamma > 1.0:
        raise ValueError(f"gamma must be > 1, got {gamma}")
    if not (rho0 > 0.0 and c0 > 0.0):
        raise ValueError(f"need rho0 > 0 and c0 > 0, got rho0={rho0}, c0={c0}")


def _state_from_velocity(v: np.ndarray, gamma: float, rho0: float,
                         c0: float) -> dict[str, np.ndarray]:
    """Simple-wave thermodynamic state for velocity v (J- = -2 c0/(gamma-1))."""
    v = np.asarray(v, dtype=float)
    c = np.asarray(c0 + 0.5 * (gamma - 1.0) * v)
    if np.any(c <= 0.0):
        raise ValueError("amplitude too large: sound speed c = c0 + (gamma-1)/2 v <= 0")
    rho = rho0 * (c / c0) ** (2.0 / (gamma - 1.0))
    p0 = rho0 * c0**2 / gamma
    p = p0 * (rho / rho0) ** gamma
    u = p / ((gamma - 1.0) * rho)
    return {"rho": np.asarray(rho), "v": v, "p": np.asarray(p), "u": np.asarray(u), "c": c}


def simple_wave_ic(x: np.ndarray, amplitude: float, gamma: float, rho0: float = 1.0,
                   c0: float = 1.0, length: float = 1.0) -> dict[str, np.ndarray]:
    """Initial simple-wave state at positions x: keys "rho", "v", "p", "u", "c"."""
    _check_params(gamma, rho0, c0)
    k = _wavenumber(length)
    v = amplitude * c0 * np.sin(k * np.asarray(x, dtype=float))
    return _state_from_velocity(v, gamma, rho0, c0)


def shock_time(amplitude: float, gamma: float, c0: float = 1.0, length: float = 1.0) -> float:
    """First crossing of characteristics, t_s = 2 / ((gamma+1) k |A| c0); inf for A = 0."""
    k = _wavenumber(length)
    if amplitude == 0.0:
        return float("inf")
    return 2.0 / ((gamma + 1.0) * k * abs(amplitude) * c0)


def _solve_label_shift(phase: np.ndarray, a: float, k: float) -> np.ndarray:
    """Solve h(eta) = eta + a sin(k (phase + eta)) = 0 for every entry of ``phase``.

    eta = xi - (x - c0 t) is the offset of the characteristic label and
    a = (gamma+1)/2 A c0 t. h' = 1 + a k cos(...) > 0 while |a| k < 1 (t < t_s), and
    h(-|a|) <= 0 <= h(|a|), so [-|a|, |a|] brackets the unique root. Newton steps
    that leave the bracket are replaced by bisection. A point is converged when its
    step is below 1e-14 L or when h is at rounding level (near t_s, where h' -> 0,
    the step cannot get smaller than rounding/h'); the characteristic-relation
    residual is then |v - v0(x - lambda t)| <= |A| c0 k |h| ~ 1e-15 |A| c0.
    """
    half = abs(a)
    length = 2.0 * np.pi / k
    lo = np.full_like(phase, -half)
    hi = np.full_like(phase, half)
    eta = -a * np.sin(k * phase)  # first-order (small-amplitude) guess
    step_tol = _TOL * length
    h_tol = 16.0 * np.finfo(float).eps * half * (1.0 + k * length)
    for _ in range(_MAXITER):
        arg = k * (phase + eta)
        h = eta + a * np.sin(arg)
        dh = 1.0 + a * k * np.cos(arg)
        hi = np.where(h > 0.0, eta, hi)
        lo = np.where(h <= 0.0, eta, lo)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = eta - h / dh
        bad = ~((newton >= lo) & (newton <= hi)) | ~(dh > 0.0)
        eta_new = np.where(bad, 0.5 * (lo + hi), newton)
        done = (np.abs(eta_new - eta) <= step_tol) | (np.abs(h) <= h_tol)
        eta = np.where(done & (np.abs(h) <= h_tol), eta, eta_new)
        if np.all(done):
            return eta
    raise RuntimeError("simple-wave characteristic solve did not converge")


def simple_wave(x: np.ndarray, t: float, amplitude: float, gamma: float, rho0: float = 1.0,
                c0: float = 1.0, length: float = 1.0) -> dict[str, np.ndarray]:
    """Simple-wave state at positions x and time 0 <= t < shock_time (keys as the IC)."""
    _check_params(gamma, rho0, c0)
    k = _wavenumber(length)
    t = float(t)
    t_s = shock_time(amplitude, gamma, c0, length)
    if t < 0.0:
        raise ValueError(f"t must be >= 0, got {t}")
    if t >= t_s:
        raise ValueError(f"t = {t} is at or past the shock time t_s = {t_s}; no smooth solution")
    xa = np.asarray(x, dtype=float)
    phase = np.mod(xa - c0 * t, length)  # periodic wrap of the linear label x - c0 t
    a = 0.5 * (gamma + 1.0) * amplitude * c0 * t
    eta = _solve_label_shift(phase, a, k)
    v = amplitude * c0 * np.sin(k * (phase + eta))
    return _state_from_velocity(v, gamma, rho0, c0)
