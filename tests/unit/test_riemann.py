"""Tests of the exact Riemann solver against Toro (2009), ch. 4, and conservation laws."""

from __future__ import annotations

import numpy as np
import pytest

from gpmtree.analysis.riemann import exact_riemann, star_state, wave_speeds

GAMMA = 1.4
SOD_L = (1.0, 0.0, 1.0)
SOD_R = (0.125, 0.0, 0.1)

# Toro Table 4.1 initial states with the exact star values of Table 4.2, plus the
# stationary-contact variant of test 3 (states shifted by -19.59745).
TORO_CASES = [
    pytest.param(SOD_L, SOD_R, 0.30313, 0.92745, id="test1-sod"),
    pytest.param((1.0, -2.0, 0.4), (1.0, 2.0, 0.4), 0.00189, 0.0, id="test2-123"),
    pytest.param((1.0, 0.0, 1000.0), (1.0, 0.0, 0.01), 460.894, 19.5975, id="test3-blast"),
    pytest.param((5.99924, 19.5975, 460.894), (5.99242, -6.19633, 46.0950), 1691.64, 8.68975,
                 id="test4-collision"),
    pytest.param((1.0, -19.59745, 1000.0), (1.0, -19.59745, 0.01), 460.894, 0.0,
                 id="test5-stationary-contact"),
]


@pytest.mark.parametrize(("left", "right", "p_ref", "v_ref"), TORO_CASES)
def test_star_state_matches_toro_table(left, right, p_ref, v_ref):
    p_star, v_star = star_state(left, right, GAMMA)
    # Relative 1e-4, or half a unit in the last decimal Toro quotes (5 decimals for
    # p* = 0.00189 and v* = 0.00000), whichever is looser.
    assert p_star == pytest.approx(p_ref, rel=1e-4, abs=5e-6)
    assert v_star == pytest.approx(v_ref, rel=1e-4, abs=5e-6)


def test_star_state_is_galilean_invariant():
    p3, v3 = star_state((1.0, 0.0, 1000.0), (1.0, 0.0, 0.01), GAMMA)
    p5, v5 = star_state((1.0, -19.59745, 1000.0), (1.0, -19.59745, 0.01), GAMMA)
    assert p5 == pytest.approx(p3, rel=1e-12)
    assert v5 == pytest.approx(v3 - 19.59745, abs=1e-10)


def test_sod_plateaus_and_shock_position():
    t = 0.2
    sol = exact_riemann(np.array([0.10, 0.25, 0.349, 0.352]), t, SOD_L, SOD_R, GAMMA)
    # contact at 0.92745 t = 0.1855, shock at 1.75216 t = 0.3504
    np.testing.assert_allclose(sol["rho"][:3], [0.42632, 0.26557, 0.26557], rtol=1e-4)
    assert sol["rho"][3] == SOD_R[0]
    np.testing.assert_allclose(sol["p"][:3], 0.30313, rtol=1e-4)
    np.testing.assert_allclose(sol["v"][:3], 0.92745, rtol=1e-4)

    x = np.linspace(0.3, 0.4, 100001)
    rho = exact_riemann(x, t, SOD_L, SOD_R, GAMMA)["rho"]
    x_shock = x[np.argmax(rho < 0.5 * (0.26557 + 0.125))]
    assert x_shock == pytest.approx(1.75216 * t, abs=2e-6)


@pytest.mark.parametrize(("left", "right"), [(SOD_L, SOD_R), (SOD_R, SOD_L), ((1.0, -2.0, 0.4), (1.0, 2.0, 0.4)),
                                             ((5.99924, 19.5975, 460.894), (5.99242, -6.19633, 46.0950))])
def test_wave_speeds_bound_the_sampled_waves(left, right):
    # independent of the formulas: the sampled solution is uniform outside [a, b] of each
    # wave and changes across it (Sod: head -1.18322, tail -0.07027, contact 0.92745, shock 1.75216)
    w = wave_speeds(left, right, GAMMA)
    if left == SOD_L and right == SOD_R:
        np.testing.assert_allclose([*w["left"], w["contact"][0], w["right"][0]],
                                   [-1.18322, -0.07027, 0.92745, 1.75216], atol=2e-5)
    t, d = 1.0, 1e-7
    speeds = [*w["left"], *w["contact"], *w["right"]]
    sol = exact_riemann(np.array([s_ + e for s_ in speeds for e in (-d, d)]) * t, t, left, right, GAMMA)
    rho = sol["rho"].reshape(-1, 2)
    # every wave edge that bounds a uniform region: left of the left wave's start, between
    # the waves, right of the right wave's end are constant states
    lo = exact_riemann(np.array([speeds[0] - 0.1]), t, left, right, GAMMA)["rho"][0]
    hi = exact_riemann(np.array([speeds[-1] + 0.1]), t, left, right, GAMMA)["rho"][0]
    assert rho[0, 0] == pytest.approx(lo, rel=1e-9) and rho[-1, 1] == pytest.approx(hi, rel=1e-9)
    assert abs(rho[2, 0] - rho[2, 1]) > 1e-6 or left[0] == right[0]   # the contact jumps (unless rho* equal)


def test_sod_shifted_origin():
    x = np.linspace(-0.3, 0.7, 1001)
    a = exact_riemann(x, 0.2, SOD_L, SOD_R, GAMMA, x0=0.4)
    b = exact_riemann(x - 0.4, 0.2, SOD_L, SOD_R, GAMMA)
    for key in ("rho", "v", "p", "u"):
        np.testing.assert_array_equal(a[key], b[key])


def test_t_zero_returns_initial_discontinuity():
    x = np.array([-1.0, -1e-12, 0.0, 0.5])
    sol = exact_riemann(x, 0.0, SOD_L, SOD_R, GAMMA)
    np.testing.assert_array_equal(sol["rho"], [1.0, 1.0, 0.125, 0.125])
    np.testing.assert_array_equal(sol["p"], [1.0, 1.0, 0.1, 0.1])
    np.testing.assert_array_equal(sol["v"], 0.0)


def test_output_shape_and_internal_energy():
    x = np.linspace(-0.5, 0.5, 12).reshape(3, 4)
    sol = exact_riemann(x, 0.1, SOD_L, SOD_R, GAMMA)
    for key in ("rho", "v", "p", "u"):
        assert sol[key].shape == x.shape
    np.testing.assert_allclose(sol["u"], sol["p"] / ((GAMMA - 1.0) * sol["rho"]), rtol=1e-15)


def _conserved(sol: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rho, v, p = sol["rho"], sol["v"], sol["p"]
    energy = p / (GAMMA - 1.0) + 0.5 * rho * v**2
    return rho, rho * v, energy


def _fluxes(state) -> np.ndarray:
    rho, v, p = state
    energy = p / (GAMMA - 1.0) + 0.5 * rho * v**2
    return np.array([rho * v, rho * v**2 + p, v * (energy + p)])


@pytest.mark.parametrize(("left", "right", "t"), [
    (SOD_L, SOD_R, 0.25),
    ((1.0, -2.0, 0.4), (1.0, 2.0, 0.4), 0.15),
    ((1.0, 0.0, 1000.0), (1.0, 0.0, 0.01), 0.012),
    ((5.99924, 19.5975, 460.894), (5.99242, -6.19633, 46.0950), 0.035),
    ((1.0, -19.59745, 1000.0), (1.0, -19.59745, 0.01), 0.012),
])
def test_conservation(left, right, t):
    """Integrals of mass, momentum and energy change only by the boundary fluxes."""
    x = np.linspace(-1.0, 1.0, 200_001)
    dens0 = _conserved(exact_riemann(x, 0.0, left, right, GAMMA))
    dens1 = _conserved(exact_riemann(x, t, left, right, GAMMA))
    q0 = np.array([np.trapezoid(q, x) for q in dens0])
    q1 = np.array([np.trapezoid(q, x) for q in dens1])
    scale = np.array([np.trapezoid(np.abs(q), x) for q in dens1])  # nonzero even if q1 = 0
    expected = q0 - t * (_fluxes(right) - _fluxes(left))
    assert np.all(np.abs(q1 - expected) <= 1e-4 * scale)


def test_mirror_symmetry():
    rng = np.random.default_rng(1234)
    x = rng.uniform(-1.0, 1.0, 5000)
    left, right = (1.0, 0.3, 2.0), (0.2, -0.5, 0.15)
    mirrored_left = (right[0], -right[1], right[2])
    mirrored_right = (left[0], -left[1], left[2])
    a = exact_riemann(x, 0.3, left, right, GAMMA, x0=0.1)
    b = exact_riemann(2 * 0.1 - x, 0.3, mirrored_left, mirrored_right, GAMMA, x0=0.1)
    np.testing.assert_allclose(a["rho"], b["rho"], rtol=1e-12)
    np.testing.assert_allclose(a["p"], b["p"], rtol=1e-12)
    np.testing.assert_allclose(a["v"], -b["v"], rtol=1e-12, atol=1e-14)


def test_two_rarefactions_and_two_shocks_are_smooth_or_jump_as_expected():
    x = np.linspace(-1.0, 1.0, 2001)
    sol = exact_riemann(x, 0.2, (1.0, -2.0, 0.4), (1.0, 2.0, 0.4), GAMMA)
    assert np.all(np.abs(np.diff(sol["p"])) < 0.01)  # continuous: rarefactions only
    sol = exact_riemann(x, 0.2, (1.0, 1.0, 1.0), (1.0, -1.0, 1.0), GAMMA)
    assert sol["p"].max() > 1.0 and np.all(sol["p"] >= 1.0)  # compression: two shocks


@pytest.mark.parametrize(("left", "right"), [
    ((1.0, -10.0, 0.4), (1.0, 10.0, 0.4)),  # vacuum generation
    ((0.0, 0.0, 1.0), SOD_R),
    (SOD_L, (0.125, 0.0, -0.1)),
])
def test_invalid_inputs_raise(left, right):
    with pytest.raises(ValueError):
        exact_riemann(np.zeros(3), 0.1, left, right, GAMMA)


def test_negative_time_raises():
    with pytest.raises(ValueError):
        exact_riemann(np.zeros(3), -0.1, SOD_L, SOD_R, GAMMA)
