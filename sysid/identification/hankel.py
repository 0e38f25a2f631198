"""Block-Hankel data matrices and their triangular factor, streamed over chunks.

For a segment with input ``u (N, m)`` and output ``y (N, p)`` and ``horizon``
``i``, column ``j`` of the block-Hankel matrix is the window
``[u[j]; ...; u[j+2i-1]; y[j]; ...; y[j+2i-1]]`` (height ``2i(m+p)``), so the
rows are ordered ``[U_past; U_future; Y_past; Y_future]``.  Segments are
stacked column-wise: windows never straddle a segment boundary.

Only the triangular factor of the LQ decomposition ``H = L Q^T`` is computed,
as the R factor of the QR decomposition of ``H^T`` (``R = L^T`` up to signs).
:class:`StreamingR` absorbs rows chunk by chunk, so memory is bounded by the
Hankel height times the chunk length, never by the number of samples; ``Q`` is
never formed.

The factorizations take an optional ``progress`` callable, called with the
number of Hankel windows just absorbed (once per chunk, or per segment for the
correlation method), e.g. the ``advance`` of a :class:`sysid.progress.Progress`.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.linalg import blas

from sysid.identification.delay import shift_segment

DEFAULT_CHUNK = 16384


class StreamingR:
    """Upper-triangular factor ``R`` of a tall matrix whose rows arrive in chunks.

    After absorbing rows ``M_1, ..., M_k`` (each ``(rows, width)``),
    ``R^T R = sum_j M_j^T M_j`` with ``R (width, width)`` upper triangular,
    computed by QR updates (never by forming the Gram matrix).

    Parameters
    ----------
    width : int, number of columns
    """

    def __init__(self, width: int):
        self.width = int(width)
        self.R = np.zeros((0, self.width))
        self.rows = 0

    def add(self, rows: np.ndarray) -> "StreamingR":
        """Absorb a chunk ``(n_rows, width)``; returns self."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != self.width:
            raise ValueError(f"chunk must have shape (n, {self.width}), got {rows.shape}")
        if rows.shape[0] == 0:
            return self
        stacked = np.vstack([self.R, rows])
        self.rows += rows.shape[0]
        # numpy's LAPACK (blocked dgeqrf with its optimal workspace): on a shared core it is 5-10x
        # faster than scipy.linalg.lapack.dgeqrf on these tall blocks (issue 28); same Householder R
        self.R = np.linalg.qr(stacked, mode="r")
        return self

    def merge(self, other: "StreamingR") -> "StreamingR":
        """Absorb the rows another accumulator has seen (through its factor)."""
        self.add(other.R)
        self.rows += other.rows - other.R.shape[0]
        return self

    def factor(self) -> np.ndarray:
        """The ``(width, width)`` upper-triangular factor (zero-padded if few rows)."""
        R = np.zeros((self.width, self.width))
        R[: self.R.shape[0]] = self.R
        return R


def hankel_height(horizon: int, m: int, p: int, constant: bool = False) -> int:
    """Rows of the block-Hankel matrix: ``2 * horizon * (m + p)`` (+1 for the constant row)."""
    return 2 * int(horizon) * (int(m) + int(p)) + int(bool(constant))


def n_windows(n_samples: int, horizon: int) -> int:
    """Columns a segment of ``n_samples`` contributes: ``n_samples - 2 horizon + 1`` (>= 0)."""
    return max(0, int(n_samples) - 2 * int(horizon) + 1)


def hankel_windows(u: np.ndarray, y: np.ndarray, horizon: int, start: int = 0, stop: int | None = None,
                   constant: bool = False) -> np.ndarray:
    """Transposed block-Hankel columns ``start <= j < stop`` of one segment.

    Parameters
    ----------
    u : ndarray (N, m), y : ndarray (N, p)
    horizon : int, block rows ``i`` of the past and of the future
    constant : bool, insert a row of ones after the inputs (an instrument for constant offsets)

    Returns
    -------
    ndarray (stop - start, height): row ``j`` is ``[u[j..j+2i-1] flattened, (1), y[j..j+2i-1] flattened]``
    """
    s = 2 * int(horizon)
    J = n_windows(u.shape[0], horizon)
    stop = J if stop is None else min(stop, J)
    height = hankel_height(horizon, u.shape[1], y.shape[1], constant)
    if stop <= start:
        return np.zeros((0, height))
    uw = sliding_window_view(u[start : stop + s - 1], s, axis=0)  # (rows, m, s)
    yw = sliding_window_view(y[start : stop + s - 1], s, axis=0)
    rows = stop - start
    out = np.empty((rows, height))
    mu = s * u.shape[1]
    out[:, :mu] = uw.transpose(0, 2, 1).reshape(rows, -1)
    if constant:
        out[:, mu] = 1.0
    out[:, mu + int(bool(constant)) :] = yw.transpose(0, 2, 1).reshape(rows, -1)
    return out


def block_hankel(segments, horizon: int, constant: bool = False) -> np.ndarray:
    """The full block-Hankel matrix ``(height, sum_s N_s - 2i + 1)`` (for tests and small data).

    Parameters
    ----------
    segments : list of (u (N_s, m), y (N_s, p)) pairs
    """
    return np.vstack([hankel_windows(u, y, horizon, constant=constant) for u, y in segments]).T


def hankel_r(segments, horizon: int, chunk: int = DEFAULT_CHUNK, constant: bool = False,
             progress=None) -> tuple[np.ndarray, int]:
    """Triangular factor of the stacked block-Hankel matrix, streamed over chunks.

    Parameters
    ----------
    segments : list of (u (N_s, m), y (N_s, p)) pairs; windows never cross segments
    horizon : int, block rows ``i``
    chunk : int, windows per QR update (memory ~ chunk x height doubles)
    progress : callable(int), optional, called with the windows absorbed after each chunk

    Returns
    -------
    L : ndarray (height, height), lower triangular with ``L L^T = H H^T / J``
    J : int, number of Hankel columns
    """
    segments = list(segments)
    m, p = segments[0][0].shape[1], segments[0][1].shape[1]
    acc = StreamingR(hankel_height(horizon, m, p, constant))
    for u, y in segments:
        J = n_windows(u.shape[0], horizon)
        for start in range(0, J, chunk):
            acc.add(hankel_windows(u, y, horizon, start, start + chunk, constant))
            if progress is not None:
                progress(min(chunk, J - start))
    J = acc.rows
    L = acc.factor().T / np.sqrt(max(J, 1))
    return L, J


def hankel_gram(segments, horizon: int, chunk: int = DEFAULT_CHUNK, constant: bool = False,
                progress=None) -> tuple[np.ndarray, int]:
    """``H H^T`` of the stacked block-Hankel matrix from lagged correlations
    (:func:`_lagged_products`: in O(N (m+p)^2 i), or by FFT for long windows), and O(i^2 (m+p)^2)
    for each segment's ends.

    Exploits the block-Hankel structure: every block of ``H H^T`` is a lagged
    correlation of the samples minus a few boundary terms, so no window matrix
    is multiplied by itself.  ``progress`` (callable(int), optional) is called
    with the windows of each segment once it is absorbed.

    Returns
    -------
    G : ndarray (height, height), rows ordered like :func:`hankel_windows`
    J : int, number of Hankel columns
    """
    return _structured_gram(segments, 2 * int(horizon), constant, progress)


FFT_BLOCKS = 32
"""Blocks of :func:`_lagged_fft` transformed at once (a few MB for a few channels)."""
FFT_WINDOW = 150
"""Values per window (lags times channels) from which :func:`_lagged_products` correlates by FFT: the
folded products cost ``N s q^2``, the transforms about ``N q`` whatever the lags (measured, one BLAS
thread: 3 channels 1.2-1.6x faster by FFT at 60 lags, 0.8-0.9x at 40; 6 channels 1.1-1.4x at 30 lags,
0.9-1.2x at 20; 2.6-4.1x at 120 lags)."""

DIRECT_WINDOWS = 10
"""A segment of at most this many windows per window length has its windows' products summed
directly (:func:`_structured_gram`): the lagged correlations' boundary terms cost about as much
as ten window lengths' products (the pieces of a search's folds are such segments)."""


def _structured_gram(segments, s: int, constant: bool = False, progress=None) -> tuple[np.ndarray, int]:
    """:func:`hankel_gram` for windows of ``s`` samples (any ``s >= 1``; ``N - s + 1`` per segment).

    A long segment by its lagged correlations (:func:`_lagged_products`, :func:`_window_blocks`), one
    of at most ``DIRECT_WINDOWS s`` windows by the product of its window matrix with itself."""
    segments = list(segments)
    m, p = segments[0][0].shape[1], segments[0][1].shape[1]
    q = m + p
    G = np.zeros((s * q, s * q))  # time-major ordering: index t*q + channel
    sums = np.zeros(s * q)  # row sums of H (for the constant row)
    J_total = 0
    for u, y in segments:
        N = u.shape[0]
        J = max(0, N - s + 1)
        if J == 0:
            continue
        J_total += J
        if J <= DIRECT_WINDOWS * s:
            W = sliding_window_view(np.column_stack([u, y]), s, axis=0).transpose(0, 2, 1).reshape(J, s * q)
            Gw = blas.dsyrk(1.0, W.T, trans=0, lower=0)  # upper triangle of W^T W (time-major, as G)
            G += np.triu(Gw) + np.triu(Gw, 1).T
            if constant:
                sums += W.sum(axis=0)
            if progress is not None:
                progress(J)
            continue
        F, w, total = _lagged_products(u, y, s, with_sums=True)
        if constant:  # sum of w_t over a <= t < a + J, for each block row a
            head = np.vstack([np.zeros((1, q)), np.cumsum(w[:s], axis=0)])  # sum_{t<a}
            tail = np.vstack([np.cumsum(w[N - s :][::-1], axis=0)[::-1], np.zeros((1, q))])  # sum_{t>=N-s+j}
            for a in range(s):
                # t >= a + J = N - s + 1 + a  ->  tail index j = a + 1
                sums[a * q : (a + 1) * q] += total - head[a] - tail[a + 1]
        G += _window_blocks(F, w, J, s)
        if progress is not None:
            progress(J)
    # reorder from time-major [w_0, w_1, ...] to [u_0..u_{s-1}, y_0..y_{s-1}]
    perm = [t * q + c for t in range(s) for c in range(m)] + [t * q + m + c for t in range(s) for c in range(p)]
    G = G[np.ix_(perm, perm)]
    if not constant:
        return G, J_total
    mu = s * m
    out = np.zeros((s * q + 1, s * q + 1))
    idx = np.r_[0:mu, mu + 1 : s * q + 1]
    out[np.ix_(idx, idx)] = G
    out[mu, idx] = out[idx, mu] = sums[perm]
    out[mu, mu] = J_total
    return out, J_total


def _window_blocks(F: np.ndarray, w: np.ndarray, J: int, s: int) -> np.ndarray:
    """Time-major ``H H^T`` of one segment: block ``(a, b)`` is ``sum_{a<=t<a+J} w_t w_{t+b-a}^T``.

    ``F[d]`` minus the pairs before ``a`` (head) and from ``a + J`` on (tail),
    both from the first / last ``2s`` samples only."""
    N, q = w.shape
    P = np.zeros((2 * s, q))  # the first 2s samples (zero padded)
    P[: min(N, 2 * s)] = w[: 2 * s]
    t = np.arange(s)[:, None] + np.arange(s)[None, :]  # t + d
    # head[a, d] = sum_{t<a} w_t w_{t+d}^T
    O = np.einsum("tq,tdr->tdqr", P[:s], P[t])
    head = np.concatenate([np.zeros((1, s, q, q)), np.cumsum(O, axis=0)[:-1]])
    # tail[a, d] = sum_{t>=a+J} w_t w_{t+d}^T, over the last 2s samples (zero padded after the end)
    t0 = max(0, N - 2 * s)
    Pt = np.zeros((N - t0 + s, q))
    Pt[: N - t0] = w[t0:]
    loc = np.arange(N - t0)
    E = np.einsum("tq,tdr->tdqr", Pt[loc], Pt[loc[:, None] + np.arange(s)[None, :]])
    R = np.concatenate([np.cumsum(E[::-1], axis=0)[::-1], np.zeros((1, s, q, q))])
    a_idx, b_idx = np.triu_indices(s)
    d_idx = b_idx - a_idx
    j = np.minimum(a_idx + J - t0, R.shape[0] - 1)
    blocks = F[d_idx] - head[a_idx, d_idx] - R[j, d_idx]
    G4 = np.zeros((s, q, s, q))
    G4[a_idx, :, b_idx, :] = blocks
    G4[b_idx, :, a_idx, :] = blocks.transpose(0, 2, 1)
    return G4.reshape(s * q, s * q)


def _lagged_products(u: np.ndarray, y: np.ndarray, s: int, with_sums: bool = False):
    """``F[d] = sum_{t=0}^{N-1-d} w_t w_{t+d}^T`` for ``0 <= d < s`` with ``w_t = [u_t; y_t]``: by FFT
    (:func:`_lagged_fft`) for windows of at least :data:`FFT_WINDOW` values, where it costs less than
    the lagged products of folded blocks (:func:`_lagged_folds`, ``N s q^2``).

    Returns
    -------
    F : ndarray (s, q, q);  w : ndarray (N, q), a view of the samples;
    with ``with_sums``, also ``sum_t w_t`` (q,)
    """
    q = u.shape[1] + y.shape[1]
    return (_lagged_fft if s * q >= FFT_WINDOW else _lagged_folds)(u, y, s, with_sums)


def _lagged_fft(u: np.ndarray, y: np.ndarray, s: int, with_sums: bool = False):
    """:func:`_lagged_products` as correlations by FFT, block by block (overlap-save): block ``k``
    holds ``B = L - s + 1`` samples and the ``s - 1`` after them in a transform of ``L`` points, so no
    lag below ``s`` wraps around; the blocks' cross spectra are summed and transformed back once.
    ``O(N q^2 + N q log L)``, not the ``N s q^2`` of the lagged products themselves, and the same sums
    to rounding; the blocks are taken :data:`FFT_BLOCKS` at a time (memory bounded by that, not by
    ``N``)."""
    N, m = u.shape
    q = m + y.shape[1]
    L = 1 << max(12, int(8 * s - 1).bit_length())  # a power of two, at least 8 s
    B = L - s + 1
    K = -(-N // B)
    pad = np.zeros((K * B + L, q))
    pad[:N, :m] = u
    pad[:N, m:] = y
    windows = sliding_window_view(pad, L, axis=0)[: K * B : B]  # (K, q, L): block k's samples, the s-1 after
    R = np.zeros((L // 2 + 1, q, q), dtype=complex)
    for k0 in range(0, K, FFT_BLOCKS):
        Z = windows[k0 : k0 + FFT_BLOCKS]
        X = Z.copy()
        X[:, :, B:] = 0.0  # the block's own samples
        Xh, Zh = np.conj(np.fft.rfft(X, axis=2)), np.fft.rfft(Z, axis=2)
        R += np.matmul(Xh.transpose(2, 1, 0), Zh.transpose(2, 0, 1))  # sum_k conj(X_k[a]) Z_k[b], per frequency
    F = np.fft.irfft(R, n=L, axis=0)[:s]
    F[0] = (F[0] + F[0].T) / 2  # lag 0 is symmetric; the transforms' rounding is not
    if with_sums:
        return F, pad[:N], pad[:N].sum(axis=0)
    return F, pad[:N]


def _lagged_folds(u: np.ndarray, y: np.ndarray, s: int, with_sums: bool = False):
    """:func:`_lagged_products` by products of the samples folded into blocks (short lags).

    The samples are folded into blocks of ``s`` (zero padded), rows ``Y_k``: lag pairs inside a
    block come from ``Y^T Y`` (its upper triangle, one ``syrk``), pairs straddling consecutive
    blocks from the strictly lower block triangle of ``Y[:-1]^T Y[1:]`` (products of halves,
    :func:`_lower_blocks`); level-3 BLAS, no copies of the windows, about half the flops of two
    full products.

    Returns
    -------
    F : ndarray (s, q, q);  w : ndarray (N, q), a view of the samples;
    with ``with_sums``, also ``sum_t w_t`` (q,)
    """
    N, m = u.shape
    q = m + y.shape[1]
    T = -(-N // s) + 1
    pad = np.zeros((T * s, q))
    pad[:N, :m] = u
    pad[:N, m:] = y
    Y = pad.reshape(T, s * q)
    G0 = blas.dsyrk(1.0, Y.T, trans=0, lower=0)  # upper triangle of Y^T Y (blocks b >= a)
    G1 = np.zeros((s * q, s * q))
    _lower_blocks(Y[:-1], Y[1:], q, 0, s, G1)  # blocks b < a of Y[:-1]^T Y[1:]
    G0 = G0.reshape(s, q, s, q)
    G1 = G1.reshape(s, q, s, q)
    F = np.empty((s, q, q))
    for d in range(s):
        a = np.arange(s - d)
        b = np.arange(s - d, s)
        F[d] = G0[a, :, a + d, :].sum(axis=0) + G1[b, :, b + d - s, :].sum(axis=0)
    F[0] = np.triu(F[0]) + np.triu(F[0], 1).T  # diagonal blocks: only their upper triangles are formed
    if with_sums:
        return F, pad[:N], Y.sum(axis=0).reshape(s, q).sum(axis=0)
    return F, pad[:N]


def _lower_blocks(X: np.ndarray, Z: np.ndarray, q: int, lo: int, hi: int, out: np.ndarray) -> None:
    """Blocks ``(a, b)``, ``lo <= b < a < hi``, of ``X^T Z`` (blocks of ``q`` columns) into ``out``:
    the square of the lower half rows and upper half columns, then each half recursively (small
    ranges whole)."""
    if hi - lo < 2:
        return
    if hi - lo <= 4:
        out[lo * q : hi * q, lo * q : hi * q] = X[:, lo * q : hi * q].T @ Z[:, lo * q : hi * q]
        return
    mid = (lo + hi) // 2
    out[mid * q : hi * q, lo * q : mid * q] = X[:, mid * q : hi * q].T @ Z[:, lo * q : mid * q]
    _lower_blocks(X, Z, q, lo, mid, out)
    _lower_blocks(X, Z, q, mid, hi, out)


# The smallest pivot of the equilibrated Cholesky factor that each method accepts.  'correlation'
# (asked for) takes the factor down to 1e-6 (Gram condition number ~1e12); 'auto' only down to 1e-4
# (condition ~1e8, so the factor's rounding stays below ~1e-8 relative, far under any data's noise)
# and otherwise computes the backward-stable QR instead.
PIVOT = {"correlation": 1e-6, "auto": 1e-4}


def gram_factor(G: np.ndarray, pivot: float = PIVOT["correlation"]):
    """The lower-triangular factor ``L L^T = G`` of a normalised Hankel Gram matrix, by Cholesky of
    its equilibrated form, or None when that is too ill-conditioned to trust (a pivot of the
    equilibrated factor below ``pivot``: the caller falls back to the QR of the data)."""
    d = np.sqrt(np.maximum(np.diag(G), 1e-300))
    try:
        Ls = np.linalg.cholesky(G / np.outer(d, d))
    except np.linalg.LinAlgError:
        return None
    return Ls * d[:, None] if float(np.min(np.abs(np.diag(Ls)))) > pivot else None


def hankel_factor(segments, horizon: int, *, method: str = "auto", chunk: int = DEFAULT_CHUNK,
                  constant: bool = False, progress=None) -> tuple[np.ndarray, int, str]:
    """Lower-triangular ``L`` with ``L L^T = H H^T / J``, by streaming QR or structured correlation.

    Parameters
    ----------
    method : {'auto', 'qr', 'correlation'}
        'qr': :func:`hankel_r` (backward stable, cost ~ 2 J height^2);
        'correlation': Cholesky of :func:`hankel_gram` (cost ~ N (m+p)^2 height;
        squares the condition number, so it falls back to 'qr' when the
        correlation matrix is not safely positive definite);
        'auto': 'correlation' when its equilibrated Cholesky factor is well conditioned (every
        pivot above ``PIVOT['auto']``), else 'qr' -- the same factor as 'qr' to far below the data's
        noise, at a small fraction of its cost, and the QR wherever the data are nearly degenerate.
    progress : callable(int), optional, called with the Hankel windows absorbed, chunk by chunk
        (a fallback from 'correlation' to 'qr' absorbs them a second time)

    Returns
    -------
    L : ndarray (height, height);  J : int;  used : str, the method actually used
    """
    segments = list(segments)
    if method in PIVOT:
        G, J = hankel_gram(segments, horizon, chunk, constant, progress)
        L = gram_factor(G / max(J, 1), PIVOT[method])
        if L is not None:
            return L, J, "correlation"
        method = "qr"
    if method != "qr":
        raise ValueError(f"method must be 'auto', 'qr' or 'correlation', got {method!r}")
    L, J = hankel_r(segments, horizon, chunk, constant, progress)
    return L, J, "qr"


class DelayedHankel:
    """Triangular factors of the block-Hankel matrices of one data set under several input delays.

    For a delay ``d`` the Hankel matrix pairs the outputs with the inputs ``d``
    samples earlier, ``[u[j-d..j-d+2i-1]; (1); y[j..j+2i-1]]``: windows of the segment
    aligned for that delay (:func:`sysid.identification.delay.shift_segment`).  All
    candidates ``0 <= d <= max_delay`` are rows of one extended matrix whose windows hold
    ``2i + max_delay`` input samples, so each segment is factorized once (a streaming QR of
    the extended windows, or their Gram matrix) and the factor of any delay is that of a
    column selection (``H_d^T = Q R[:, S_d]``).  Every delay sees the same windows
    (``N - 2i - max_delay + 1`` per segment); the aligned segment's own Gram matrix, every
    one of its windows, adds the few it has before them (:meth:`lead`, :meth:`delay_gram`).

    Parameters
    ----------
    horizon : int, block rows ``i``;  m, p : int, inputs and outputs
    max_delay : int >= 0 [samples];  constant : bool, the row of ones after the inputs
    """

    def __init__(self, horizon: int, m: int, p: int, max_delay: int, constant: bool = False):
        self.i, self.m, self.p = int(horizon), int(m), int(p)
        self.max_delay, self.constant = int(max_delay), bool(constant)
        self.lags = 2 * self.i + self.max_delay
        self.width = self.lags * self.m + int(self.constant) + 2 * self.i * self.p

    def windows(self, u: np.ndarray, y: np.ndarray) -> int:
        """Extended windows of a segment of ``u.shape[0]`` samples."""
        return max(0, u.shape[0] - self.lags + 1)

    def segment_factor(self, u: np.ndarray, y: np.ndarray, chunk: int = DEFAULT_CHUNK, progress=None):
        """``(R, J)``: upper-triangular factor (width, width) of one segment's extended windows and their count."""
        acc = StreamingR(self.width)
        J = self.windows(u, y)
        mu = self.lags * self.m
        for start in range(0, J, chunk):
            stop = min(J, start + chunk)
            rows = stop - start
            uw = sliding_window_view(u[start : stop + self.lags - 1], self.lags, axis=0)
            yw = sliding_window_view(y[start + self.max_delay : stop + self.lags - 1], 2 * self.i, axis=0)
            out = np.empty((rows, self.width))
            out[:, :mu] = uw.transpose(0, 2, 1).reshape(rows, -1)
            if self.constant:
                out[:, mu] = 1.0
            out[:, mu + int(self.constant) :] = yw.transpose(0, 2, 1).reshape(rows, -1)
            acc.add(out)
            if progress is not None:
                progress(rows)
        return acc.factor(), J

    def segment_gram(self, u: np.ndarray, y: np.ndarray, progress=None):
        """``(G, J)``: the Gram matrix ``R^T R`` of one segment's extended windows (the columns of
        :meth:`segment_factor`'s ``R``), from lagged correlations (:func:`hankel_gram`'s method): the
        outputs shifted ``max_delay`` samples earlier make the windows those of a block-Hankel matrix
        of ``lags`` block rows, of which the first ``2 horizon`` output lags are kept."""
        N = u.shape[0]
        J = self.windows(u, y)
        shifted = np.zeros_like(y, dtype=float)
        shifted[: N - self.max_delay] = y[self.max_delay :]
        G, _ = _structured_gram([(u, shifted)], self.lags, self.constant)
        mu = self.lags * self.m + int(self.constant)
        keep = np.r_[0:mu, mu : mu + 2 * self.i * self.p]
        if progress is not None:
            progress(J)
        return G[np.ix_(keep, keep)], J

    def lead(self, u: np.ndarray, y: np.ndarray, delay: int) -> np.ndarray:
        """The windows of the segment aligned for ``delay`` that no extended window holds: its first
        ``max_delay - delay`` (all of them when the segment is too short for an extended window), rows
        as :func:`hankel_windows`."""
        us, ys = shift_segment(u, y, [int(delay)] * self.m)
        count = n_windows(us.shape[0], self.i) - self.windows(u, y)
        return hankel_windows(us, ys, self.i, 0, max(0, count), self.constant)

    def delay_gram(self, G: np.ndarray, J: int, delay: int, lead: np.ndarray) -> tuple[np.ndarray, int]:
        """``(G_d, J_d)``: the Gram matrix of every window of the segment(s) aligned for ``delay``, as
        :func:`hankel_gram` of them, from the extended Gram matrix ``G`` of :meth:`segment_gram` (or
        their sum) and the delay's leading windows ``lead`` (:meth:`lead`, stacked)."""
        cols = self._columns(delay)
        return G[np.ix_(cols, cols)] + lead.T @ lead, J + lead.shape[0]

    def gram_factor(self, G: np.ndarray, J: int, delay: int, pivot: float = PIVOT["auto"]):
        """As :meth:`factor` from the summed Gram matrices of :meth:`segment_gram`, or None when that
        Gram matrix is not well conditioned enough (:func:`gram_factor`; the caller takes the QR)."""
        cols = self._columns(delay)
        return gram_factor(G[np.ix_(cols, cols)] / max(J, 1), pivot)

    def _columns(self, delay: int) -> np.ndarray:
        d = int(delay)
        if not 0 <= d <= self.max_delay:
            raise ValueError(f"delay must be in 0..{self.max_delay}, got {delay}")
        first = (self.max_delay - d) * self.m
        mu = self.lags * self.m
        return np.r_[first : first + 2 * self.i * self.m, mu : self.width]

    def combine(self, factors) -> tuple[np.ndarray, int]:
        """Factor of several segments' windows together from their ``(R, J)``."""
        acc = StreamingR(self.width)
        for R, _ in factors:
            acc.add(R)
        return acc.factor(), sum(J for _, J in factors)

    def factor(self, R: np.ndarray, J: int, delay: int) -> np.ndarray:
        """``L`` (height, height), lower triangular with ``L L^T = H_d H_d^T / J`` for input delay ``delay``."""
        cols = self._columns(delay)
        acc = StreamingR(cols.size)
        acc.add(R[:, cols])
        return acc.factor().T / np.sqrt(max(J, 1))


class SegmentFactors:
    """Each segment's block-Hankel factor, once, for the factor of any set of the segments.

    Cross-validation over segments (order and offset selection) needs the factor of every
    fold's training segments and of all of them; factorizing each fold's data from the
    samples again costs a pass over nearly all the data per fold.  Here each segment is
    factorized once -- its ``R`` by streaming QR, or its Gram matrix for the correlation
    method -- and a set's factor is the QR of the stacked ``R`` (or the Cholesky factor of the
    summed Gram matrices), exactly the factor of the set's windows.  The method is chosen once,
    as :func:`hankel_factor` would for all the segments; a set whose correlation matrix is not
    safely positive definite falls back to QR (its segments' ``R`` computed on first need).

    Parameters
    ----------
    segments : list of (u (N_s, m), y (N_s, p)) pairs
    horizon, method, chunk, constant, progress : as :func:`hankel_factor`
    grams : list of (G, J), optional: each segment's :func:`hankel_gram` when already formed (a delay
        search's, :meth:`DelayedHankel.delay_gram`); not with ``method='qr'``
    """

    def __init__(self, segments, horizon: int, *, method: str = "auto", chunk: int = DEFAULT_CHUNK,
                 constant: bool = False, progress=None, grams=None):
        self.segments = list(segments)
        self.i, self.chunk, self.constant, self.progress = int(horizon), chunk, bool(constant), progress
        m, p = self.segments[0][0].shape[1], self.segments[0][1].shape[1]
        self.height = hankel_height(horizon, m, p, constant)
        self.J = [n_windows(u.shape[0], horizon) for u, _ in self.segments]
        if method not in ("qr", *PIVOT):
            raise ValueError(f"method must be 'auto', 'qr' or 'correlation', got {method!r}")
        self.method = "qr" if method == "qr" else "correlation"
        self.pivot = PIVOT.get(method)
        self._R: dict = {}
        self._G: dict = {}
        if grams is not None:
            if method == "qr" or [J for _, J in grams] != self.J:
                raise ValueError("grams must be each segment's Hankel Gram matrix and windows, without method='qr'")
            self._G = {s: G for s, (G, _) in enumerate(grams)}
            if progress is not None:
                progress(sum(self.J))
            return
        for s in range(len(self.segments)):
            if method == "qr":
                self._qr(s)
            else:
                self._G[s] = hankel_gram([self.segments[s]], horizon, chunk, constant, progress)[0]

    def _qr(self, s: int) -> np.ndarray:
        if s not in self._R:
            u, y = self.segments[s]
            acc = StreamingR(self.height)
            for start in range(0, self.J[s], self.chunk):
                acc.add(hankel_windows(u, y, self.i, start, start + self.chunk, self.constant))
                if self.progress is not None:
                    self.progress(min(self.chunk, self.J[s] - start))
            self._R[s] = acc.factor()
        return self._R[s]

    def joined(self) -> tuple[np.ndarray, int, str]:
        """``(L, J, used)`` of the segments joined end to end as one segment (the pieces a segment
        was cut into, in order), as :func:`hankel_factor` of the whole: every piece's own factor
        and the ``2i - 1`` windows straddling each cut, so the whole is never read again."""
        s2 = 2 * self.i - 1
        straddling = []
        for (u0, y0), (u1, y1) in zip(self.segments, self.segments[1:]):
            tail = (np.vstack([u0[-s2:], u1[:s2]]), np.vstack([y0[-s2:], y1[:s2]]))
            straddling.append(hankel_windows(*tail, self.i, constant=self.constant))
        if self.progress is not None:
            self.progress(sum(w.shape[0] for w in straddling))
        W = np.vstack(straddling) if straddling else np.zeros((0, self.height))
        J = sum(self.J) + W.shape[0]
        if self.method == "correlation":
            L = gram_factor((sum(self._G.values()) + W.T @ W) / max(J, 1), self.pivot)
            if L is not None:
                return L, J, "correlation"
        acc = StreamingR(self.height)
        for s in range(len(self.segments)):
            acc.add(self._qr(s))
        acc.add(W)
        return acc.factor().T / np.sqrt(max(J, 1)), J, "qr"

    def factor(self, which=None) -> tuple[np.ndarray, int, str]:
        """``(L, J, used)`` of the segments ``which`` (indices; all when None), as :func:`hankel_factor`."""
        which = range(len(self.segments)) if which is None else list(which)
        J = sum(self.J[s] for s in which)
        if self.method == "correlation":
            L = gram_factor(sum(self._G[s] for s in which) / max(J, 1), self.pivot)
            if L is not None:
                return L, J, "correlation"
        acc = StreamingR(self.height)
        for s in which:
            acc.add(self._qr(s))
        return acc.factor().T / np.sqrt(max(J, 1)), J, "qr"
