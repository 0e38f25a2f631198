"""Input delay as states (sysid.identification.delay): Markov parameters, DC gain, stability, alignment."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.identification.delay import augment, shift_segment
from sysid.identification.realization import c2d_zoh

DT = 0.01


@pytest.fixture(scope="module")
def plant():
    # one axis with position and velocity references: v' = 6 (r - p) + 4 (r_v - v)
    A = np.array([[0.0, 1.0], [-6.0, -4.0]])
    B = np.array([[0.0, 0.0], [6.0, 4.0]])
    C = np.array([[1.0, 0.0]])
    Ad, Bd = c2d_zoh(A, B, DT)
    return A, B, C, Ad, Bd


def markov(A, B, C, k):
    out, M = [], B
    for _ in range(k):
        out.append(C @ M)
        M = A @ M
    return np.array(out)


@pytest.mark.parametrize("delays", [(3, 3), (0, 2), (4, 0)])
def test_discrete_markov_parameters_are_the_plant_shifted(plant, delays):
    A, B, C, Ad, Bd = plant
    D = np.zeros((1, 2))
    A2, B2, Ac2, Bc2, C2, D2 = augment(Ad, Bd, A, B, C, D, delays, DT)
    assert A2.shape == (2 + sum(delays),) * 2
    h = markov(A2, B2, C2, 30)
    h0 = markov(Ad, Bd, C, 30)
    for j, d in enumerate(delays):
        np.testing.assert_allclose(h[:d, 0, j], 0.0, atol=0)
        np.testing.assert_allclose(h[d:, 0, j], h0[: 30 - d, 0, j], atol=1e-14)


def test_continuous_lag_chain_keeps_dc_gain_and_is_hurwitz(plant):
    A, B, C, Ad, Bd = plant
    D = np.zeros((1, 2))
    _, _, Ac2, Bc2, C2, _ = augment(Ad, Bd, A, B, C, D, (3, 3), DT)
    G0 = -C @ np.linalg.solve(A, B)
    G = -C2 @ np.linalg.solve(Ac2, Bc2)
    np.testing.assert_allclose(G, G0, atol=1e-12)
    assert np.max(np.linalg.eigvals(Ac2).real) < 0
    # mean delay 3 dt: with G_aug(s) = G(s) / (1 + s dt)^3, G_aug'(0) = G'(0) - 3 dt G(0),
    # and C A^-2 B = -G'(0)
    n = Ac2.shape[0]
    dG = C2 @ np.linalg.solve(Ac2, np.linalg.solve(Ac2, Bc2))
    dG0 = C @ np.linalg.solve(A, np.linalg.solve(A, B))
    np.testing.assert_allclose(dG - dG0, 3 * DT * G0, atol=1e-10)
    assert n == 8


def test_feedthrough_of_a_delayed_input_moves_to_the_last_delay_state(plant):
    A, B, C, Ad, Bd = plant
    D = np.array([[0.5, 0.0]])
    A2, B2, _, _, C2, D2 = augment(Ad, Bd, A, B, C, D, (2, 0), DT)
    assert D2[0, 0] == 0.0 and D2[0, 1] == 0.0
    h = markov(A2, B2, C2, 4)
    assert h[1, 0, 0] == pytest.approx(0.5)  # u[k-2] reaches y[k] through D


def test_shift_segment_aligns_delayed_inputs(rng):
    u = rng.normal(size=(50, 2))
    y = rng.normal(size=(50, 1))
    us, ys = shift_segment(u, y, (3, 1))
    assert us.shape == (47, 2) and ys.shape == (47, 1)
    np.testing.assert_array_equal(ys, y[3:])
    np.testing.assert_array_equal(us[:, 0], u[0:47, 0])  # u_0[k - 3] beside y[k]
    np.testing.assert_array_equal(us[:, 1], u[2:49, 1])  # u_1[k - 1]
