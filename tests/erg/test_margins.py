"""Gamma and V of walls and cylinders: hand-computed values, tightness, vectorised = scalar."""

from __future__ import annotations

import math

import numpy as np
import pytest

from erg.margins import Margins, cylinder_gamma, lyapunov_value, wall_gamma

C6 = np.hstack([np.eye(3), np.zeros((3, 3))])


def diag_P(px, py, pz=1.0):
    return np.diag([px, py, pz, 1.0, 1.0, 1.0])


def test_wall_gamma_hand_computed_with_normalised_normal():
    # Paper wall px + py + 1 >= 0, p_bar = (0, 0, -1.2): c_hat = (1, 1, 0)/sqrt(2),
    # s = 1/sqrt(2); P = diag(2, 2, ...) -> c_x^T P^-1 c_x = (1/2 + 1/2)/2 = 1/2;
    # Gamma = s^2 / (1/2) = (1/2) / (1/2) = 1.
    P = diag_P(2.0, 2.0)
    assert wall_gamma([0, 0, -1.2], [1, 1, 0], 1.0, P, C6) == pytest.approx(1.0, rel=1e-12)
    # The same wall written as c = (2, 2, 0), d = 2 gives the same Gamma (normalised c).
    # c = (2, 2, 0), d = 1 is the wall px + py + 1/2 >= 0: s = 1/(2 sqrt 2), Gamma = (1/8)/(1/2) = 1/4.
    assert wall_gamma([0, 0, -1.2], [2, 2, 0], 2.0, P, C6) == pytest.approx(1.0, rel=1e-12)
    assert wall_gamma([0, 0, -1.2], [2, 2, 0], 1.0, P, C6) == pytest.approx(0.25, rel=1e-12)


def test_wall_gamma_negative_when_equilibrium_inadmissible():
    # Gamma = s |s| / (c_x^T P^-1 c_x): the signed square, <= 0 unless the equilibrium is strictly
    # inside (the proof's side condition: a state resting at an inadmissible equilibrium has V = 0).
    P = diag_P(2.0, 2.0)
    # p_bar = (-1, -1): s = (c . p + d) / ||c|| = -1/sqrt(2); c_x^T P^-1 c_x = 1/2 -> Gamma = -1
    assert wall_gamma([-1, -1, -1.2], [1, 1, 0], 1.0, P, C6) == pytest.approx(-1.0, rel=1e-12)
    assert wall_gamma([-0.5, -0.5, -1.2], [1, 1, 0], 1.0, P, C6) == 0.0  # on the wall


def test_wall_gamma_is_tight():
    # The level set {V <= Gamma} touches the wall: the minimiser of c_hat . p over it,
    # e* = -sqrt(Gamma) P^-1 c_x / sqrt(c_x^T P^-1 c_x), lands exactly on the wall.
    rng = np.random.default_rng(1)
    L = rng.normal(size=(6, 6))
    P = L @ L.T + 0.5 * np.eye(6)
    c, d = np.array([0.3, -1.0, 0.2]), 0.7
    p_bar = np.array([0.1, 0.2, -1.0])
    g = wall_gamma(p_bar, c, d, P, C6)
    c_x = C6.T @ (c / np.linalg.norm(c))
    Pinv_c = np.linalg.solve(P, c_x)
    e_star = -math.sqrt(g) * Pinv_c / math.sqrt(c_x @ Pinv_c)
    assert e_star @ P @ e_star == pytest.approx(g, rel=1e-10)
    p = p_bar + C6 @ e_star
    assert (c @ p + d) / np.linalg.norm(c) == pytest.approx(0.0, abs=1e-12)


def test_cylinder_gamma_hand_computed():
    # Paper obstacle centre (-0.6, 0.6), r = 0.045; p_bar = (0, 0, -0.9):
    # dist = sqrt(0.72), h = dist - r; P = diag(2, 2, ...) -> n^T M n = 1/2; Gamma = 2 h^2.
    P = diag_P(2.0, 2.0)
    h = math.sqrt(0.72) - 0.045
    assert cylinder_gamma([0, 0, -0.9], [-0.6, 0.6], 0.045, P, C6) == pytest.approx(2 * h * h, rel=1e-12)
    # Anisotropic P = diag(1, 4): offset purely along y (n = (0, 1)): n^T M n = 1/4 -> Gamma = 4 h^2;
    # purely along x: n^T M n = 1 -> Gamma = h^2.
    P = diag_P(1.0, 4.0)
    assert cylinder_gamma([0.0, 1.0, 0], [0, 0], 0.2, P, C6) == pytest.approx(4 * 0.8**2, rel=1e-12)
    assert cylinder_gamma([1.0, 0.0, 0], [0, 0], 0.2, P, C6) == pytest.approx(0.8**2, rel=1e-12)
    # Inside the cylinder: negative (the signed square, h = -0.19 along x: -h^2)
    assert cylinder_gamma([0.01, 0.0, 0], [0, 0], 0.2, P, C6) == pytest.approx(-0.19**2, rel=1e-12)


def test_cylinder_gamma_closest_point_is_safe_unlike_the_far_side_point():
    # The authors' far-side boundary point gives (dist + r)^2 instead of (dist - r)^2.
    P = diag_P(2.0, 2.0)
    g = cylinder_gamma([0.5, 0, 0], [0, 0], 0.2, P, C6)
    far = 2 * (0.5 + 0.2) ** 2
    assert g == pytest.approx(2 * 0.3**2)
    assert far / g > 5  # 0.49 / 0.09
    # Every point of the level set {V <= Gamma} stays outside the cylinder.
    rng = np.random.default_rng(2)
    L = rng.normal(size=(6, 6))
    P = L @ L.T + 0.2 * np.eye(6)
    center, r = np.array([0.2, -0.1]), 0.3
    p_bar = np.array([0.9, 0.4, -1.0])
    g = cylinder_gamma(p_bar, center, r, P, C6)
    u = rng.normal(size=(20000, 6))
    Lc = np.linalg.cholesky(np.linalg.inv(P))
    e = (u / np.linalg.norm(u, axis=1, keepdims=True)) @ Lc.T * math.sqrt(g)  # e^T P e = g
    np.testing.assert_allclose(np.einsum("ki,ij,kj->k", e, P, e), g, rtol=1e-9)
    dist = np.linalg.norm((p_bar + e @ C6.T)[:, :2] - center, axis=1)
    assert dist.min() >= r - 1e-9


def test_lyapunov_value_hand_computed():
    # e = (1, 2, 0, 0, 0, 0), P = diag(2, 3, ...) -> V = 2 + 12 = 14
    assert lyapunov_value([1, 2, 0, 0, 0, 0], np.zeros(6), diag_P(2.0, 3.0)) == pytest.approx(14.0)


@pytest.fixture
def geofence(paper_model, rng):
    A, B, C, _ = paper_model
    walls = [(rng.normal(size=3), rng.normal()) for _ in range(3)]
    cyls = [(rng.uniform(-1, 1, 2), rng.uniform(0.05, 0.3)) for _ in range(4)]
    Ps = []
    for _ in range(7):
        L = rng.normal(size=(6, 6))
        Ps.append(L @ L.T + 0.1 * np.eye(6))
    E = -np.linalg.solve(A, B)
    e0 = rng.normal(size=6) * 0.01
    offset = rng.normal(size=6) * 0.1
    return C, E, e0, offset, walls, cyls, Ps


def test_vectorised_margins_equal_the_scalar_equations(geofence, rng):
    C, E, e0, offset, walls, cyls, Ps = geofence
    mg = Margins(C, E, e0, offset, walls, cyls, Ps)
    assert mg.names == ("wall0", "wall1", "wall2", "cylinder0", "cylinder1", "cylinder2", "cylinder3")
    for _ in range(50):
        v = rng.uniform(-1.5, 1.5, 3)
        xm = rng.normal(size=6)
        p_bar = C @ (E @ v + e0) + offset[:3]
        np.testing.assert_allclose(mg.equilibrium_position(v), p_bar, atol=1e-12)
        expect = [wall_gamma(p_bar, c, d, P, C) for (c, d), P in zip(walls, Ps[:3])]
        expect += [cylinder_gamma(p_bar, o, r, P, C) for (o, r), P in zip(cyls, Ps[3:])]
        np.testing.assert_allclose(mg.gamma(v), expect, rtol=1e-10, atol=1e-14)
        V = [lyapunov_value(xm, E @ v + e0, P) for P in Ps]
        np.testing.assert_allclose(mg.lyapunov(xm, v), V, rtol=1e-10)
        np.testing.assert_allclose(mg.lyapunov_centered(xm - e0, v), V, rtol=1e-10)


def test_distance_hand_computed():
    mg = Margins(C6, np.vstack([np.eye(3), np.zeros((3, 3))]), np.zeros(6), np.zeros(6),
                 [([1, 1, 0], 1.0)], [([-0.6, 0.6], 0.045)], [np.eye(6), np.eye(6)], ["wall", "pipe"])
    # (0, 0): wall distance 1/sqrt(2); pipe distance sqrt(0.72) - 0.045
    np.testing.assert_allclose(mg.distance([0, 0, -1]), [1 / math.sqrt(2), math.sqrt(0.72) - 0.045])
    # (-1, -1): wall distance -1/sqrt(2) (violated)
    assert mg.distance([-1, -1, -1])[0] == pytest.approx(-1 / math.sqrt(2))
    np.testing.assert_allclose(mg.distance_many([[0, 0, -1], [-1, -1, -1]])[:, 0],
                               [1 / math.sqrt(2), -1 / math.sqrt(2)])


def test_margins_with_only_walls_or_only_cylinders():
    E = np.vstack([np.eye(3), np.zeros((3, 3))])
    only_w = Margins(C6, E, np.zeros(6), np.zeros(6), [([1, 0, 0], 1.0)], [], [np.eye(6)])
    only_c = Margins(C6, E, np.zeros(6), np.zeros(6), [], [([0, 0], 0.5)], [np.eye(6)])
    # wall px + 1 >= 0 at v = 0: s = 1, q = 1 -> Gamma = 1; cylinder at v = (1, 0): h = 0.5 -> 0.25
    np.testing.assert_allclose(only_w.gamma(np.zeros(3)), [1.0])
    np.testing.assert_allclose(only_c.gamma(np.array([1.0, 0, 0])), [0.25])
