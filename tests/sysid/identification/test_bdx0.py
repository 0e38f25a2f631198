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



@pytest.mark.parametrize("N", [1, 15, 16, 17, 701])
def test_a_delayed_model_simulates_by_blocks_as_the_state_recursion(system, rng, N):
    """A delay chain makes ``A`` defective (no modal form): simulation, free response and the
    initial state then run block-wise on the state-space form, and agree with the plain recursion
    whatever the length against the block and chunk sizes (the state carried across chunks)."""
    from sysid.identification.delay import augment

    Ad, Bd, C = system
    D = np.zeros((3, 3))
    A2, B2, _, _, C2, D2 = augment(Ad, Bd, np.zeros_like(Ad), Bd, C, D, [2, 0, 5], DT)
    modal = bdx0._Modal(A2, C2)
    assert not modal.ok
    u, x0 = rng.normal(size=(N, 3)), rng.normal(size=A2.shape[0])
    x, ref, powers, P = x0.copy(), np.empty((N, 3)), np.empty((N, 3, A2.shape[0])), C2.copy()
    for t in range(N):
        ref[t], powers[t] = C2 @ x + D2 @ u[t] + 0.3, P
        x, P = A2 @ x + B2 @ u[t], P @ A2
    scale = np.max(np.abs(ref))
    np.testing.assert_allclose(simulate_segment(A2, B2, C2, D2, np.full(3, 0.3), u, x0, chunk=300), ref,
                               rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(modal.free_response(0, N), powers, rtol=0, atol=1e-12)
    assert modal.free_response(3, 0).shape == (0, 3, A2.shape[0])
    y0, x_end = modal.forced_output(u[:0], B2, x0)
    assert y0.shape == (0, 3) and np.array_equal(x_end, x0)
    if N > 20:
        np.testing.assert_allclose(modal.free_response(7, N - 7), powers[7:], rtol=0, atol=1e-12)
        np.testing.assert_allclose(estimate_x0_segment(A2, B2, C2, D2, np.full(3, 0.3), u, ref, chunk=250), x0,
                                   rtol=0, atol=1e-8)

def _mixed_modes(rng):
    """A 6-state (A, C) with real modes of either sign and two complex pairs, in a random basis."""
    Ar = np.zeros((6, 6))
    Ar[0, 0], Ar[1, 1] = 0.95, -0.5
    for k, z in ((2, 0.99 * np.exp(0.1j)), (4, 0.9 * np.exp(-0.7j))):
        Ar[k : k + 2, k : k + 2] = [[z.real, -z.imag], [z.imag, z.real]]
    T = rng.normal(size=(6, 6))
    A, C = T @ Ar @ np.linalg.inv(T), rng.normal(size=(3, 6))
    modal = bdx0._Modal(A, C)
    assert modal.ok
    return modal


def _regressor_gram(modal, u, y, offs, q, d_zero, chunk):
    Phi = np.vstack(list(bdx0._chunks(modal, u, y, offs, 6, q, 3, 3, d_zero, True, chunk)))
    return Phi.T @ Phi


@pytest.mark.parametrize("d_zero", [True, False])
def test_block_gram_equals_the_gram_of_the_regressors(rng, d_zero):
    # segments shorter than a block, not a whole number of blocks, chunks shorter than a block and
    # not a multiple of it; short segments take the per-sample vectors, long ones the blocks
    modal = _mixed_modes(rng)
    offs, q = bdx0._layout(6, 3, 3, d_zero, True)
    for length, chunk in ((5, 100), (bdx0.BLOCK, 100), (2 * bdx0.BLOCK + 1, bdx0.BLOCK), (1000, 700), (1000, 7),
                          (bdx0.SHORT + 1, 700), (2 * bdx0.SHORT + 37, 2 * bdx0.SHORT + 37), (2 * bdx0.SHORT + 5, 7)):
        u, y = rng.normal(size=(length, 3)) + 1.0, rng.normal(size=(length, 3)) - 1.0
        G = bdx0._segment_gram(modal, u, y, offs, 6, q, 3, 3, d_zero, True, chunk)
        ref = _regressor_gram(modal, u, y, offs, q, d_zero, chunk)
        assert np.abs(G - ref).max() <= 1e-13 * np.abs(ref).max(), (length, chunk)
        if length <= 1000:  # the blocks on a short segment: the same Gram matrix
            V = bdx0._block_gram(modal, u, y, chunk)
            np.testing.assert_allclose(V, bdx0._sample_grams(modal, [(u, y)])[0], rtol=0,
                                       atol=1e-13 * np.abs(V).max())


def test_segment_grams_at_once_are_each_segments_gram(rng):
    # lengths that share a group, that do not (more than 1.5x apart), one longer than SHORT and a
    # budget that splits a group: each Gram matrix is its segment's alone, whatever its neighbours
    modal = _mixed_modes(rng)
    offs, q = bdx0._layout(6, 3, 3, True, True)
    lengths = [300, 40, 310, 3, 299, 900, bdx0.SHORT + 50, 41, 305]
    segs = [(rng.normal(size=(k, 3)) + 1.0, rng.normal(size=(k, 3)) - 1.0) for k in lengths]
    groups = bdx0._length_groups(lengths, 700)
    assert sorted(j for g in groups for j in g) == [j for j, k in enumerate(lengths) if k <= bdx0.SHORT]
    assert all(max(lengths[j] for j in g) <= 1.5 * min(lengths[j] for j in g) for g in groups)
    assert all(len(g) * max(lengths[j] for j in g) <= 700 for g in groups if len(g) > 1)
    assert any(len(g) > 1 for g in groups)
    G = bdx0._segment_grams(modal, segs, offs, 6, q, 3, 3, True, True, 700)
    per_output = bdx0._segment_grams(modal, segs, offs, 6, q, 3, 3, True, True, 700, per_output=True)
    for s, (u, y) in enumerate(segs):
        ref = _regressor_gram(modal, u, y, offs, q, True, 700)
        assert np.abs(G[s] - ref).max() <= 1e-13 * np.abs(ref).max(), lengths[s]
        np.testing.assert_allclose(per_output[s].sum(axis=0), G[s], rtol=0, atol=1e-13 * np.abs(ref).max())


def _model_with_poles(rng, poles):
    """(A, C) with the given discrete poles (a complex value stands for its conjugate pair too), one output."""
    blocks = []
    for z in poles:
        blocks.append(np.array([[z.real, -z.imag], [z.imag, z.real]]) if np.iscomplex(z) else np.array([[z.real]]))
    n = sum(b.shape[0] for b in blocks)
    J = np.zeros((n, n))
    o = 0
    for b in blocks:
        J[o : o + b.shape[0], o : o + b.shape[0]] = b
        o += b.shape[0]
    T = rng.normal(size=(n, n)) + 2 * np.eye(n)
    return T @ J @ np.linalg.inv(T), rng.normal(size=(1, n))


@pytest.mark.parametrize("d_zero, intercept", [(True, True), (False, False)])
def test_several_models_in_one_pass_are_each_models_fit(rng, d_zero, intercept):
    """fit_bdx0_each (the delay search's orders on one fold) gives every model fit_bdx0's solution: short
    pieces (per-sample vectors) and a long segment (blocks) together; a defective A (no modal form) is
    fitted alone."""
    models = [_model_with_poles(rng, [0.99, 0.95]), _model_with_poles(rng, [0.97 + 0.05j, 0.9]),
              _model_with_poles(rng, [0.98 + 0.02j, 0.96 + 0.1j]),
              (np.array([[0.9, 1.0], [0.0, 0.9]]), np.array([[1.0, 0.5]]))]  # a Jordan block
    lengths = [150, 170, 400, bdx0.SHORT + 300]
    segs = [(rng.normal(size=(k, 2)), rng.normal(size=(k, 1))) for k in lengths]
    out = bdx0.fit_bdx0_each(models, segs, d_zero=d_zero, intercept=intercept)
    assert len(out) == len(models)
    for (A, C), r in zip(models, out):
        ref = fit_bdx0(A, C, segs, d_zero=d_zero, intercept=intercept)
        scale = np.abs(ref.B).max()
        np.testing.assert_allclose(r.B, ref.B, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(r.D, ref.D, rtol=0, atol=1e-9 * max(1.0, np.abs(ref.D).max()))
        np.testing.assert_allclose(r.c, ref.c, rtol=0, atol=1e-9)
        for x, xr in zip(r.x0s, ref.x0s):
            np.testing.assert_allclose(x, xr, rtol=0, atol=1e-9 * max(1.0, np.abs(xr).max()))
