"""The subspace step: from the triangular factor of the block-Hankel matrix to (A, C) and noise covariances.

Works only on the small ``(2i(m+p), 2i(m+p))`` factor ``L`` of
:func:`sysid.identification.hankel.hankel_r` (rows ``[U_p; U_f; Y_p; Y_f]``, ``L L^T = H H^T / J``).
Every data matrix is written as ``M Q^T`` with the (never formed) orthonormal
``Q``; projections become products of small matrices.

Weightings (Van Overschee & De Moor's unifying theorem, ``O_i = Y_f /_{U_f} W_p``):

- ``'n4sid'``: SVD of ``O_i``
- ``'moesp'``: SVD of ``O_i Pi_{U_f^perp}`` (the robust combined algorithm's choice)
- ``'cva'``:   SVD of ``(Y_f Pi Y_f^T)^{-1/2} O_i Pi_{U_f^perp}``

``A`` and ``C`` come from the shift invariance of the extended observability
matrix; process/measurement noise covariances from the state-sequence
residuals (for the Kalman gain).  With ``constant=True`` the factor holds a
row of ones after the inputs (:func:`sysid.identification.hankel.hankel_windows`), treated as a
future input: a constant output offset is projected out with ``U_f``.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.linalg import lapack, lstsq, solve_triangular

WEIGHTS = ("n4sid", "moesp", "cva")


RANK_TOLERANCE = 1e-10
"""Singular values of the future inputs' factor below this fraction of the largest count as zero."""


def _rank(R: np.ndarray) -> int:
    """The numerical rank of ``R`` (singular values above :data:`RANK_TOLERANCE` of the largest).

    A square triangular ``R`` whose inverse bounds its smallest singular value above the
    tolerance (``sigma_min >= 1 / ||R^-1||_F`` and ``sigma_max <= ||R||_F``) has full rank without
    an SVD -- the case of every persistently exciting input; otherwise the singular values decide."""
    if R.shape[0] == R.shape[1] and R.size and np.all(np.diag(R) != 0):
        with np.errstate(over="ignore", invalid="ignore"):
            inv_norm = np.linalg.norm(solve_triangular(R, np.eye(R.shape[0])))
        if np.isfinite(inv_norm) and 1.0 / inv_norm > RANK_TOLERANCE * np.linalg.norm(R):
            return R.shape[0]
    s = np.linalg.svd(R, compute_uv=False)
    return int(np.sum(s > RANK_TOLERANCE * max(s.max(), 1e-300))) if s.size else 0


def _regress(L: np.ndarray, rows: slice, upto: int) -> np.ndarray:
    """Coefficients of rows ``rows`` of ``H`` regressed on rows ``[0, upto)`` (rank-revealing).

    ``L`` is lower triangular, so the regression is a triangular solve with ``L[:upto, :upto]``
    when that block is well conditioned (LAPACK's estimate; the same solution as the SVD to
    rounding, at a fraction of its cost); otherwise the SVD with its rank cut-off."""
    T = L[rows, :upto]
    P = L[:upto, :upto]
    rcond, info = lapack.dtrcon(np.asfortranarray(P), norm="1", uplo="L", diag="N")
    if info == 0 and rcond > 1e-8:
        return solve_triangular(P, T.T, lower=True, trans="T").T
    # complete orthogonal decomposition (pivoted QR): rank-revealing like the SVD, several times faster
    coef, *_ = lstsq(P.T, T.T, cond=1e-10, lapack_driver="gelsy", check_finite=False)
    return coef.T


def _sqrt_inv(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w, V = np.linalg.eigh((S + S.T) / 2)
    w = np.maximum(w, 1e-14 * max(w.max(), 1e-300))
    return (V / np.sqrt(w)) @ V.T, (V * np.sqrt(w)) @ V.T


class Subspace:
    """Weighted SVD of the oblique projection and everything derived from it.

    What scoring a candidate order needs (``O_i``, the projector onto the orthogonal complement of
    ``U_f`` and the SVD) is formed here; ``O_{i-1}``, which only the noise covariances use, on first
    use.  ``L`` is lower triangular, so ``U_f`` (and ``O_i``) vanish beyond their own rows' columns:
    the orthonormal basis of ``U_f``'s row space is the QR factor of its nonzero columns (its rank by
    the singular values of the triangular factor, which are ``U_f``'s), and the weighted matrix is
    reduced to its triangular factor before its SVD (the same ``U`` and singular values).

    Parameters
    ----------
    L : ndarray (2i(m+p), 2i(m+p)), lower-triangular factor
    horizon : int, block rows ``i``
    m, p : int, inputs and outputs
    weight : str, one of ``WEIGHTS``
    """

    def __init__(self, L: np.ndarray, horizon: int, m: int, p: int, weight: str, constant: bool = False):
        if weight not in WEIGHTS:
            raise ValueError(f"weight must be one of {WEIGHTS}, got {weight!r}")
        i = int(horizon)
        self.i, self.m, self.p = i, m, p
        self.L = L
        k = L.shape[0]
        c = int(bool(constant))
        up, uf = slice(0, m * i), slice(m * i, 2 * m * i + c)  # the constant row counts as a future input
        yp, yf = slice(2 * m * i + c, 2 * m * i + c + p * i), slice(2 * m * i + c + p * i, k)
        self.rows = dict(up=up, uf=uf, yp=yp, yf=yf)
        self.constant = c
        # O_i = Y_f /_{U_f} W_p
        th = _regress(L, yf, yf.start)
        self.Oi = th[:, up] @ L[up] + th[:, yp] @ L[yp]
        # orthonormal basis Vu (k, r) of the row space of U_f
        Uf = L[uf]
        cols = uf.stop if not Uf[:, uf.stop:].any() else k  # lower triangular: nothing beyond
        Q, R = np.linalg.qr(Uf[:, :cols].T)
        r = _rank(R)
        self.input_rank = r
        self.input_rows = Uf.shape[0]  # m i future inputs, plus the constant row when offsets are estimated
        if r < Uf.shape[0]:  # rank deficient: the right singular vectors of the leading singular values
            Q = np.linalg.svd(Uf[:, :cols], full_matrices=False)[2][:r].T
        self._Vu = np.zeros((k, r))
        self._Vu[:cols] = Q
        W1inv = np.eye(p * i)
        if weight == "n4sid":
            M = self.Oi
        elif weight == "moesp":
            M = self._perp(self.Oi)
        else:  # cva
            Yperp = self._perp(L[yf])
            W1, W1inv = _sqrt_inv(Yperp @ Yperp.T)
            M = W1 @ self._perp(self.Oi)
        # M = (R^T) Q^T for the QR of M^T: the same U and singular values from the small R
        R = np.linalg.qr(M.T, mode="r") if M.shape[1] > M.shape[0] else M.T
        U, s, _ = np.linalg.svd(R.T, full_matrices=False)
        self.U, self.s, self.W1inv = U, s, W1inv

    def _perp(self, X: np.ndarray) -> np.ndarray:
        """``X Pi_{U_f^perp}``: the rows of ``X`` with their part in the row space of ``U_f`` removed."""
        Vu = self._Vu
        return X - (X @ Vu) @ Vu.T

    @property
    def Pperp(self) -> np.ndarray:
        """Projector (k, k) onto the orthogonal complement of the row space of ``U_f``."""
        return np.eye(self.L.shape[0]) - self._Vu @ self._Vu.T

    @functools.cached_property
    def Oim1(self) -> np.ndarray:
        """``O_{i-1} = Y_{i+1..2i-1} /_{U_{i+1..2i-1}} [U_0..i; Y_0..i]`` (for the noise covariances)."""
        L, i, m, p = self.L, self.i, self.m, self.p
        yfm = slice(self.rows["yf"].start + p, L.shape[0])
        th1 = _regress(L, yfm, yfm.start)
        u0i = slice(0, m * (i + 1))
        y0i = slice(self.rows["yp"].start, self.rows["yp"].start + p * (i + 1))
        return th1[:, u0i] @ L[u0i] + th1[:, y0i] @ L[y0i]

    @property
    def singular_values(self) -> np.ndarray:
        return self.s.copy()

    def max_order(self) -> int:
        """Largest order the horizon supports: ``p i - p`` (shift invariance needs ``Gamma_{i-1}`` full rank)."""
        return self.p * (self.i - 1)

    def gamma(self, n: int) -> np.ndarray:
        """Extended observability matrix (p i, n) of order ``n``."""
        return self.W1inv @ self.U[:, :n] * np.sqrt(self.s[:n])

    def ac(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``(A (n, n), C (p, n))`` of order ``n`` by shift invariance."""
        G = self.gamma(n)
        p = self.p
        A, *_ = np.linalg.lstsq(G[:-p], G[p:], rcond=None)
        return A, G[:p].copy()

    def noise_covariances(self, A: np.ndarray, C: np.ndarray) -> np.ndarray:
        """Joint covariance ``[[Q, S], [S^T, R]]`` ((n+p), (n+p)) of the state-sequence residuals.

        States ``X_i = Gamma_i^+ O_i`` and ``X_{i+1} = Gamma_{i-1}^+ O_{i-1}`` in the
        basis of ``(A, C)`` (which must be the one returned by :meth:`ac`);
        ``B`` and ``D`` of the residual fit are least squares on ``u_i``.
        """
        n, p, m = A.shape[0], self.p, self.m
        G = self.gamma(n)
        Xi = np.linalg.pinv(G) @ self.Oi
        Xi1 = np.linalg.pinv(G[:-p]) @ self.Oim1
        ui = self.L[self.rows["uf"].start : self.rows["uf"].start + m]
        if self.constant:
            ui = np.vstack([ui, self.L[self.rows["uf"].stop - 1]])
        yi = self.L[self.rows["yf"].start : self.rows["yf"].start + p]
        lhs = np.vstack([Xi1 - A @ Xi, yi - C @ Xi])
        coef, *_ = np.linalg.lstsq(ui.T, lhs.T, rcond=1e-10)
        res = lhs - coef.T @ ui
        return res @ res.T
