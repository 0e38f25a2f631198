"""B, D, offset and initial states by one least-squares problem."""

from __future__ import annotations

import numpy as np
import pytest

import sysid.identification.bdx0 as bdx0
from sysid.identification.bdx0 import estimate_x0_segment, fit_bdx0, simulate_segment
from sysid.identification.model import Matrices, StateSpaceModel
from sysid.identification.realization import c2d_zoh, dc_gain_constraint

DT = 1 / 120


@pytest.fixture
def system(paper_model):
    A, B, C, _ = paper_model
    Ad, Bd = c2d_zoh(A, B, DT)
    return Ad, Bd, C


def _data(system, rng, lengths=(1500, 2600), c=0.3, noise=0.0):
    Ad, Bd, C = system
    model = StateSpaceModel(dt=DT, discrete=Matrices(Ad, Bd, C, np.zeros((3, 3))), continuous=None,
                            y0=np.full(3, c))
    segs, x0s = [], []
    for n in lengths:
        u = np.repeat(rng.normal(size=(n // 150 + 1, 3)), 150, axis=0)[:n]
        x0 = rng.normal(size=6) * 0.1
        y = model.simulate(u, x0) + noise * rng.normal(size=(n, 3))
        segs.append((u, y))
        x0s.append(x0)
    return segs, x0s


@pytest.mark.parametrize("method", ["qr", "normal"])
def test_exact_recovery_without_noise(system, rng, method):
    Ad, Bd, C = system
    segs, x0s = _data(system, rng)
    r = fit_bdx0(Ad, C, segs, chunk=700, method=method)
    np.testing.assert_allclose(r.B, Bd, atol=1e-9)
    np.testing.assert_allclose(r.c, 0.3, atol=1e-9)
    for a, b in zip(r.x0s, x0s):
        np.testing.assert_allclose(a, b, atol=1e-7)


def test_methods_agree_with_noise_and_feedthrough(system, rng):
    Ad, _, C = system
    segs, _ = _data(system, rng, noise=1e-3)
    a = fit_bdx0(Ad, C, segs, method="qr", d_zero=False)
    b = fit_bdx0(Ad, C, segs, method="normal", d_zero=False)
    np.testing.assert_allclose(a.B, b.B, atol=1e-9)
    np.testing.assert_allclose(a.D, b.D, atol=1e-9)
    np.testing.assert_allclose(a.c, b.c, atol=1e-9)


@pytest.mark.parametrize("method", ["qr", "normal"])
def test_linear_constraint_holds(system, rng, method):
    Ad, _, C = system
    segs, _ = _data(system, rng, noise=1e-3)
    r = fit_bdx0(Ad, C, segs, method=method, constraints=[dc_gain_constraint(Ad, C, np.eye(3), with_d=False)])
    np.testing.assert_allclose(C @ np.linalg.solve(np.eye(6) - Ad, r.B), np.eye(3), atol=1e-10)


def test_state_loop_fallback_matches_modal_path(system, rng, monkeypatch):
    Ad, _, C = system
    segs, _ = _data(system, rng, lengths=(400,), noise=1e-3)
    ref = fit_bdx0(Ad, C, segs, method="qr")
    real_init = bdx0._Modal.__init__

    def no_modal(self, A, C):
        real_init(self, A, C)
        self.ok = False

    monkeypatch.setattr(bdx0._Modal, "__init__", no_modal)
    alt = fit_bdx0(Ad, C, segs, method="auto")
    np.testing.assert_allclose(alt.B, ref.B, atol=1e-9)


def test_simulate_and_x0_agree_with_the_model(system, rng):
    Ad, Bd, C = system
    segs, x0s = _data(system, rng, lengths=(900,))
    u, y = segs[0]
    D = np.zeros((3, 3))
    np.testing.assert_allclose(simulate_segment(Ad, Bd, C, D, np.full(3, 0.3), u, x0s[0], chunk=333), y, atol=1e-10)
    np.testing.assert_allclose(estimate_x0_segment(Ad, Bd, C, D, np.full(3, 0.3), u, y, chunk=250), x0s[0],
                               atol=1e-8)


@pytest.mark.parametrize("d_zero", [True, False])
def test_block_gram_equals_the_gram_of_the_regressors(rng, d_zero):
    # real modes of either sign, two complex pairs; segments shorter than a block, not a whole
    # number of blocks, chunks shorter than a block and not a multiple of it
    Ar = np.zeros((6, 6))
    Ar[0, 0], Ar[1, 1] = 0.95, -0.5
    for k, z in ((2, 0.99 * np.exp(0.1j)), (4, 0.9 * np.exp(-0.7j))):
        Ar[k : k + 2, k : k + 2] = [[z.real, -z.imag], [z.imag, z.real]]
    T = rng.normal(size=(6, 6))
    A, C = T @ Ar @ np.linalg.inv(T), rng.normal(size=(3, 6))
    modal = bdx0._Modal(A, C)
    assert modal.ok
    offs, q = bdx0._layout(6, 3, 3, d_zero, True)
    for length, chunk in ((5, 100), (bdx0.BLOCK, 100), (2 * bdx0.BLOCK + 1, bdx0.BLOCK), (1000, 700), (1000, 7)):
        u, y = rng.normal(size=(length, 3)) + 1.0, rng.normal(size=(length, 3)) - 1.0
        G = bdx0._segment_gram(modal, u, y, offs, 6, q, 3, 3, d_zero, True, chunk)
        Phi = np.vstack(list(bdx0._chunks(modal, u, y, offs, 6, q, 3, 3, d_zero, True, chunk)))
        ref = Phi.T @ Phi
        assert np.abs(G - ref).max() <= 1e-13 * np.abs(ref).max(), (length, chunk)
