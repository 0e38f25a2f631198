"""Block-Hankel construction and its triangular factor (streaming QR, structured correlation)."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from sysid.identification.hankel import (
    SegmentFactors,
    StreamingR,
    block_hankel,
    hankel_factor,
    hankel_gram,
    hankel_r,
    hankel_windows,
    n_windows,
)


def _segs(rng, lengths=(40, 75, 9), m=2, p=3):
    return [(rng.normal(size=(n, m)), rng.normal(size=(n, p))) for n in lengths]


def test_block_hankel_layout(rng):
    u, y = rng.normal(size=(12, 2)), rng.normal(size=(12, 1))
    H = block_hankel([(u, y)], 3)
    assert H.shape == (2 * 3 * 3, 12 - 6 + 1)
    j = 4
    np.testing.assert_array_equal(H[:12, j], u[j : j + 6].ravel())  # [u_j; u_j+1; ...]
    np.testing.assert_array_equal(H[12:, j], y[j : j + 6, 0])
    Hc = block_hankel([(u, y)], 3, constant=True)
    np.testing.assert_array_equal(Hc[12], 1.0)
    np.testing.assert_array_equal(np.delete(Hc, 12, axis=0), H)


def test_segments_are_stacked_column_wise_never_joined(rng):
    segs = _segs(rng)
    H = block_hankel(segs, 4)
    assert H.shape[1] == sum(n_windows(len(u), 4) for u, _ in segs) == (40 - 7) + (75 - 7) + (9 - 7)
    # no column mixes samples of two segments
    u0, y0 = segs[0]
    last = H[:, n_windows(40, 4) - 1]
    np.testing.assert_array_equal(last[:16], u0[-8:].ravel())
    first_of_next = H[:, n_windows(40, 4)]
    np.testing.assert_array_equal(first_of_next[:16], segs[1][0][:8].ravel())


def test_streaming_r_equals_qr_of_whole_matrix(rng):
    M = rng.normal(size=(500, 7))
    acc = StreamingR(7)
    for k in range(0, 500, 33):
        acc.add(M[k : k + 33])
    R = acc.factor()
    np.testing.assert_allclose(R.T @ R, M.T @ M, atol=1e-10)
    assert np.allclose(np.tril(R, -1), 0) and acc.rows == 500
    R_ref = np.linalg.qr(M, mode="r")
    np.testing.assert_allclose(np.abs(R), np.abs(R_ref), atol=1e-10)


@pytest.mark.parametrize("lengths", [(40, 75, 9), (40, 300, 9)])  # 300: lagged correlations, the others direct
@pytest.mark.parametrize("constant", [False, True])
def test_factor_methods_agree_with_definition(rng, constant, lengths):
    segs = _segs(rng, lengths)
    H = block_hankel(segs, 4, constant=constant)
    J = H.shape[1]
    G, Jg = hankel_gram(segs, 4, chunk=13, constant=constant)
    assert Jg == J
    np.testing.assert_allclose(G, H @ H.T, atol=1e-10)
    for chunk in (5, 1000):
        L, Jr = hankel_r(segs, 4, chunk=chunk, constant=constant)
        assert Jr == J and np.allclose(np.triu(L, 1), 0)
        np.testing.assert_allclose(L @ L.T, H @ H.T / J, atol=1e-12)
    for method in ("qr", "correlation"):
        L, _, used = hankel_factor(segs, 4, method=method, constant=constant)
        assert used == method
        np.testing.assert_allclose(L @ L.T, H @ H.T / J, atol=1e-10)


def test_correlation_falls_back_to_qr_when_not_positive_definite(rng):
    u = np.ones((300, 1))  # rank-deficient input rows
    y = rng.normal(size=(300, 1))
    L, _, used = hankel_factor([(u, y)], 5, method="correlation")
    assert used == "qr"
    H = block_hankel([(u, y)], 5)
    np.testing.assert_allclose(L @ L.T, H @ H.T / H.shape[1], atol=1e-12)


def test_memory_bounded_by_hankel_height_not_samples(rng):
    N = 200_000
    u, y = rng.normal(size=(N, 1)), rng.normal(size=(N, 1))
    height = 4 * 6
    tracemalloc.start()
    hankel_r([(u, y)], 6, chunk=2000)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    # a few chunk-sized blocks, nothing proportional to N x height (38 MB here)
    assert peak < 10 * 2000 * height * 8
    tracemalloc.start()
    hankel_gram([(u, y)], 6, chunk=2000)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 4 * N * 2 * 8 + 10 * 2000 * height * 8  # the (N, m+p) samples themselves, copied once


def test_hankel_windows_slices(rng):
    u, y = rng.normal(size=(30, 2)), rng.normal(size=(30, 2))
    full = hankel_windows(u, y, 3)
    np.testing.assert_array_equal(hankel_windows(u, y, 3, 5, 11), full[5:11])
    assert hankel_windows(u[:5], y[:5], 3).shape == (0, 24)


def test_delayed_hankel_factor_is_the_factor_of_the_shifted_data(rng):
    """One extended factorization per segment gives every delay's Hankel factor (L L^T equal)."""
    from sysid.identification.delay import shift_segment
    from sysid.identification.hankel import DelayedHankel, block_hankel

    i, top = 4, 3
    segs = [(rng.normal(size=(60, 2)), rng.normal(size=(60, 1))) for _ in range(2)]
    hk = DelayedHankel(i, 2, 1, top, constant=True)
    R, J = hk.combine([hk.segment_factor(u, y, chunk=7) for u, y in segs])
    for d in range(top + 1):
        L = hk.factor(R, J, d)
        # the same windows: the shifted data trimmed so that every delay sees N - 2i - top + 1 of them
        trimmed = [shift_segment(u, y, [d, d]) for u, y in segs]
        trimmed = [(u[top - d :], y[top - d :]) for u, y in trimmed]
        H = block_hankel(trimmed, i, constant=True)
        assert H.shape[1] == J
        np.testing.assert_allclose(L @ L.T, H @ H.T / J, atol=1e-10)
        assert np.allclose(L, np.tril(L))


@pytest.mark.parametrize("method", ["qr", "correlation"])
def test_pieces_joined_give_the_factor_of_the_whole_segment(method):
    """Order auto cuts one segment in two for its fold; the whole segment's factor is then the pieces'
    with the windows straddling the cut (issue 28: no second pass over the data)."""
    rng = np.random.default_rng(5)
    u = rng.normal(size=(700, 2))
    y = np.cumsum(rng.normal(size=(700, 1)), axis=0) * 0.01 + u[:, :1]
    cut, i = 480, 6
    pieces = [(u[:cut], y[:cut]), (u[cut:], y[cut:])]
    seen = []
    L, J, used = SegmentFactors(pieces, i, method=method, constant=True, progress=seen.append).joined()
    L_ref, J_ref, used_ref = hankel_factor([(u, y)], i, method=method, constant=True)
    assert (J, used) == (J_ref, used_ref) and sum(seen) == J
    np.testing.assert_allclose(L @ L.T, L_ref @ L_ref.T, rtol=0, atol=1e-12 * np.abs(L_ref @ L_ref.T).max())


def test_auto_takes_the_correlation_factor_only_where_it_is_well_conditioned(rng):
    """'auto' gives the correlation factor on well-excited data (as accurate as the QR there) and
    the QR where the Gram matrix is nearly singular, though 'correlation' would still accept it."""
    N = 4000
    u, y = rng.normal(size=(N, 1)), rng.normal(size=(N, 1))
    L, _, used = hankel_factor([(u, y)], 5, method="auto")
    L_qr, _, _ = hankel_factor([(u, y)], 5, method="qr")
    assert used == "correlation"
    np.testing.assert_allclose(L @ L.T, L_qr @ L_qr.T, atol=1e-12)
    # an input that is a constant plus a 1e-5 ripple: the smallest pivot of the equilibrated
    # Cholesky factor is ~1e-5 (Gram condition number ~1e10), between the two methods' limits
    u_flat = 1.0 + 1e-5 * rng.normal(size=(N, 1))
    _, _, used_auto = hankel_factor([(u_flat, y)], 5, method="auto")
    _, _, used_corr = hankel_factor([(u_flat, y)], 5, method="correlation")
    assert (used_auto, used_corr) == ("qr", "correlation")


@pytest.mark.parametrize("constant", [False, True])
@pytest.mark.parametrize("i, m, p, max_delay", [(3, 2, 1, 4), (4, 1, 2, 3), (2, 2, 2, 0)])
def test_delayed_gram_is_the_gram_of_the_delayed_factor(rng, constant, i, m, p, max_delay):
    """DelayedHankel.segment_gram is R^T R of segment_factor's R, and every delay's factor from it is
    the QR's (delay auto takes the Gram matrices)."""
    from sysid.identification.hankel import DelayedHankel

    u, y = rng.normal(size=(200, m)), rng.normal(size=(200, p))
    hk = DelayedHankel(i, m, p, max_delay, constant=constant)
    R, J = hk.segment_factor(u, y, chunk=37)
    G, Jg = hk.segment_gram(u, y)
    assert Jg == J
    np.testing.assert_allclose(G, R.T @ R, atol=1e-10)
    for d in range(max_delay + 1):
        L_qr, L = hk.factor(R, J, d), hk.gram_factor(G, J, d)
        np.testing.assert_allclose(L @ L.T, L_qr @ L_qr.T, atol=1e-12)


@pytest.mark.parametrize("constant", [False, True])
@pytest.mark.parametrize("n", [9, 40, 3000])  # no extended window; windows summed directly; lagged products
def test_a_delays_gram_adds_its_leading_windows_to_be_that_of_the_aligned_segment(rng, constant, n):
    """DelayedHankel.delay_gram (the extended Gram matrix's columns of a delay and the few windows of the
    aligned segment before the extended ones) is hankel_gram of the segment aligned for that delay, and
    SegmentFactors built on it gives that segment's factor: what the model at a searched delay takes."""
    from sysid.identification.delay import shift_segment
    from sysid.identification.hankel import DelayedHankel

    i, m, p, top = 3, 2, 1, 5
    u, y = rng.normal(size=(n, m)), rng.normal(size=(n, p))
    hk = DelayedHankel(i, m, p, top, constant=constant)
    G, J = hk.segment_gram(u, y)
    for d in range(top + 1):
        aligned = shift_segment(u, y, [d] * m)
        lead = hk.lead(u, y, d)
        assert lead.shape[0] == n_windows(aligned[0].shape[0], i) - J
        Gd, Jd = hk.delay_gram(G, J, d, lead)
        want, Jw = hankel_gram([aligned], i, constant=constant)
        assert Jd == Jw
        np.testing.assert_allclose(Gd, want, rtol=0, atol=1e-10 * max(1.0, np.abs(want).max()))
        if Jd:
            got = SegmentFactors([aligned], i, constant=constant, grams=[(Gd, Jd)]).factor()
            ref = SegmentFactors([aligned], i, constant=constant).factor()
            assert got[1:] == ref[1:]
            np.testing.assert_allclose(got[0] @ got[0].T, ref[0] @ ref[0].T, rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="grams"):
        SegmentFactors([shift_segment(u, y, [0] * m)], i, constant=constant, grams=[(G, J + 1)])


@pytest.mark.parametrize("method", ["_lagged_fft", "_lagged_folds", "_lagged_products"])
@pytest.mark.parametrize("N, s", [(5, 7), (40, 7), (4090, 7), (4091, 7), (20000, 60), (300_000, 3)])
def test_the_lagged_products_are_the_sums_of_the_samples(rng, N, s, method):
    """The FFT correlations (blocks of L - s + 1 samples, several transforms at once), the folded blocks'
    products and the choice between them equal sum_t w_t w_{t+d}^T at every lag below s: shorter than a
    lag, one block and its edge, many blocks."""
    from sysid.identification import hankel

    u, y = rng.normal(size=(N, 2)) + 0.5, np.cumsum(rng.normal(size=(N, 1)), axis=0) * 0.01
    w = np.hstack([u, y])
    F, view, total = getattr(hankel, method)(u, y, s, with_sums=True)
    want = np.stack([w[: N - d].T @ w[d:] if d < N else np.zeros((3, 3)) for d in range(s)])
    np.testing.assert_allclose(F, want, rtol=0, atol=1e-12 * np.abs(want).max())
    np.testing.assert_array_equal(F[0], F[0].T)
    np.testing.assert_array_equal(view, w)
    np.testing.assert_allclose(total, w.sum(axis=0), rtol=1e-12)
