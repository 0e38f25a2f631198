"""Cheap candidate scoring (issue 28 item 3): the held-out fit from one recursion per mode."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.identification.bdx0 import fitted_response
from sysid.identification.order import heldout_fit, nrmse_fit


def _system(rng, n, m, p, rho=0.97, complex_modes=True):
    while True:
        A = rng.normal(size=(n, n))
        A *= rho / np.max(np.abs(np.linalg.eigvals(A)))
        if np.iscomplex(np.linalg.eigvals(A)).any() == complex_modes:
            break
    return A, rng.normal(size=(n, m)), rng.normal(size=(p, n))


def _simulate(A, B, C, D, c, u, x0):
    x, y = np.array(x0, float), np.empty((u.shape[0], C.shape[0]))
    for k in range(u.shape[0]):
        y[k] = C @ x + D @ u[k] + c
        x = A @ x + B @ u[k]
    return y


@pytest.mark.parametrize("n, m, p, N, rho, cplx", [
    (3, 1, 1, 3000, 0.97, True),     # a complex pair and a real mode
    (4, 2, 1, 2500, 0.995, True),    # slow modes, two inputs
    (3, 2, 3, 1500, 0.9, False),     # real modes only, three outputs
    (4, 1, 2, 1200, 0.95, True),     # pairs, one input, two outputs
    (5, 3, 2, 1200, 0.95, True),     # pairs and a real mode, three inputs, two outputs
    (2, 1, 1, 40, 0.999, True),      # shorter than the free response's decay
    (2, 1, 1, 800, 1.002, True),     # unstable (scored as identified when enforcement is off)
])
def test_the_heldout_fit_is_that_of_the_fitted_response(rng, n, m, p, N, rho, cplx):
    A, B, C = _system(rng, n, m, p, rho, cplx)
    D, c = rng.normal(size=(p, m)), rng.normal(size=p)
    u = np.cumsum(rng.normal(size=(N, m)), axis=0) * 0.1
    y = _simulate(A, 0.9 * B, C, D, c, u, rng.normal(size=n)) + 0.05 * rng.normal(size=(N, p))
    want = nrmse_fit(y, fitted_response(A, B, C, D, c, u, y)[1])
    got = heldout_fit(A, B, C, D, c, u, y)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # the initial state matters: a model that is exact up to its initial state fits to 100 %
    exact = _simulate(A, B, C, D, c, u, rng.normal(size=n))
    np.testing.assert_allclose(heldout_fit(A, B, C, D, c, u, exact), 100.0, atol=1e-7)


def test_a_zero_mode_and_a_defective_matrix_are_scored_as_the_fitted_response(rng):
    u = rng.normal(size=(500, 1))
    for A in (np.diag([0.0, 0.8]), np.array([[0.9, 1.0], [0.0, 0.9]])):  # a zero pole; a Jordan block
        B, C, D, c = np.array([[1.0], [0.5]]), np.array([[1.0, -0.3]]), np.zeros((1, 1)), np.array([0.2])
        y = _simulate(A, B, C, D, c, u, [1.0, -1.0]) + 0.1 * rng.normal(size=(500, 1))
        np.testing.assert_allclose(heldout_fit(A, B, C, D, c, u, y),
                                   nrmse_fit(y, fitted_response(A, B, C, D, c, u, y)[1]), rtol=0, atol=1e-9)


def test_candidates_scored_without_a_criterion_report_no_aic_choice():
    from sysid.identification.order import Candidate, select_order

    cands = [Candidate(2, 99.0, float("nan"), True), Candidate(3, 99.5, float("nan"), True)]
    n, dec = select_order(cands, tolerance=0.1)
    assert n == 3 and dec["by_aic"] is None
    n, dec = select_order([Candidate(2, 99.0, -3.0, True), Candidate(3, 99.5, float("nan"), True)], tolerance=0.1)
    assert n == 3 and dec["by_aic"] == 2
