"""Tests of the method-of-characteristics simple-wave reference solution."""

from __future__ import annotations

import numpy as np
import pytest

from gpmtree.analysis.simplewave import shock_time, simple_wave, simple_wave_ic

GAMMA = 5.0 / 3.0
AMP = 0.05
N = 1 << 16


def _grid(n: int = N, length: float = 1.0) -> np.ndarray:
    return np.arange(n) * (length / n)


def _characteristic_residual(x, t, v, amplitude, gamma, c0=1.0, length=1.0):
    k = 2.0 * np.pi / length
    foot = x - (c0 + 0.5 * (gamma + 1.0) * v) * t
    return v - amplitude * c0 * np.sin(k * foot)


def test_shock_time_formula():
    assert shock_time(AMP, GAMMA) == pytest.approx(2.0 / ((8.0 / 3.0) * 2.0 * np.pi * AMP),
                                                   rel=1e-15)
    assert shock_time(AMP, GAMMA) == pytest.approx(2.3873, abs=1e-4)
    assert shock_time(-AMP, GAMMA) == shock_time(AMP, GAMMA)
    assert shock_time(AMP, GAMMA, c0=2.0, length=3.0) == pytest.approx(
        shock_time(AMP, GAMMA) * 3.0 / 2.0, rel=1e-15)
    assert shock_time(0.0, GAMMA) == np.inf


def test_initial_condition_is_isentropic_simple_wave():
    rho0, c0 = 2.0, 1.5
    x = _grid(1024)
    ic = simple_wave_ic(x, AMP, GAMMA, rho0=rho0, c0=c0)
    np.testing.assert_allclose(ic["v"], AMP * c0 * np.sin(2 * np.pi * x), rtol=0, atol=1e-16)
    # J- = v - 2c/(gamma-1) uniform, c^2 = gamma p / rho, p / rho^gamma uniform
    j_minus = ic["v"] - 2.0 * ic["c"] / (GAMMA - 1.0)
    np.testing.assert_allclose(j_minus, -2.0 * c0 / (GAMMA - 1.0), rtol=1e-14)
    np.testing.assert_allclose(ic["c"] ** 2, GAMMA * ic["p"] / ic["rho"], rtol=1e-13)
    np.testing.assert_allclose(ic["p"] / ic["rho"] ** GAMMA,
                               rho0 * c0**2 / GAMMA / rho0**GAMMA, rtol=1e-13)
    np.testing.assert_allclose(ic["u"], ic["p"] / ((GAMMA - 1.0) * ic["rho"]), rtol=1e-15)


def test_t_zero_returns_initial_condition():
    x = np.linspace(-0.3, 2.7, 777)
    sol = simple_wave(x, 0.0, AMP, GAMMA)
    ic = simple_wave_ic(x, AMP, GAMMA)
    for key in ("rho", "v", "p", "u", "c"):
        np.testing.assert_allclose(sol[key], ic[key], rtol=1e-14, atol=1e-16)


@pytest.mark.parametrize("frac", [0.1, 0.5, 0.9, 0.999])
def test_characteristic_relation_holds_pointwise(frac):
    t = frac * shock_time(AMP, GAMMA)
    x = _grid(4096)
    v = simple_wave(x, t, AMP, GAMMA)["v"]
    assert np.max(np.abs(_characteristic_residual(x, t, v, AMP, GAMMA))) < 1e-12


def test_characteristic_relation_non_default_parameters():
    amp, gamma, rho0, c0, length = -0.2, 1.4, 3.0, 0.7, 2.5
    t = 0.8 * shock_time(amp, gamma, c0=c0, length=length)
    x = np.linspace(-length, 2 * length, 3001)
    sol = simple_wave(x, t, amp, gamma, rho0=rho0, c0=c0, length=length)
    res = _characteristic_residual(x, t, sol["v"], amp, gamma, c0=c0, length=length)
    assert np.max(np.abs(res)) < 1e-12
    j_minus = sol["v"] - 2.0 * sol["c"] / (gamma - 1.0)
    np.testing.assert_allclose(j_minus, -2.0 * c0 / (gamma - 1.0), rtol=1e-14)
    np.testing.assert_allclose(sol["p"] / sol["rho"] ** gamma,
                               rho0 * c0**2 / gamma / rho0**gamma, rtol=1e-13)


def test_periodic_in_x():
    t = 0.7 * shock_time(AMP, GAMMA)
    x = _grid(1000)
    a = simple_wave(x, t, AMP, GAMMA)["v"]
    b = simple_wave(x + 3.0, t, AMP, GAMMA)["v"]
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-14)


def test_small_amplitude_matches_linear_wave():
    """A -> 0: v -> A c0 sin(k(x - c0 t)), with the O(A^2) steepening term as predicted."""
    amp, t = 1e-6, 0.5
    k = 2.0 * np.pi
    x = _grid(4096)
    sol = simple_wave(x, t, amp, GAMMA)
    phase = k * (x - t)
    linear = amp * np.sin(phase)
    a_k = 0.5 * (GAMMA + 1.0) * amp * t * k
    # Linear theory holds to relative O(a k) ~ 4e-6 ...
    assert np.max(np.abs(sol["v"] - linear)) <= 0.5 * a_k * amp * (1 + 1e-3)
    np.testing.assert_allclose(sol["rho"], 1.0 + sol["v"], rtol=0, atol=1e-11)
    # ... and the second-order expansion v = A c0 [sin - a k sin cos] to relative 1e-10.
    second_order = amp * (np.sin(phase) - a_k * np.sin(phase) * np.cos(phase))
    assert np.max(np.abs(sol["v"] - second_order)) < 1e-10 * amp


def test_steepening_rate():
    """Steepest gradient is -k A c0 / (1 - t/t_s), at the characteristic from xi = L/2."""
    t_s = shock_time(AMP, GAMMA)
    t = 0.5 * t_s
    x_star = 0.5 + t  # v0(L/2) = 0, so this characteristic moves at c0
    h = 1e-5
    v = simple_wave(np.array([x_star - h, x_star + h]), t, AMP, GAMMA)["v"]
    dvdx = (v[1] - v[0]) / (2 * h)
    assert dvdx == pytest.approx(-2 * np.pi * AMP / (1 - t / t_s), rel=1e-6)


def test_satisfies_euler_equations():
    """Finite-difference residuals of the 1-D Euler equations vanish (independent check)."""
    t_s = shock_time(AMP, GAMMA)
    t, h = 0.6 * t_s, 1e-5
    x = _grid(512)

    def at(dx: float, dt: float) -> dict[str, np.ndarray]:
        return simple_wave(x + dx, t + dt, AMP, GAMMA)

    s, xp, xm, tp, tm = at(0, 0), at(h, 0), at(-h, 0), at(0, h), at(0, -h)

    def d_x(key):
        return (xp[key] - xm[key]) / (2 * h)

    def d_t(key):
        return (tp[key] - tm[key]) / (2 * h)

    mass_flux_x = (xp["rho"] * xp["v"] - xm["rho"] * xm["v"]) / (2 * h)
    continuity = d_t("rho") + mass_flux_x
    momentum = d_t("v") + s["v"] * d_x("v") + d_x("p") / s["rho"]
    scale = np.max(np.abs(d_t("v")))  # ~ k A c0 / (1 - t/t_s)
    assert np.max(np.abs(continuity)) < 1e-7 * scale
    assert np.max(np.abs(momentum)) < 1e-7 * scale


def test_mass_and_momentum_conserved_before_shock():
    t = 0.9 * shock_time(AMP, GAMMA)
    x = _grid()
    s0 = simple_wave(x, 0.0, AMP, GAMMA)
    s1 = simple_wave(x, t, AMP, GAMMA)

    def integrals(s):  # periodic rectangle rule: spectrally accurate for smooth data
        energy = s["rho"] * (s["u"] + 0.5 * s["v"] ** 2)
        return np.array([s["rho"].mean(), (s["rho"] * s["v"]).mean(), energy.mean()])

    np.testing.assert_allclose(integrals(s1), integrals(s0), rtol=1e-6)


@pytest.mark.parametrize("frac", [1.0, 1.5])
def test_raises_at_or_past_shock(frac):
    with pytest.raises(ValueError):
        simple_wave(_grid(16), frac * shock_time(AMP, GAMMA), AMP, GAMMA)


def test_raises_for_negative_time():
    with pytest.raises(ValueError):
        simple_wave(_grid(16), -0.1, AMP, GAMMA)
