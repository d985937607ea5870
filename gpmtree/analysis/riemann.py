"""Exact Riemann solver for the one-dimensional Euler equations of an ideal gas.

Follows E. F. Toro, *Riemann Solvers and Numerical Methods for Fluid Dynamics*
(3rd ed., Springer 2009), chapter 4:

* the star-region pressure ``p*`` is the root of (Toro eq. 4.5)

      f(p) = f_L(p) + f_R(p) + (v_R - v_L) = 0,

  with, for K = L, R (Toro eqs. 4.6, 4.7),

      f_K(p) = (p - p_K) sqrt(A_K / (p + B_K))                  p >  p_K  (shock)
      f_K(p) = 2 c_K/(gamma-1) [(p/p_K)^((gamma-1)/(2 gamma)) - 1]  p <= p_K  (rarefaction)
      A_K = 2/((gamma+1) rho_K),   B_K = (gamma-1)/(gamma+1) p_K;

* ``p*`` is found by Newton iteration started from the two-rarefaction
  approximation (Toro eq. 4.46), and the star velocity is (Toro eq. 4.9)

      v* = (v_L + v_R)/2 + (f_R(p*) - f_L(p*))/2;

* the self-similar solution W(S), S = (x - x0)/t, is sampled as in Toro
  section 4.5 (shock densities eqs. 4.50/4.57, shock speeds 4.52/4.59,
  rarefaction fans 4.56/4.63).

Vacuum generation (Toro eq. 4.40: 2 (c_L + c_R)/(gamma-1) <= v_R - v_L) is not
handled and raises ``ValueError``.
"""

from __future__ import annotations

import numpy as np

State = tuple[float, float, float]

_TOL = 1.0e-14
_MAXITER = 100


def _check_state(state: State, name: str) -> tuple[float, float, float]:
    """Return (rho, v, p) as floats, raising ValueError for non-physical values."""
    if len(state) != 3:
        raise ValueError(f"{name} state must be (rho, v, p), got {state!r}")
    rho, v, p = (float(q) for q in state)
    if not (np.isfinite(rho) and np.isfinite(v) and np.isfinite(p)):
        raise ValueError(f"{name} state must be finite, got {state!r}")
    if rho <= 0.0 or p <= 0.0:
        raise ValueError(f"{name} state needs rho > 0 and p > 0, got rho={rho}, p={p}")
    return rho, v, p


def _check_gamma(gamma: float) -> float:
    gamma = float(gamma)
    if not gamma > 1.0:
        raise ValueError(f"gamma must be > 1, got {gamma}")
    return gamma


def _sound_speed(rho: float, p: float, gamma: float) -> float:
    return float(np.sqrt(gamma * p / rho))


def _pressure_function(p: float, rho_k: float, p_k: float, c_k: float,
                       gamma: float) -> tuple[float, float]:
    """f_K(p) and its derivative f_K'(p) (Toro eqs. 4.6, 4.7, 4.37)."""
    if p > p_k:
        a_k = 2.0 / ((gamma + 1.0) * rho_k)
        b_k = (gamma - 1.0) / (gamma + 1.0) * p_k
        root = np.sqrt(a_k / (p + b_k))
        f = (p - p_k) * root
        df = root * (1.0 - 0.5 * (p - p_k) / (b_k + p))
    else:
        z = (gamma - 1.0) / (2.0 * gamma)
        ratio = p / p_k
        f = 2.0 * c_k / (gamma - 1.0) * (ratio**z - 1.0)
        df = ratio ** (-(gamma + 1.0) / (2.0 * gamma)) / (rho_k * c_k)
    return float(f), float(df)


def _two_rarefaction_guess(left: State, right: State, c_l: float, c_r: float,
                           gamma: float) -> float:
    """Two-rarefaction approximation to p* (Toro eq. 4.46)."""
    _, v_l, p_l = left
    _, v_r, p_r = right
    z = (gamma - 1.0) / (2.0 * gamma)
    num = c_l + c_r - 0.5 * (gamma - 1.0) * (v_r - v_l)
    den = c_l / p_l**z + c_r / p_r**z
    return float((num / den) ** (1.0 / z))


def star_state(left: State, right: State, gamma: float) -> tuple[float, float]:
    """Star-region pressure and velocity (p*, v*) of the Riemann problem.

    ``left`` and ``right`` are (rho, v, p). Newton iteration on Toro eq. 4.5,
    started from the two-rarefaction guess, to relative change < 1e-14.
    """
    gamma = _check_gamma(gamma)
    left = _check_state(left, "left")
    right = _check_state(right, "right")
    rho_l, v_l, p_l = left
    rho_r, v_r, p_r = right
    c_l = _sound_speed(rho_l, p_l, gamma)
    c_r = _sound_speed(rho_r, p_r, gamma)
    dv = v_r - v_l
    if 2.0 * (c_l + c_r) / (gamma - 1.0) <= dv:
        raise ValueError("initial states generate vacuum (Toro eq. 4.40); not supported")

    p = _two_rarefaction_guess(left, right, c_l, c_r, gamma)
    p_floor = _TOL * min(p_l, p_r)
    for _ in range(_MAXITER):
        f_l, df_l = _pressure_function(p, rho_l, p_l, c_l, gamma)
        f_r, df_r = _pressure_function(p, rho_r, p_r, c_r, gamma)
        p_new = max(p - (f_l + f_r + dv) / (df_l + df_r), p_floor)
        change = 2.0 * abs(p_new - p) / (p_new + p)
        p = p_new
        if change < _TOL:
            break
    else:
        raise RuntimeError("star-pressure Newton iteration did not converge")

    f_l, _ = _pressure_function(p, rho_l, p_l, c_l, gamma)
    f_r, _ = _pressure_function(p, rho_r, p_r, c_r, gamma)
    v = 0.5 * (v_l + v_r) + 0.5 * (f_r - f_l)
    return p, v


def _sample_side(s: np.ndarray, state: State, p_star: float, v_star: float,
                 gamma: float, sign: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample the wave on one side of the contact at speeds ``s``.

    ``sign`` is -1 for the left wave and +1 for the right wave; the right-side
    formulas of Toro section 4.5 are the left-side ones with v -> -v, S -> -S.
    Returns (rho, v, p) valid for points on that side of the contact.
    """
    rho_k, v_k, p_k = state
    c_k = _sound_speed(rho_k, p_k, gamma)
    gm, gp = gamma - 1.0, gamma + 1.0
    # Mirror to a left-facing problem: speeds measured as -sign * s.
    sm = -sign * s
    vk_m, vs_m = -sign * v_k, -sign * v_star
    ratio = p_star / p_k

    rho = np.full_like(s, rho_k)
    vel = np.full_like(s, vk_m)
    prs = np.full_like(s, p_k)

    if p_star > p_k:  # shock (Toro eqs. 4.50, 4.52)
        speed = vk_m - c_k * np.sqrt(gp / (2.0 * gamma) * ratio + gm / (2.0 * gamma))
        rho_star = rho_k * (ratio + gm / gp) / (gm / gp * ratio + 1.0)
        star = sm > speed
        rho[star], vel[star], prs[star] = rho_star, vs_m, p_star
    else:  # rarefaction (Toro eqs. 4.53-4.56)
        rho_star = rho_k * ratio ** (1.0 / gamma)
        c_star = c_k * ratio ** (gm / (2.0 * gamma))
        head, tail = vk_m - c_k, vs_m - c_star
        star = sm > tail
        fan = (sm > head) & ~star
        rho[star], vel[star], prs[star] = rho_star, vs_m, p_star
        base = 2.0 / gp + gm / (gp * c_k) * (vk_m - sm[fan])
        rho[fan] = rho_k * base ** (2.0 / gm)
        vel[fan] = 2.0 / gp * (c_k + 0.5 * gm * vk_m + sm[fan])
        prs[fan] = p_k * base ** (2.0 * gamma / gm)
    return rho, -sign * vel, prs


def exact_riemann(x: np.ndarray, t: float, left: State, right: State, gamma: float,
                  x0: float = 0.0) -> dict[str, np.ndarray]:
    """Exact solution of the Riemann problem at positions ``x`` and time ``t``.

    ``left``/``right`` are the (rho, v, p) states left/right of ``x0`` at t = 0.
    Returns a dict of arrays shaped like ``x``: "rho", "v", "p" and the
    specific internal energy "u" = p/((gamma-1) rho). At t == 0 the initial
    discontinuity is returned (x < x0 left, x >= x0 right).
    """
    gamma = _check_gamma(gamma)
    left = _check_state(left, "left")
    right = _check_state(right, "right")
    t = float(t)
    if t < 0.0:
        raise ValueError(f"t must be >= 0, got {t}")
    xa = np.asarray(x, dtype=float)
    p_star, v_star = star_state(left, right, gamma)

    if t == 0.0:
        is_left = xa < x0
        s = np.where(is_left, -np.inf, np.inf)
    else:
        s = (xa - x0) / t
        is_left = s <= v_star
    s_flat = np.ravel(s)
    rho_l, v_l, p_l = _sample_side(s_flat, left, p_star, v_star, gamma, -1.0)
    rho_r, v_r, p_r = _sample_side(s_flat, right, p_star, v_star, gamma, +1.0)
    mask = np.ravel(is_left)
    rho = np.where(mask, rho_l, rho_r).reshape(xa.shape)
    vel = np.where(mask, v_l, v_r).reshape(xa.shape)
    prs = np.where(mask, p_l, p_r).reshape(xa.shape)
    return {"rho": rho, "v": vel, "p": prs, "u": np.asarray(prs / ((gamma - 1.0) * rho))}


def wave_speeds(left: State, right: State, gamma: float) -> dict[str, tuple[float, float]]:
    """Speeds of the three waves as (slowest, fastest) intervals: ``left`` and ``right`` a
    rarefaction fan (its head and tail) or a shock (S, S), ``contact`` (v*, v*) (Toro sec. 4.4-4.5)."""
    gamma = _check_gamma(gamma)
    p_star, v_star = star_state(left, right, gamma)
    out = {"contact": (v_star, v_star)}
    for name, (rho, v, p), sign in (("left", _check_state(left, "left"), -1.0),
                                    ("right", _check_state(right, "right"), 1.0)):
        c = _sound_speed(rho, p, gamma)
        if p_star > p:    # shock, Toro eqs. 4.52 / 4.59
            s_ = v + sign * c * np.sqrt((gamma + 1.0) / (2.0 * gamma) * p_star / p + (gamma - 1.0) / (2.0 * gamma))
            out[name] = (float(s_), float(s_))
        else:             # rarefaction: head v -+ c, tail v* -+ c*  (eqs. 4.55 / 4.62)
            c_star = c * (p_star / p) ** ((gamma - 1.0) / (2.0 * gamma))
            ends = (v + sign * c, v_star + sign * c_star)
            out[name] = (float(min(ends)), float(max(ends)))
    return out

