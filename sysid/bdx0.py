"""B, D, the output intercept and every segment's initial state by one linear least-squares problem.

With ``A`` and ``C`` fixed, the output of segment ``s`` is linear in the
unknowns::

    y_s[k] = C A^k x0_s + sum_{j<k} C A^(k-1-j) B u_s[j] + D u_s[k] + c

The regressors are generated on the modal form of ``A`` with first-order
recursive filters (:func:`scipy.signal.lfilter`) chunk by chunk, and absorbed
by streaming QR: each segment's ``x0_s`` is eliminated by its own triangular
factor and the shared unknowns ``(B, D, c)`` are solved from the stacked
reduced factors -- exactly the joint least-squares solution, in memory
bounded by the chunk length.  Optional linear equality constraints on
``(B, D)`` (unit DC gain, zero ``C B``) are imposed by the null-space method.

Arrays are ``(n_samples, n_channels)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from .hankel import StreamingR

CHUNK = 32768


@dataclass(frozen=True)
class BDX0:
    """Result of :func:`fit_bdx0`.

    Attributes
    ----------
    B : ndarray (n, m);  D : ndarray (p, m);  c : ndarray (p,), output intercept [m]
    x0s : tuple of ndarray (n,), initial state of every segment
    """

    B: np.ndarray
    D: np.ndarray
    c: np.ndarray
    x0s: tuple


class _Modal:
    """Modal form of ``(A, C)`` for fast filtering; falls back to a state loop if ill-conditioned."""

    def __init__(self, A: np.ndarray, C: np.ndarray):
        self.A, self.C = A, C
        self.n, self.p = A.shape[0], C.shape[0]
        lam, V = np.linalg.eig(A)
        self.ok = bool(np.all(np.isfinite(V))) and np.linalg.cond(V) < 1e8
        if self.ok:
            Vinv = np.linalg.inv(V)
            self.lam = lam
            self.logl = np.log(lam.astype(complex))
            # M[a, i, j] = (C V)[i, a] * Vinv[a, j]
            self.M = (C @ V).T[:, :, None] * Vinv[:, None, :]

    def forced_states(self, u: np.ndarray, zi):
        """Modal states Z[k, a, b] = sum_{j<k} lam_a^(k-1-j) u_b[j] (+ carried state)."""
        L, m = u.shape
        Z = np.empty((L, self.n, m), dtype=complex)
        zf = np.empty((self.n, m), dtype=complex)
        for a in range(self.n):
            init = np.zeros((1, m), complex) if zi is None else zi[a][None, :]
            Z[:, a, :], out = lfilter([0.0, 1.0], [1.0, -self.lam[a]], u.astype(complex), axis=0, zi=init)
            zf[a] = out[0]
        return Z, zf

    def regressors(self, u: np.ndarray, k0: int, zi):
        """Chunk regressors: x0 (L, p, n), B (L, p, n, m) and the carried filter state."""
        L, m = u.shape
        n, p = self.n, self.p
        if self.ok:
            Z, zf = self.forced_states(u, zi)
            PhiB = (Z.transpose(0, 2, 1).reshape(L * m, n) @ self.M.reshape(n, p * n)).real
            PhiB = PhiB.reshape(L, m, p, n).transpose(0, 2, 3, 1)
            k = np.arange(k0, k0 + L)
            pw = np.exp(np.outer(k, self.logl))
            Phix = (pw @ self.M.reshape(n, p * n)).real.reshape(L, p, n)
            return Phix, PhiB, zf
        # state loop: S[k] = sum_{j<k} A^(k-1-j) (u[j]^T kron I_n)  (n, n*m);  P[k] = A^k
        S, P = (np.zeros((n, n * m)), np.linalg.matrix_power(self.A, k0)) if zi is None else zi
        PhiB = np.empty((L, p, n, m))
        Phix = np.empty((L, p, n))
        eye = np.eye(n)
        for t in range(L):
            PhiB[t] = (self.C @ S).reshape(p, m, n).transpose(0, 2, 1)
            Phix[t] = self.C @ P
            S = self.A @ S + np.kron(u[t], eye)
            P = self.A @ P
        return Phix, PhiB, (S, P)

    def forced_output(self, u: np.ndarray, B: np.ndarray, zi):
        """C x_forced[k] for a chunk (L, p) and the carried state."""
        if self.ok:
            Z, zf = self.forced_states(u, zi)
            # y[k] = sum_a CV[:, a] sum_b Z[k,a,b] (Vinv B)[a,b] = sum_{a,j,b} M[a,:,j] Z[k,a,b] B[j,b]
            W = np.einsum("kab,jb->kaj", Z, B)
            y = np.einsum("kaj,aij->ki", W, self.M).real
            return y, zf
        x = np.zeros(self.n) if zi is None else zi
        y = np.empty((u.shape[0], self.p))
        for t in range(u.shape[0]):
            y[t] = self.C @ x
            x = self.A @ x + B @ u[t]
        return y, x

    def free_response(self, k0: int, L: int):
        """C A^k for k0 <= k < k0 + L: (L, p, n)."""
        if self.ok:
            k = np.arange(k0, k0 + L)
            pw = np.exp(np.outer(k, self.logl))
            return (pw @ self.M.reshape(self.n, self.p * self.n)).real.reshape(L, self.p, self.n)
        out = np.empty((L, self.p, self.n))
        P = self.C @ np.linalg.matrix_power(self.A, k0)
        for t in range(L):
            out[t] = P
            P = P @ self.A
        return out


def _layout(n, m, p, d_zero, intercept):
    sizes = {"B": n * m, "D": 0 if d_zero else p * m, "c": p if intercept else 0}
    offs, o = {}, 0
    for k, v in sizes.items():
        offs[k] = slice(o, o + v)
        o += v
    return offs, o


def fit_bdx0(A, C, segments, *, d_zero=True, intercept=True, constraints=None, chunk=CHUNK) -> BDX0:
    """Joint least squares for ``B``, ``D``, intercept ``c`` and each segment's ``x0``.

    Parameters
    ----------
    A : ndarray (n, n), C : ndarray (p, n), discrete
    segments : list of (u (N_s, m), y (N_s, p))
    d_zero : bool, fix ``D = 0``
    intercept : bool, estimate a constant output offset ``c``
    constraints : list of (E_B (r, n*m), E_D (r, p*m) or None, f (r,)) or None
        Linear equalities ``E_B vec(B) + E_D vec(D) = f`` (row-major vec).

    Returns
    -------
    BDX0
    """
    A = np.asarray(A, float)
    C = np.asarray(C, float)
    n, p = A.shape[0], C.shape[0]
    m = segments[0][0].shape[1]
    offs, q = _layout(n, m, p, d_zero, intercept)
    modal = _Modal(A, C)
    shared = StreamingR(q + 1)
    tops = []
    for u, y in segments:
        acc = StreamingR(n + q + 1)
        zi = None
        for k0 in range(0, u.shape[0], chunk):
            uc, yc = u[k0 : k0 + chunk], y[k0 : k0 + chunk]
            L = uc.shape[0]
            Phix, PhiB, zi = modal.regressors(uc, k0, zi)
            rows = np.zeros((L, p, n + q + 1))
            rows[:, :, :n] = Phix
            rows[:, :, n + offs["B"].start : n + offs["B"].stop] = PhiB.reshape(L, p, n * m)
            if not d_zero:
                Dblk = np.zeros((L, p, p, m))
                for i in range(p):
                    Dblk[:, i, i, :] = uc
                rows[:, :, n + offs["D"].start : n + offs["D"].stop] = Dblk.reshape(L, p, p * m)
            if intercept:
                rows[:, :, n + offs["c"].start : n + offs["c"].stop] = np.eye(p)[None]
            rows[:, :, -1] = yc
            acc.add(rows.reshape(L * p, -1))
        Rs = acc.factor()
        tops.append(Rs[:n])
        shared.add(Rs[n:, n:])
    R = shared.factor()
    theta = _solve_constrained(R[:q, :q], R[:q, q], constraints, offs, q)
    B = theta[offs["B"]].reshape(n, m)
    D = np.zeros((p, m)) if d_zero else theta[offs["D"]].reshape(p, m)
    c = theta[offs["c"]] if intercept else np.zeros(p)
    x0s = []
    for top in tops:
        rhs = top[:, -1] - top[:, n:-1] @ theta
        x0, *_ = np.linalg.lstsq(top[:, :n], rhs, rcond=1e-12)
        x0s.append(x0)
    return BDX0(B=B, D=D, c=c, x0s=tuple(x0s))


def _solve_constrained(R, r, constraints, offs, q):
    if not constraints:
        theta, *_ = np.linalg.lstsq(R, r, rcond=1e-12)
        return theta
    rows, rhs = [], []
    for EB, ED, f in constraints:
        E = np.zeros((np.shape(f)[0], q))
        E[:, offs["B"]] = EB
        if ED is not None and offs["D"].stop > offs["D"].start:
            E[:, offs["D"]] = ED
        rows.append(E)
        rhs.append(np.asarray(f, float))
    E = np.vstack(rows)
    f = np.concatenate(rhs)
    theta_p, *_ = np.linalg.lstsq(E, f, rcond=1e-12)
    _, s, Vt = np.linalg.svd(E)
    rank = int(np.sum(s > 1e-10 * max(s.max(), 1e-300)))
    N = Vt[rank:].T
    z, *_ = np.linalg.lstsq(R @ N, r - R @ theta_p, rcond=1e-12)
    return theta_p + N @ z


def simulate_segment(A, B, C, D, c, u, x0, modal=None, chunk=CHUNK) -> np.ndarray:
    """Output (N, p) of the discrete model from ``x0`` with intercept ``c``."""
    modal = modal or _Modal(np.asarray(A, float), np.asarray(C, float))
    out = np.empty((u.shape[0], C.shape[0]))
    zi = None
    for k0 in range(0, u.shape[0], chunk):
        uc = u[k0 : k0 + chunk]
        yf, zi = modal.forced_output(uc, B, zi)
        out[k0 : k0 + uc.shape[0]] = yf + modal.free_response(k0, uc.shape[0]) @ x0 + uc @ D.T + c
    return out


def estimate_x0_segment(A, B, C, D, c, u, y, modal=None, chunk=CHUNK) -> np.ndarray:
    """Least-squares initial state (n,) of one segment with the model fixed."""
    modal = modal or _Modal(np.asarray(A, float), np.asarray(C, float))
    n = A.shape[0]
    forced = simulate_segment(A, B, C, D, c, u, np.zeros(n), modal, chunk)
    acc = StreamingR(n + 1)
    for k0 in range(0, u.shape[0], chunk):
        L = min(chunk, u.shape[0] - k0)
        O = modal.free_response(k0, L)
        e = (y[k0 : k0 + L] - forced[k0 : k0 + L])[:, :, None]
        acc.add(np.concatenate([O, e], axis=2).reshape(L * C.shape[0], n + 1))
    R = acc.factor()
    x0, *_ = np.linalg.lstsq(R[:n, :n], R[:n, n], rcond=1e-12)
    return x0
