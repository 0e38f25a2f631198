"""Sampling, inverse ZOH, basis, stability enforcement, Kalman gain, constraints."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg

from sysid.errors import IdentificationError
from sysid.identification import realization
from sysid.identification.realization import (
    c2d_zoh,
    cb_zero_constraint,
    d2c_zoh,
    dc_gain_constraint,
    derivative_basis,
    enforce_stability,
    kalman_gain,
    transform,
)

DT = 1 / 120


def test_inverse_zoh_round_trip(paper_model):
    A, B, C, D = paper_model
    Ad, Bd = c2d_zoh(A, B, DT)
    Ac, Bc = d2c_zoh(Ad, Bd, DT)
    np.testing.assert_allclose(Ac, A, atol=1e-9)
    np.testing.assert_allclose(Bc, B, atol=1e-9)


def _logm_d2c(Ad, Bd, dt):
    """The definition: the logarithm of the augmented matrix, by scipy's logm."""
    n, m = Bd.shape
    M = np.eye(n + m)
    M[:n, :n], M[:n, n:] = Ad, Bd
    L = scipy.linalg.logm(M).real / dt
    return L[:n, :n], L[:n, n:]


@pytest.mark.parametrize("spread", [1.0, 30.0, 300.0])
def test_inverse_zoh_through_eigenvectors_equals_the_matrix_logarithm(rng, spread):
    # modes as identified at 120 Hz (pairs, a slow and a fast real one), in bases of growing
    # eigenvector condition number up to the eigenvector route's limit
    s = np.array([-1 + 2j, -1 - 2j, -3 + 5j, -3 - 5j, -0.5, -8.0])
    for _ in range(10):
        U, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        W, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        T = U @ np.diag(np.logspace(0, np.log10(spread), 6)) @ W
        Acs = np.zeros((6, 6))
        Acs[:2, :2] = [[-1, -2], [2, -1]]
        Acs[2:4, 2:4] = [[-3, -5], [5, -3]]
        Acs[4, 4], Acs[5, 5] = s[4].real, s[5].real
        Ad, Bd = c2d_zoh(T @ Acs @ np.linalg.inv(T), rng.normal(size=(6, 3)), DT)
        assert np.linalg.cond(np.linalg.eig(Ad)[1]) < realization.EIGENVECTOR_CONDITION
        Ac, Bc = d2c_zoh(Ad, Bd, DT)
        Ac_ref, Bc_ref = _logm_d2c(Ad, Bd, DT)
        assert np.abs(Ac - Ac_ref).max() <= 1e-12 * np.abs(Ac_ref).max()
        assert np.abs(Bc - Bc_ref).max() <= 1e-12 * np.abs(Bc_ref).max()


def test_inverse_zoh_of_a_defective_matrix_takes_the_matrix_logarithm():
    # a double integrator-like Jordan block (one eigenvector): the logarithm is still exact
    A = np.array([[-2.0, 1.0], [0.0, -2.0]])
    Ad, Bd = c2d_zoh(A, np.array([[0.0], [1.0]]), DT)
    Ac, Bc = d2c_zoh(Ad, Bd, DT)
    np.testing.assert_allclose(Ac, A, atol=1e-9)
    np.testing.assert_allclose(Bc, [[0.0], [1.0]], atol=1e-9)
    np.testing.assert_allclose(np.hstack([Ac, Bc]), np.hstack(_logm_d2c(Ad, Bd, DT)), atol=1e-12)


def test_inverse_zoh_refuses_negative_real_eigenvalue():
    Ad = np.diag([0.9, -0.5])
    with pytest.raises(IdentificationError, match="-0.5.*no real logarithm") as err:
        d2c_zoh(Ad, np.ones((2, 1)), DT, source="axis x")
    assert "axis x" in str(err.value)


def test_derivative_basis_gives_position_velocity(paper_model, rng):
    A, B, C, _ = paper_model
    S = rng.normal(size=(6, 6)) + 3 * np.eye(6)
    As, Bs, Cs = S @ A @ np.linalg.inv(S), S @ B, C @ np.linalg.inv(S)
    T, labels = derivative_basis(As, Cs)
    A2, B2, C2 = transform(As, Bs, Cs, T)
    np.testing.assert_allclose(C2, np.hstack([np.eye(3), np.zeros((3, 3))]), atol=1e-9)
    assert labels == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2)]
    # d/dt position = velocity block + CB u, i.e. A2[:3] = [0 I]
    np.testing.assert_allclose(A2[:3], np.hstack([np.zeros((3, 3)), np.eye(3)]), atol=1e-9)
    np.testing.assert_allclose(C2 @ B2, C @ B, atol=1e-9)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A2)), np.sort_complex(np.linalg.eigvals(A)),
                               atol=1e-9)


def test_enforce_stability_reflects_only_unstable_modes():
    A = np.diag([1.02, 0.5, 0.9])
    A2, rep = enforce_stability(A)
    lam = np.sort(np.linalg.eigvals(A2).real)
    np.testing.assert_allclose(lam, np.sort([1 / 1.02, 0.5, 0.9]), atol=1e-12)
    assert rep["changed"] and rep["before"] == [[1.02, 0.0]]
    A3, rep = enforce_stability(np.diag([0.5, 0.2]))
    assert not rep["changed"]
    np.testing.assert_array_equal(A3, np.diag([0.5, 0.2]))


def test_kalman_gain_matches_python_control(paper_model, rng):
    A, B, C, _ = paper_model
    Ad, _ = c2d_zoh(A, B, DT)
    Q = np.diag([1e-8] * 3 + [1e-6] * 3)
    R = 1e-6 * np.eye(3)
    cov = np.block([[Q, np.zeros((6, 3))], [np.zeros((3, 6)), R]])
    K, Re = kalman_gain(Ad, C, cov)
    # python-control's dlqe: predictor x[k+1] = A x + B u + L (y - C x), P the prediction covariance
    L, P, _ = control.dlqe(Ad, np.eye(6), C, Q, R)
    np.testing.assert_allclose(K, L, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(Re, C @ P @ C.T + R, rtol=1e-6)
    assert np.all(np.abs(np.linalg.eigvals(Ad - K @ C)) < 1)


def test_kalman_gain_by_doubling_solves_the_filter_riccati_equation(paper_model, rng):
    # joint process/measurement covariances as the subspace step estimates them (cross terms, scales
    # 1e-10 to 1e-4): the doubling solution is scipy's Schur-vector one, with a smaller residual
    A, B, C, _ = paper_model
    Ad, _ = c2d_zoh(A, B, DT)
    for k in range(20):
        M = rng.normal(size=(9, 9)) * np.r_[np.full(6, 10 ** rng.uniform(-5, -2)), np.full(3, 10 ** rng.uniform(-4, -2))]
        cov = M @ M.T
        Q, S, R = cov[:6, :6], cov[:6, 6:], cov[6:, 6:]
        P = realization._filter_riccati_doubling(Ad, C, Q, R, S)
        ref = scipy.linalg.solve_discrete_are(Ad.T, C.T, Q, R, s=S)
        assert P is not None
        np.testing.assert_allclose(P, ref, rtol=0, atol=1e-8 * np.abs(ref).max())
        G = Ad @ P @ C.T + S
        residual = Ad @ P @ Ad.T - P - G @ np.linalg.solve(R + C @ P @ C.T, G.T) + Q
        assert np.abs(residual).max() <= 1e-12 * np.abs(P).max()
    # an unobservable unstable mode has no stabilising solution: refused (scipy decides)
    assert realization._filter_riccati_doubling(np.diag([1.2, 0.5]), np.array([[0.0, 1.0]]), np.eye(2),
                                                np.eye(1), np.zeros((2, 1))) is None


def test_dc_gain_and_cb_constraints_are_the_intended_linear_maps(paper_model, rng):
    A, B, C, _ = paper_model
    Ad, Bd = c2d_zoh(A, B, DT)
    EB, ED, f = dc_gain_constraint(Ad, C, np.eye(3), with_d=False)
    G = C @ np.linalg.solve(np.eye(6) - Ad, Bd)
    np.testing.assert_allclose(EB @ Bd.ravel(), G.ravel(), atol=1e-12)
    np.testing.assert_allclose(G, -C @ np.linalg.solve(A, B), atol=1e-9)
    assert ED is None and np.array_equal(f, np.eye(3).ravel())
    EB, _, f = cb_zero_constraint(A, C, DT, 3)
    np.testing.assert_allclose(EB @ Bd.ravel(), (C @ B).ravel(), atol=1e-9)
    assert not f.any()
