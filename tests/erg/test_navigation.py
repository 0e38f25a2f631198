"""Navigation field: eq. (14), (16), (17) with the paper's typos corrected, evaluated at v."""

from __future__ import annotations

import math

import numpy as np
import pytest

from erg.navigation import NavigationField, attraction, cylinder_repulsion, wall_repulsion

ZETA, DELTA = 0.5, 0.4  # the paper's experiments


def field(circulation=0.0, walls=True, cylinders=True, eta=0.05):
    c = np.array([[1.0, 1.0, 0.0]]) / math.sqrt(2) if walls else np.zeros((0, 3))
    d = np.array([1.0 / math.sqrt(2)]) if walls else np.zeros(0)
    o = np.array([[-0.6, 0.6]]) if cylinders else np.zeros((0, 2))
    r = np.array([0.045]) if cylinders else np.zeros(0)
    return NavigationField(c, d, o, r, eta=eta, zeta=ZETA, delta=DELTA, circulation=circulation)


def test_attraction_hand_computed():
    # ||(3, 4, 0)|| = 5 > eta: unit vector (0.6, 0.8, 0)
    np.testing.assert_allclose(attraction(np.zeros(3), [3, 4, 0], 0.05), [0.6, 0.8, 0])
    # ||(0.03, 0.04, 0)|| = 0.05 < eta = 0.1: divided by eta -> (0.3, 0.4, 0)
    np.testing.assert_allclose(attraction(np.zeros(3), [0.03, 0.04, 0], 0.1), [0.3, 0.4, 0])


def test_wall_repulsion_hand_computed_and_normalised():
    c_hat = np.array([1, 1, 0]) / math.sqrt(2)
    # v on the line px = py at signed distance s from the wall px + py + 1 = 0:
    # v = (-1/sqrt(2) + s) c_hat  (so c_hat . v + 1/sqrt(2) = s)
    for s, mag in [(0.4, 1.0), (0.45, 0.5), (0.5, 0.0), (0.9, 0.0), (0.3, 2.0)]:
        v = (-1 / math.sqrt(2) + s) * c_hat
        # weight (zeta - s)/(zeta - delta) clamped at 0, direction c/||c||
        np.testing.assert_allclose(wall_repulsion(v, [1, 1, 0], 1.0, ZETA, DELTA), mag * c_hat, atol=1e-12)
        np.testing.assert_allclose(wall_repulsion(v, [3, 3, 0], 3.0, ZETA, DELTA), mag * c_hat, atol=1e-12)


def test_cylinder_repulsion_uses_the_corrected_distance():
    # v - o = (0.3, 0.4): phi = sqrt(0.09 + 0.16) = 0.5 (the printed minus sign gives
    # sqrt(0.09 - 0.16), not a real number); weight (0.5 - 0.5 + 0.045)/0.1 = 0.45,
    # direction (0.6, 0.8, 0) -> (0.27, 0.36, 0)
    v = np.array([-0.6 + 0.3, 0.6 + 0.4, -0.9])
    np.testing.assert_allclose(cylinder_repulsion(v, [-0.6, 0.6], 0.045, ZETA, DELTA), [0.27, 0.36, 0.0])
    # Beyond zeta + r: nothing
    v = np.array([-0.6 + 0.6, 0.6, -0.9])
    np.testing.assert_allclose(cylinder_repulsion(v, [-0.6, 0.6], 0.045, ZETA, DELTA), 0.0)


def test_repulsion_is_evaluated_at_v():
    # The field depends on v (and p_des) only; the same v gives the same rho whatever the drone does.
    f = field()
    v = np.array([-0.3, 0.1, -0.9])
    rho1 = f(v, np.array([-1.0, 1.2, -0.9]))
    np.testing.assert_allclose(
        rho1,
        attraction(v, [-1.0, 1.2, -0.9], 0.05)
        + wall_repulsion(v, [1, 1, 0], 1.0, ZETA, DELTA)
        + cylinder_repulsion(v, [-0.6, 0.6], 0.045, ZETA, DELTA),
        atol=1e-12,
    )


def test_vectorised_field_equals_sum_of_scalar_terms(rng):
    c = rng.normal(size=(4, 3))
    d = rng.normal(size=4)
    o = rng.uniform(-1, 1, (5, 2))
    r = rng.uniform(0.02, 0.2, 5)
    norms = np.linalg.norm(c, axis=1)
    f = NavigationField(c / norms[:, None], d / norms, o, r, eta=0.1, zeta=ZETA, delta=DELTA)
    for _ in range(50):
        v, p_des = rng.uniform(-1.5, 1.5, 3), rng.uniform(-1.5, 1.5, 3)
        expect = attraction(v, p_des, 0.1)
        expect = expect + sum(wall_repulsion(v, ci, di, ZETA, DELTA) for ci, di in zip(c, d))
        expect = expect + sum(cylinder_repulsion(v, oi, ri, ZETA, DELTA) for oi, ri in zip(o, r))
        np.testing.assert_allclose(f(v, p_des), expect, atol=1e-12)


def test_rest_point_of_an_inadmissible_request_is_at_distance_delta():
    # Scenario 1: p_des = (-1, -1, -1.2) beyond the wall.  On the wall normal through p_des the
    # attraction is -c_hat (||p_des - v|| > eta) and the repulsion (zeta - s)/(zeta - delta) c_hat
    # cancels it exactly at s = delta: v* = p_des + (delta - s(p_des)) c_hat with
    # s(p_des) = (-1 - 1 + 1)/sqrt(2) = -1/sqrt(2).
    c_hat = np.array([1, 1, 0]) / math.sqrt(2)
    p_des = np.array([-1.0, -1.0, -1.2])
    v_star = p_des + (DELTA + 1 / math.sqrt(2)) * c_hat
    np.testing.assert_allclose(v_star[:2], [-0.21716, -0.21716], atol=1e-5)
    f = field(cylinders=False)
    np.testing.assert_allclose(f(v_star, p_des), 0.0, atol=1e-12)
    # Closer to the wall the field pushes back out; farther it pulls in.
    assert f(v_star - 0.01 * c_hat, p_des) @ c_hat > 0
    assert f(v_star + 0.01 * c_hat, p_des) @ c_hat < 0


def test_circulation_breaks_the_dead_end_behind_a_cylinder():
    # Request straight behind the cylinder along -x: without circulation, the field at the
    # point where repulsion cancels attraction is zero (a dead end); with it, it turns.
    o = np.array([-0.6, 0.6])
    p_des = np.array([-1.5, 0.6, -0.9])
    # on the ray from the centre towards +x at phi = delta + r the repulsion is (1, 0, 0)
    v = np.array([o[0] + DELTA + 0.045, o[1], -0.9])
    plain = field(0.0, walls=False)
    np.testing.assert_allclose(plain(v, p_des), 0.0, atol=1e-12)
    turning = field(1.0, walls=False)
    rho = turning(v, p_des)
    # tangential: weight 1 * push 1 * t = (0, 1, 0) (ties counter-clockwise)
    np.testing.assert_allclose(rho, [0.0, 1.0, 0.0], atol=1e-12)
    # Moving away from the obstacle there is no circulation.
    _, _, _, circ = turning.components(v, np.array([0.5, 0.6, -0.9]))
    np.testing.assert_allclose(circ, 0.0, atol=1e-12)
    # The sign follows the side of the request.
    _, _, _, circ = turning.components(v, np.array([-1.5, 0.5, -0.9]))
    assert circ[1] < 0


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="zeta > delta"):
        NavigationField(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.zeros(0), eta=0.1, zeta=0.4, delta=0.4)
    with pytest.raises(ValueError, match="eta"):
        NavigationField(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.zeros(0), eta=0.0, zeta=0.5, delta=0.4)
