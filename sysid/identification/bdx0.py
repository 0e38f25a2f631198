"""B, D, the output intercept and every segment's initial state by one linear least-squares problem.

With ``A`` and ``C`` fixed, the output of segment ``s`` is linear in the
unknowns::

    y_s[k] = C A^k x0_s + sum_{j<k} C A^(k-1-j) B u_s[j] + D u_s[k] + c

The regressors are generated on the real modal form of ``A``, in blocks of
``BLOCK`` samples (one matrix product per chunk; the blocks' start states by a
first-order recursion per mode), and either absorbed by streaming QR -- each
segment's ``x0_s`` eliminated by its own triangular factor, the shared unknowns
``(B, D, c)`` solved from the stacked reduced factors -- or, by default, summed
into the equilibrated normal equations, whose Gram matrix is formed without the
per-sample regressors: from the Gram matrix of the block vectors on a long segment
(:func:`_block_gram`), from the per-sample modal states of many short segments at
once (:func:`_sample_grams`: the pieces a search fits every candidate on).  Both
give exactly the joint least-squares solution, in memory bounded by the chunk
length.  Optional linear equality constraints on ``(B, D)`` (unit DC gain, zero
``C B``) are imposed by the null-space method.

An output may instead have one offset per segment (each flight's own trim): ``p`` constant
states next to ``A`` whose initial values are the offsets (:func:`per_segment_offsets`), or,
for choosing per output between the two, every assignment solved from Gram matrices formed
once (:class:`OffsetProblem`).

Arrays are ``(n_samples, n_channels)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import blas
from scipy.signal import lfilter

from sysid.identification.hankel import StreamingR

CHUNK = 32768
BLOCK = 16
"""Samples per block of the modal filter (:meth:`_Modal._filter`)."""
SHORT = 2048
"""Segments of at most this many samples have their Gram matrix formed from per-sample vectors,
several at once (:func:`_sample_grams`); longer ones block by block (:func:`_block_gram`), whose
fixed cost is that of about this many samples."""
MIN_LEAVE_ONE_OUT = 3
"""Fewest segments for which :func:`fit_bdx0` reports leave-one-segment-out solutions."""


@dataclass(frozen=True)
class BDX0:
    """Result of :func:`fit_bdx0`.

    Attributes
    ----------
    B : ndarray (n, m);  D : ndarray (p, m);  c : ndarray (p,), output intercept [m]
    x0s : tuple of ndarray (n,), initial state of every segment
    leave_one_out : tuple of (B, D), with ``leave_one_out=True`` and at least
        ``MIN_LEAVE_ONE_OUT`` segments: the solution without segment ``s``, for each ``s``
        (what each flight contributes: a gain that changes sign when one flight is left
        out is not determined by the data); else empty
    leave_one_out_c : tuple of ndarray (p,), the intercept of each leave-one-out solution
    leave_one_out_x0s : tuple of tuple of ndarray (n,): for each left-out ``s``, every segment's
        initial state under that solution (what a per-segment quantity carried by the states,
        such as a flight's own offset, would be without ``s``)
    residual_ss : float or None, the residual sum of squares over all segments' samples and outputs
        (``sum ||y - y_hat||^2`` of the fitted model from the fitted x0s), from the normal equations
        (``[theta; -1]^T H [theta; -1]``, no simulation); None on the QR path
    """

    B: np.ndarray
    D: np.ndarray
    c: np.ndarray
    x0s: tuple
    leave_one_out: tuple = ()
    leave_one_out_c: tuple = ()
    residual_ss: float | None = None
    leave_one_out_x0s: tuple = ()


class _Modal:
    """Real modal form of ``(A, C)`` for fast filtering; falls back to a state loop if ill-conditioned.

    With ``A = V diag(lam) V^-1`` and ``M[a] = (C V)[:, a] Vinv[a, :]``, the
    response ``C A^k`` is ``Re sum_a M[a] lam_a^k``; a complex pair contributes
    ``2 Re(M[a] lam_a^k)``, so one filter per pair and real arithmetic suffice.
    """

    def __init__(self, A: np.ndarray, C: np.ndarray):
        self.A, self.C = A, C
        self.n, self.p = A.shape[0], C.shape[0]
        lam, V = np.linalg.eig(A)
        self.ok = bool(np.all(np.isfinite(V))) and np.linalg.cond(V) < 1e8
        if not self.ok:
            return
        Vi = np.linalg.inv(V)
        self.eig = (lam, V, Vi)  # A = V diag(lam) Vi, for :func:`sysid.identification.order.heldout_fit`
        M = (C @ V).T[:, :, None] * Vi[:, None, :]  # (n, p, n)
        reps, parts, rows = [], [], []
        a = 0
        while a < self.n:
            if lam[a].imag == 0:
                reps.append((lam[a].real, False))
                rows.append(M[a].real)
                a += 1
            else:
                if a + 1 >= self.n or lam[a + 1] != np.conj(lam[a]):
                    self.ok = False
                    return
                z = lam[a] if lam[a].imag > 0 else lam[a + 1]
                Ma = M[a] if lam[a].imag > 0 else M[a + 1]
                reps.append((z, True))
                parts.append(len(rows))
                rows.extend([2 * Ma.real, -2 * Ma.imag])
                a += 2
        self.reps = reps
        self.Mr = np.array(rows)  # (n, p, n), real
        self.Mflat = self.Mr.reshape(self.n, self.p * self.n)

    def _blocks(self):
        """The real modal form ``x[k+1] = Ar x[k] + e u[k]`` (``Ar`` block diagonal: a real mode, or
        ``[[Re z, -Im z], [Im z, Re z]]`` for a pair, whose state is ``(Re, Im)`` of the complex
        filter) in blocks of ``BLOCK`` samples: ``K`` ((b + n), b n) maps a block's inputs and its
        start state to its states (row ``i < b``: input ``i``; row ``b + r``: start state ``r``;
        column ``j n + r``: state ``r`` at sample ``j``), ``E`` (b, n) maps its inputs to the next
        block's start state, ``zb`` the mode factors ``lam^b`` that carry the start states."""
        if getattr(self, "_K", None) is not None:
            return self._K, self._E
        n, b = self.n, BLOCK
        Ar, e = np.zeros((n, n)), np.zeros(n)
        r = 0
        for z, cplx in self.reps:
            e[r] = 1.0
            if cplx:
                Ar[r : r + 2, r : r + 2] = [[z.real, -z.imag], [z.imag, z.real]]
                r += 2
            else:
                Ar[r, r] = z
                r += 1
        powers = [np.eye(n)]
        for _ in range(b):
            powers.append(Ar @ powers[-1])
        pe = np.array([P @ e for P in powers])  # (b + 1, n): Ar^t e
        K = np.zeros((b + n, b * n))
        for j in range(b):
            for i in range(j):
                K[i, j * n : (j + 1) * n] = pe[j - 1 - i]
            K[b:, j * n : (j + 1) * n] = powers[j].T
        self.Ar, self.e = Ar, e
        self._E = pe[b - 1 :: -1][:b].copy()  # E[i] = Ar^(b-1-i) e
        self._zb = [z ** b for z, _ in self.reps]
        self._K = K
        return self._K, self._E

    def _filter(self, u: np.ndarray, zi):
        """Real modal states ``Z (m, L, n)`` of a chunk ``u (L, m)`` (``Z[b, k]``: the states driven
        by input ``b`` alone, real modes then (Re, Im) of each complex pair) and the state after the
        chunk ``(n, m)``, from the start state ``zi`` ``(n, m)`` (None: zero).

        Block-wise: the start states of blocks of ``BLOCK`` samples follow one first-order
        recursion per mode (:func:`scipy.signal.lfilter` over the blocks, ``lam^b``), and every
        block's states are one matrix product of its inputs and start state (:meth:`_blocks`):
        level-3 BLAS instead of a recursion per sample, mode and input."""
        L, m = u.shape
        n, b = self.n, BLOCK
        K, E = self._blocks()
        nb = -(-L // b)
        U = np.zeros((m, nb * b))
        U[:, :L] = u.T
        D = (U.reshape(m * nb, b) @ E).reshape(m, nb, n)  # each block's drive of the next block's start
        W = np.empty((m, nb, b + n))
        W[:, :, :b] = U.reshape(m, nb, b)
        X = W[:, :, b:]  # start state of every block
        x0 = np.zeros((m, n)) if zi is None else zi.T
        r = 0
        for (z, cplx), zb in zip(self.reps, self._zb):
            if cplx:
                c0 = x0[:, r] + 1j * x0[:, r + 1]
                if nb > 1:
                    rec = lfilter([1.0], [1.0, -zb], D[:, :-1, r] + 1j * D[:, :-1, r + 1], axis=1,
                                  zi=(zb * c0)[:, None])[0]
                    X[:, 1:, r], X[:, 1:, r + 1] = rec.real, rec.imag
                X[:, 0, r], X[:, 0, r + 1] = c0.real, c0.imag
                r += 2
            else:
                if nb > 1:
                    X[:, 1:, r] = lfilter([1.0], [1.0, -zb.real], D[:, :-1, r], axis=1,
                                          zi=(zb.real * x0[:, r])[:, None])[0]
                X[:, 0, r] = x0[:, r]
                r += 1
        Z = (W.reshape(m * nb, b + n) @ K).reshape(m, nb * b, n)[:, :L]
        zf = self.Ar @ Z[:, L - 1].T + np.outer(self.e, u[L - 1])
        return Z, zf

    def _powers(self, k0: int, L: int) -> np.ndarray | None:
        """Pr (L, n) with ``C A^k = Pr[k] @ Mflat``; None once every mode has decayed below 1e-20."""
        if self.decayed(k0):
            return None
        return self._powers_at(np.arange(k0, k0 + L))

    def decayed(self, k0: int) -> bool:
        """Every mode's ``|lam|^k0`` below 1e-20: the free response is zero from sample ``k0`` on."""
        rho = max(abs(z) for z, _ in self.reps)
        return bool(rho < 1 and k0 * np.log(max(rho, 1e-300)) < np.log(1e-20))

    def _powers_at(self, t: np.ndarray) -> np.ndarray:
        """``Ar^t e`` for the integer times ``t``: (len(t), n), real ``lam^t``, (Re, Im) of ``z^t``."""
        k = np.asarray(t, dtype=float)
        cols = []
        for z, cplx in self.reps:
            if cplx:
                w = np.exp(k * np.log(z))
                cols.extend([w.real, w.imag])
            elif z == 0:
                cols.append((k == 0).astype(float))
            else:
                cols.append(np.sign(z) ** np.asarray(t) * np.exp(k * np.log(abs(z))))
        return np.column_stack(cols)

    def _sample_maps(self, m: int, p: int) -> np.ndarray:
        """``A (BLOCK, dim, dw)``: the per-sample vector ``v = [Z (input-major) | u | 1 | y | P]``
        (dim = n m + m + 1 + p + n) of sample ``j`` of a block is ``A[j] @ w`` with the block vector
        ``w = [u (b m, sample-major) | y (b p) | 1 | X (m n, the start state per input) | S (n, the
        free response's start)]`` (dw = b (m + p) + 1 + m n + n) -- see :func:`_block_gram`."""
        key = (m, p)
        cache = self.__dict__.setdefault("_maps", {})
        if key in cache:
            return cache[key]
        K, _ = self._blocks()
        n, b = self.n, BLOCK
        nm = n * m
        iu, ione, iy, iP = nm, nm + m, nm + m + 1, nm + m + 1 + p
        wy, wone, wx, ws = b * m, b * (m + p), b * (m + p) + 1, b * (m + p) + 1 + nm
        A = np.zeros((b, iP + n, ws + n))
        for j in range(b):
            Kj = K[:, j * n : (j + 1) * n]  # (b + n, n): inputs, then start state -> states at j
            for c in range(m):
                A[j, c * n : (c + 1) * n, c : wy : m] = Kj[:b].T
                A[j, c * n : (c + 1) * n, wx + c * n : wx + (c + 1) * n] = Kj[b:].T
                A[j, iu + c, j * m + c] = 1.0
            A[j, ione, wone] = 1.0
            for c in range(p):
                A[j, iy + c, wy + j * p + c] = 1.0
            A[j, iP:, ws:] = Kj[b:].T
        cache[key] = A
        return A

    def regressors(self, u: np.ndarray, k0: int, zi, out: np.ndarray, bcols: slice, xcols: slice):
        """Write chunk regressors into ``out (L, p, w)``: x0 at ``xcols``, B at ``bcols`` in
        input-major order (column ``b n + j`` is ``B[j, b]``)."""
        L, m = u.shape
        n, p = self.n, self.p
        if self.ok:
            Z, zf = self._filter(u, zi)
            for b in range(m):
                s = bcols.start + b * n
                out[:, :, s : s + n] = (Z[b] @ self.Mflat).reshape(L, p, n)
            P = self._powers(k0, L)
            out[:, :, xcols] = 0.0 if P is None else (P @ self.Mflat).reshape(L, p, n)
            return zf
        # state loop: S[k] = sum_{j<k} A^(k-1-j) [u_0[j] I, u_1[j] I, ...]  (n, m*n);  P[k] = A^k
        S, P = (np.zeros((n, m * n)), np.linalg.matrix_power(self.A, k0)) if zi is None else zi
        eye = np.eye(n)
        for t in range(L):
            out[t, :, bcols] = self.C @ S
            out[t, :, xcols] = self.C @ P
            S = self.A @ S + np.kron(u[t], eye)
            P = self.A @ P
        return (S, P)

    def forced_output(self, u: np.ndarray, B: np.ndarray, zi):
        """C x_forced[k] for a chunk (L, p) and the carried state."""
        if self.ok:
            Z, zf = self._filter(u, zi)
            Q = np.einsum("rij,jb->bri", self.Mr, B)  # (m, n, p)
            return sum(Z[b] @ Q[b] for b in range(u.shape[1])), zf
        return self._blocked_forced(u, np.asarray(B, float), zi)

    def free_response(self, k0: int, L: int):
        """C A^k for k0 <= k < k0 + L: (L, p, n)."""
        if self.ok:
            P = self._powers(k0, L)
            if P is None:
                return np.zeros((L, self.p, self.n))
            return (P @ self.Mflat).reshape(L, self.p, self.n)
        O, Ab = self._state_blocks()
        b = O.shape[0]
        nb = -(-L // b)
        if nb == 0:
            return np.empty((0, self.p, self.n))
        S = np.empty((nb, self.n, self.n))  # A^(k0 + j b): the start of every block
        S[0] = np.linalg.matrix_power(self.A, k0)
        for j in range(1, nb):
            S[j] = S[j - 1] @ Ab
        return np.matmul(O.reshape(b * self.p, self.n)[None], S).reshape(nb * b, self.p, self.n)[:L]

    # -- the state-space path, when the modal form does not apply (a defective A: a delay chain)
    def _state_blocks(self):
        """``O`` (BLOCK, p, n) with ``O[t] = C A^t``, and ``A^BLOCK``: a block's outputs from its start state."""
        if getattr(self, "_O", None) is None:
            P = [np.eye(self.n)]
            for _ in range(BLOCK):
                P.append(self.A @ P[-1])
            self._O, self._Ab = np.array([self.C @ Pt for Pt in P[:BLOCK]]), P[BLOCK]
        return self._O, self._Ab

    def _blocked_forced(self, u: np.ndarray, B: np.ndarray, zi):
        """:meth:`forced_output` by the state-space form in blocks of ``BLOCK`` samples: every block's
        start state follows ``x_{j+1} = A^b x_j + Gamma u_j`` (one small product per block), and its
        outputs are one product of the start states and inputs with the block's observability and
        Toeplitz maps (level-3 BLAS, no loop over samples)."""
        L, m = u.shape
        n, p = self.n, self.p
        if L == 0:
            return np.empty((0, p)), (np.zeros(n) if zi is None else np.asarray(zi, float))
        O, Ab = self._state_blocks()
        b = O.shape[0]
        nb = -(-L // b)
        U = np.zeros((nb * b, m))
        U[:L] = u
        Ub = U.reshape(nb, b * m)
        AB = [B]  # A^t B
        for _ in range(b - 1):
            AB.append(self.A @ AB[-1])
        Gam = np.hstack(AB[::-1])  # (n, b m): input s of a block -> the next block's start, A^(b-1-s) B
        T = np.zeros((b * p, b * m))  # output t of a block from its input s < t: C A^(t-1-s) B
        for t in range(1, b):
            for s in range(t):
                T[t * p : (t + 1) * p, s * m : (s + 1) * m] = self.C @ AB[t - 1 - s]
        drive = Ub @ Gam.T
        X = np.empty((nb, n))
        x = np.zeros(n) if zi is None else np.asarray(zi, float)
        AbT = Ab.T
        for j in range(nb):
            X[j] = x
            x = x @ AbT + drive[j]
        y = (X @ O.reshape(b * p, n).T + Ub @ T.T).reshape(nb * b, p)[:L]
        x = X[-1]
        for s in range((nb - 1) * b, L):  # the state after the last sample (the padding not applied)
            x = self.A @ x + B @ u[s]
        return y, x


def _layout(n, m, p, d_zero, intercept):
    sizes = {"B": n * m, "D": 0 if d_zero else p * m, "c": p if intercept else 0}
    offs, o = {}, 0
    for k, v in sizes.items():
        offs[k] = slice(o, o + v)
        o += v
    return offs, o


def fit_bdx0(A, C, segments, *, d_zero=True, intercept=True, constraints=None, chunk=CHUNK,
             method="auto", leave_one_out=False) -> BDX0:
    """Joint least squares for ``B``, ``D``, intercept ``c`` and each segment's ``x0``.

    Parameters
    ----------
    A : ndarray (n, n), C : ndarray (p, n), discrete
    segments : list of (u (N_s, m), y (N_s, p))
    d_zero : bool, fix ``D = 0``
    intercept : bool, estimate a constant output offset ``c``
    constraints : list of (E_B (r, n*m), E_D (r, p*m) or None, f (r,)) or None
        Linear equalities ``E_B vec(B) + E_D vec(D) = f`` (row-major vec).
    method : {'auto', 'qr', 'normal'}
        'qr': streaming QR of the regressors (backward stable);
        'normal': equilibrated normal equations (one pass of level-3 BLAS), used by
        'auto' unless the equilibrated system is ill-conditioned (then QR).
    leave_one_out : bool, also solve without each segment in turn (``BDX0.leave_one_out``;
        from the per-segment reductions already formed, so it costs one small solve per segment)

    Returns
    -------
    BDX0
    """
    A = np.asarray(A, float)
    C = np.asarray(C, float)
    n, p = A.shape[0], C.shape[0]
    m = segments[0][0].shape[1]
    offs, q = _layout(n, m, p, d_zero, intercept)
    constraints = _internal_constraints(constraints, n, m)
    modal = _Modal(A, C)
    loo = leave_one_out and len(segments) >= MIN_LEAVE_ONE_OUT
    if method in ("auto", "normal"):
        out = _normal(modal, segments, offs, q, n, m, p, d_zero, intercept, constraints, chunk, loo)
        if out is not None:
            return out
    elif method != "qr":
        raise ValueError(f"method must be 'auto', 'qr' or 'normal', got {method!r}")
    shared = StreamingR(q + 1)
    tops, reduced = [], []
    for u, y in segments:
        acc = StreamingR(n + q + 1)
        for rows in _chunks(modal, u, y, offs, n, q, m, p, d_zero, intercept, chunk):
            acc.add(rows)
        Rs = acc.factor()
        tops.append(Rs[:n])
        shared.add(Rs[n:, n:])
        if loo:
            reduced.append(Rs[n:, n:])
    R = shared.factor()
    theta = _solve_constrained(R[:q, :q], R[:q, q], constraints, offs, q)
    def states(th):
        return [np.linalg.lstsq(top[:, :n], top[:, -1] - top[:, n:-1] @ th, rcond=1e-12)[0] for top in tops]

    x0s = states(theta)
    others = []
    for j in range(len(reduced)):
        acc = StreamingR(q + 1)
        for k, Rk in enumerate(reduced):
            if k != j:
                acc.add(Rk)
        Rj = acc.factor()
        others.append(_solve_constrained(Rj[:q, :q], Rj[:q, q], constraints, offs, q))
    return _result(theta, x0s, offs, n, m, p, d_zero, intercept, others, [states(t) for t in others])


def _bd(theta, offs, n, m, p, d_zero):
    B = theta[offs["B"]].reshape(m, n).T
    D = np.zeros((p, m)) if d_zero else theta[offs["D"]].reshape(p, m)
    return B, D


def _result(theta, x0s, offs, n, m, p, d_zero, intercept, others=(), other_x0s=()) -> BDX0:
    B, D = _bd(theta, offs, n, m, p, d_zero)

    def icpt(t):
        return t[offs["c"]] if intercept else np.zeros(p)

    return BDX0(B=B, D=D, c=icpt(theta), x0s=tuple(x0s),
                leave_one_out=tuple(_bd(t, offs, n, m, p, d_zero) for t in others),
                leave_one_out_c=tuple(icpt(t) for t in others),
                leave_one_out_x0s=tuple(tuple(x) for x in other_x0s))


def _chunks(modal, u, y, offs, n, q, m, p, d_zero, intercept, chunk):
    """Regressor rows ``(L p, n + q + 1)`` of one segment, chunk by chunk: [x0 | B | D | c | y]."""
    zi = None
    w = n + q + 1
    bcols = slice(n + offs["B"].start, n + offs["B"].stop)
    for k0 in range(0, u.shape[0], chunk):
        uc, yc = u[k0 : k0 + chunk], y[k0 : k0 + chunk]
        L = uc.shape[0]
        rows = np.empty((L, p, w))
        zi = modal.regressors(uc, k0, zi, rows, bcols, slice(0, n))
        if not d_zero:
            dcols = rows[:, :, n + offs["D"].start : n + offs["D"].stop]
            dcols[...] = 0.0
            for i in range(p):
                dcols[:, i, i * m : (i + 1) * m] = uc
        if intercept:
            rows[:, :, n + offs["c"].start : n + offs["c"].stop] = np.eye(p)[None]
        rows[:, :, -1] = yc
        yield rows.reshape(L * p, w)


def _normal(modal, segments, offs, q, n, m, p, d_zero, intercept, constraints, chunk, loo=False, V=None):
    """Normal-equation solution with x0 eliminated per segment; None if ill-conditioned.
    With ``loo``, also the solutions without each segment (None if one is ill-conditioned).
    ``V``: the segments' per-sample Gram matrices (:func:`_modal_grams`), when already formed."""
    G = _segment_grams(modal, segments, offs, n, q, m, p, d_zero, intercept, chunk, V=V)  # (S, w, w)
    d = np.sqrt(np.maximum(np.diagonal(G, axis1=1, axis2=2), 1e-300))
    Gs = G / (d[:, :, None] * d[:, None, :])
    Gxx = Gs[:, :n, :n]
    ev = np.linalg.eigvalsh(Gxx)
    if np.any(ev[:, 0] <= 1e-10 * ev[:, -1]):
        return None
    S = np.linalg.solve(Gxx, Gs[:, :n, n:])  # (S, n, q+1), scaled
    reduced = (Gs[:, n:, n:] - Gs[:, n:, :n] @ S) * (d[:, n:, None] * d[:, None, n:])
    H = reduced.sum(axis=0)
    theta = _solve_normal(H, constraints, offs, q)
    if theta is None:
        return None
    others = [_solve_normal(rest, constraints, offs, q) for rest in _all_but_one(list(reduced))] if loo else []
    if any(t is None for t in others):
        return None

    def states(th):
        v = np.concatenate([th, [-1.0]])
        return list(-(S @ (v * d[:, n:])[:, :, None])[:, :, 0] / d[:, :n])

    v = np.concatenate([theta, [-1.0]])
    out = _result(theta, states(theta), offs, n, m, p, d_zero, intercept, others, [states(t) for t in others])
    return replace(out, residual_ss=max(0.0, float(v @ H @ v)))


def _all_but_one(terms):
    """For each ``j``, the sum of ``terms`` without ``terms[j]`` (prefix plus suffix sums: no
    cancellation, O(len) additions)."""
    if not terms:
        return []
    zero = np.zeros_like(terms[0])
    prefix, suffix = [zero], [zero]
    for t in terms[:-1]:
        prefix.append(prefix[-1] + t)
    for t in terms[:0:-1]:
        suffix.append(suffix[-1] + t)
    return [prefix[j] + suffix[len(terms) - 1 - j] for j in range(len(terms))]


def _internal_constraints(constraints, n, m):
    """External row-major vec(B) (index ``j m + b``) -> internal input-major (index ``b n + j``)."""
    if not constraints:
        return constraints
    perm = np.array([j * m + b for b in range(m) for j in range(n)])
    return [(np.asarray(EB, float)[:, perm], ED, f) for EB, ED, f in constraints]


def _solve_normal(H, constraints, offs, q):
    """``theta`` from the summed reduced normal matrix ``H`` ((q+1, q+1), last row/column the
    right-hand side); None if the equilibrated system is ill-conditioned."""
    d = np.sqrt(np.maximum(np.diag(H)[:q], 1e-300))
    Hs = H[:q, :q] / np.outer(d, d)
    ev = np.linalg.eigvalsh(Hs)
    if ev[0] <= 1e-10 * ev[-1]:
        return None
    # a triangular factor of the scaled normal matrix stands in for R in the constrained solve
    Rf = np.linalg.cholesky(Hs).T
    rf = np.linalg.solve(Rf.T, H[:q, q] / d)
    scale = _ScaledConstraints(constraints, d, offs, q)
    return _solve_constrained(Rf, rf, scale.constraints, scale.offs, q) / d


@dataclass
class ReducedBDX0:
    """The B/D/intercept problem of some segments with every segment's ``x0`` eliminated locally.

    What a process that reads logs ships for the shared unknowns ``theta = (B, D, c)`` once
    ``A`` and ``C`` are known: for each segment the regressors ``[Phi_x0 | Phi_theta | y]``
    are reduced by eliminating that segment's own ``x0`` (a Schur complement of its Gram
    matrix, and equivalently the trailing block of its QR factor), so only ``(q+1, q+1)``
    matrices leave the process, however many samples and segments it read.  Two
    reductions are kept, so that :func:`solve_reduced` takes exactly the branch
    :func:`fit_bdx0` takes on the same data:

    Attributes
    ----------
    H : ndarray (q+1, q+1), sum over segments of the reduced normal matrices (``'normal'`` path)
    R : ndarray (q+1, q+1), upper-triangular factor of the stacked reduced QR factors (``'qr'`` path)
    normal_ok : bool, every segment's ``x0`` block was well conditioned (else the QR path is used)
    segments : int, segments absorbed;  n, m, p : dimensions;  d_zero, intercept : the layout
    """

    H: np.ndarray
    R: np.ndarray
    normal_ok: bool
    segments: int
    n: int
    m: int
    p: int
    d_zero: bool
    intercept: bool

    def merge(self, other: "ReducedBDX0") -> "ReducedBDX0":
        """The reduction of both sets of segments (sum of ``H``, QR of the stacked ``R``)."""
        key = (self.n, self.m, self.p, self.d_zero, self.intercept)
        if key != (other.n, other.m, other.p, other.d_zero, other.intercept):
            raise ValueError(f"cannot merge B/D reductions of different layouts: {key} vs "
                             f"{(other.n, other.m, other.p, other.d_zero, other.intercept)}")
        acc = StreamingR(self.R.shape[0])
        acc.add(self.R).add(other.R)
        return ReducedBDX0(self.H + other.H, acc.factor(), self.normal_ok and other.normal_ok,
                           self.segments + other.segments, *key)


def reduce_bdx0(A, C, segments, *, d_zero=True, intercept=True, chunk=CHUNK) -> ReducedBDX0:
    """The x0-eliminated B/D/c problem of ``segments`` (list of ``(u, y)``) for fixed ``A``, ``C``.

    Reductions of disjoint segment sets merge (:meth:`ReducedBDX0.merge`) in any order or
    tree; :func:`solve_reduced` on the merged reduction gives the joint least-squares
    ``B, D, c`` of :func:`fit_bdx0` on all the segments (to rounding)."""
    A = np.asarray(A, float)
    C = np.asarray(C, float)
    n, p = A.shape[0], C.shape[0]
    m = segments[0][0].shape[1]
    offs, q = _layout(n, m, p, d_zero, intercept)
    modal = _Modal(A, C)
    H = np.zeros((q + 1, q + 1))
    shared = StreamingR(q + 1)
    ok = True
    for u, y in segments:
        G = _segment_gram(modal, u, y, offs, n, q, m, p, d_zero, intercept, chunk)
        d = np.sqrt(np.maximum(np.diag(G), 1e-300))
        Gs = G / np.outer(d, d)
        Gxx = Gs[:n, :n]
        ev = np.linalg.eigvalsh(Gxx)
        if ev[0] <= 1e-10 * ev[-1]:
            ok = False
        else:
            S = np.linalg.solve(Gxx, Gs[:n, n:])
            H += (Gs[n:, n:] - Gs[n:, :n] @ S) * np.outer(d[n:], d[n:])
        acc = StreamingR(n + q + 1)
        for rows in _chunks(modal, u, y, offs, n, q, m, p, d_zero, intercept, chunk):
            acc.add(rows)
        shared.add(acc.factor()[n:, n:])
    return ReducedBDX0(H, shared.factor(), ok, len(segments), n, m, p, bool(d_zero), bool(intercept))


def solve_reduced(red: ReducedBDX0, constraints=None) -> BDX0:
    """``B, D, c`` from a (merged) :class:`ReducedBDX0`, by the branch :func:`fit_bdx0` 'auto' takes.

    ``constraints`` as in :func:`fit_bdx0`.  The initial states stay where their segments
    were read (``x0s`` is empty); :func:`estimate_x0_segment` recovers one with the final model."""
    n, m, p = red.n, red.m, red.p
    offs, q = _layout(n, m, p, red.d_zero, red.intercept)
    constraints = _internal_constraints(constraints, n, m)
    theta = _solve_normal(red.H, constraints, offs, q) if red.normal_ok else None
    if theta is None:
        theta = _solve_constrained(red.R[:q, :q], red.R[:q, q], constraints, offs, q)
    return _result(theta, [], offs, n, m, p, red.d_zero, red.intercept)


def _syrk(G, X):
    """``G += X^T X`` (upper triangle) for a C-ordered ``X (rows, w)``."""
    return blas.dsyrk(1.0, X.T, beta=1.0, c=G, trans=0, lower=0, overwrite_c=1)


def _block_gram(modal: _Modal, u: np.ndarray, y: np.ndarray, chunk: int) -> np.ndarray:
    """``V = sum_k v_k v_k^T`` over a segment's samples, ``v_k = [Z_k (input-major) | u_k | 1 | y_k |
    P_k]`` (modal states driven by each input, the sample, the modal powers of the free response).

    The samples are taken in blocks of ``BLOCK``: every ``v_k`` of a block is a fixed linear map
    of the block vector ``w = [the block's u and y | 1 | its start state per input | the free
    response's start]`` (:meth:`_Modal._sample_maps`), so only the Gram matrix of the block vectors
    is accumulated (one level-3 product over views of the samples, no per-sample states) and
    ``V = sum_j A_j Omega A_j^T``.  The start states follow one recursion per mode over the blocks.
    A last partial block is added sample by sample."""
    n, b = modal.n, BLOCK
    L_all, m = u.shape
    p = y.shape[1]
    modal._blocks()
    A = modal._sample_maps(m, p)
    E = modal._E
    nm = n * m
    wx = b * (m + p) + 1
    ws = wx + nm
    dw = ws + n
    # E (x) I_m: a block's inputs (sample-major) -> its drive of the next start state (input-major)
    Ek = np.zeros((b * m, nm))
    for c in range(m):
        Ek[c::m, c * n : (c + 1) * n] = E
    Om = np.zeros((dw, dw))  # with the free response's start
    Om0 = np.zeros((ws, ws))  # chunks after it decayed
    x0 = np.zeros(nm)
    step = max(b, (int(chunk) // b) * b)
    V = np.zeros((A.shape[1], A.shape[1]))
    for k0 in range(0, L_all, step):
        uc, yc = u[k0 : k0 + step], y[k0 : k0 + step]
        L = uc.shape[0]
        nb = L // b
        X = np.empty((nb + 1, nm))  # start state of every block (and of the block after)
        X[0] = x0
        if nb:
            Ub = np.ascontiguousarray(uc[: nb * b]).reshape(nb, b * m)
            D = Ub @ Ek
            r = 0
            for (z, cplx), zb in zip(modal.reps, modal._zb):
                if cplx:
                    c0 = X[0, r::n] + 1j * X[0, r + 1 :: n]
                    rec = lfilter([1.0], [1.0, -zb], D[:, r::n] + 1j * D[:, r + 1 :: n], axis=0,
                                  zi=(zb * c0)[None])[0]
                    X[1:, r::n], X[1:, r + 1 :: n] = rec.real, rec.imag
                    r += 2
                else:
                    X[1:, r::n] = lfilter([1.0], [1.0, -zb.real], D[:, r::n], axis=0,
                                          zi=(zb.real * X[0, r::n])[None])[0]
                    r += 1
            free = not modal.decayed(k0)
            w = np.empty((nb, dw if free else ws))
            w[:, : b * m] = Ub
            w[:, b * m : wx - 1] = np.ascontiguousarray(yc[: nb * b]).reshape(nb, b * p)
            w[:, wx - 1] = 1.0
            w[:, wx:ws] = X[:nb]
            if free:
                w[:, ws:] = modal._powers_at(k0 + b * np.arange(nb))
                Om = _syrk(Om, w)
            else:
                Om0 = _syrk(Om0, w)
        x0 = X[nb]
        rest = L - nb * b
        if rest:  # the last partial block, sample by sample
            w = np.zeros(dw)
            w[: rest * m] = uc[nb * b :].ravel()
            w[b * m : b * m + rest * p] = yc[nb * b :].ravel()
            w[wx - 1] = 1.0
            w[wx:ws] = x0
            w[ws:] = modal._powers_at(np.array([k0 + nb * b]))[0]
            v = A[:rest] @ w  # (rest, dim)
            V += v.T @ v
    Om = np.triu(Om) + np.triu(Om, 1).T
    Om[:ws, :ws] += np.triu(Om0) + np.triu(Om0, 1).T
    # V = sum_j A_j Om A_j^T; A_j only selects the block's y_j into v's y rows, so the y columns
    # are gathered, not multiplied: the products run over the u and rest columns alone
    dim = A.shape[1]
    bm, bp = b * m, b * p
    ur = np.r_[0:bm, bm + bp : dw]
    Aur = A[:, :, ur]
    AO = (Aur.reshape(b * dim, ur.size) @ Om[np.ix_(ur, ur)]).reshape(b, dim, ur.size)  # A_j Om
    V += AO.transpose(1, 0, 2).reshape(dim, b * ur.size) @ Aur.transpose(0, 2, 1).reshape(b * ur.size, dim)
    iy = nm + m + 1
    Oy = Om[ur, bm : bm + bp].reshape(ur.size, b, p).transpose(1, 0, 2)  # (b, ur, p): Om[ur, y_j]
    cross = np.matmul(Aur, Oy).sum(axis=0)  # sum_j A_j Om[:, y_j]
    V[:, iy : iy + p] += cross
    V[iy : iy + p, :] += cross.T
    j = bm + np.arange(bp).reshape(b, p)
    V[iy : iy + p, iy : iy + p] += Om[j[:, :, None], j[:, None, :]].sum(axis=0)  # sum_j Om[y_j, y_j]
    return V


def _sample_grams(modal: _Modal, segments, powers=None) -> np.ndarray:
    """``V_s = sum_k v_k v_k^T`` (S, dim, dim) of each segment, ``v_k`` as in :func:`_block_gram`, from
    the per-sample vectors: the segments side by side (zero-padded to the longest), so each mode's
    states come from one filter call for all of them, ``z[k+1] = lam z[k] + u[k]`` from ``z[0] = 0``.
    ``powers``: ``modal._powers_at(arange(K))`` for some ``K`` at least the longest segment, when formed."""
    n = modal.n
    m, p = segments[0][0].shape[1], segments[0][1].shape[1]
    lengths = [u.shape[0] for u, _ in segments]
    L, nm = max(lengths), n * m
    iu, ione, iy, iP = nm, nm + m, nm + m + 1, nm + m + 1 + p
    v = np.zeros((len(segments), L, iP + n))
    for s, (u, y) in enumerate(segments):
        v[s, : u.shape[0], iu:ione] = u
        v[s, : u.shape[0], iy:iP] = y
    U = v[:, :, iu:ione]
    r = 0
    for z, cplx in modal.reps:  # column c n + r: state r driven by input c
        Z = lfilter([0.0, 1.0], [1.0, -z], U, axis=1)
        if cplx:
            v[:, :, r:nm:n], v[:, :, r + 1 : nm : n] = Z.real, Z.imag
            r += 2
        else:
            v[:, :, r:nm:n] = Z
            r += 1
    v[:, :, ione] = 1.0
    v[:, :, iP:] = (modal._powers_at(np.arange(L)) if powers is None else powers[:L])[None]
    V = np.empty((len(segments), iP + n, iP + n))
    for s, k in enumerate(lengths):
        V[s] = v[s, :k].T @ v[s, :k]
    return V


def _length_groups(lengths, budget: int) -> list:
    """Indices of the segments of at most :data:`SHORT` samples, in groups of similar length (the
    longest at most 1.5 times the shortest) padded to at most ``budget`` samples in all (at least one
    segment each): what :func:`_sample_grams` takes at once, padding little, memory bounded."""
    out, cur = [], []
    for j in sorted((j for j, k in enumerate(lengths) if k <= SHORT), key=lambda j: lengths[j]):
        if cur and (lengths[j] > 1.5 * lengths[cur[0]] or (len(cur) + 1) * lengths[j] > budget):
            out.append(cur)
            cur = []
        cur.append(j)
    return out + [cur] if cur else out


def _segment_grams(modal, segments, offs, n, q, m, p, d_zero, intercept, chunk, per_output=False,
                   V=None) -> np.ndarray:
    """Gram matrices ``Phi_s^T Phi_s`` ((S, w, w), w = n + q + 1) of each segment's regressors
    [x0 | B | D | c | y]; with ``per_output`` one per output, ``Phi_{s,i}^T Phi_{s,i}`` (S, p, w, w),
    whose sum over ``i`` it is.

    On the modal path the rows of ``Phi`` for output ``i`` are ``v_k^T T_i`` with the per-sample
    vector ``v_k = [modal states, u_k, 1, y_k, modal powers]``, so only ``V = sum_k v_k v_k^T`` is
    accumulated and ``G = sum_i T_i^T V T_i``: a segment of at most :data:`SHORT` samples from its
    per-sample vectors, segments of similar length together (:func:`_sample_grams`: many short
    segments, such as the pieces of a search's fold, cost a few filter calls), a longer one block by
    block (:func:`_block_gram`; the powers, the free response, only over the chunks before every
    mode has decayed)."""
    w = n + q + 1
    S = len(segments)
    if not _filterable(modal):
        G = np.zeros((S, p, w, w) if per_output else (S, w, w))
        for s, (u, y) in enumerate(segments):
            for rows in _chunks(modal, u, y, offs, n, q, m, p, d_zero, intercept, chunk):
                if per_output:
                    r3 = rows.reshape(-1, p, w)
                    G[s] += np.einsum("kia,kib->iab", r3, r3)
                else:
                    G[s] = _syrk(G[s], rows)
        if per_output:
            return G
        return np.triu(G) + np.swapaxes(np.triu(G, 1), 1, 2)
    nm = n * m
    iu, ione, iy, iP = nm, nm + m, nm + m + 1, nm + m + 1 + p  # v = [Z (input-major) | u | 1 | y | P]
    dim = iP + n
    V = _modal_grams(modal, segments, chunk) if V is None else V
    T = np.zeros((p, dim, w))
    Mr = modal.Mr  # (n, p, n): [r, i, j]
    b0 = n + offs["B"].start
    for i in range(p):
        T[i, iP:, :n] = Mr[:, i, :]
        for b in range(m):
            T[i, b * n : (b + 1) * n, b0 + b * n : b0 + (b + 1) * n] = Mr[:, i, :]
        if not d_zero:
            T[i, iu:ione, n + offs["D"].start + i * m : n + offs["D"].start + (i + 1) * m] = np.eye(m)
        if intercept:
            T[i, ione, n + offs["c"].start + i] = 1.0
        T[i, iy + i, w - 1] = 1.0
    G = np.swapaxes(T, 1, 2)[None] @ (V[:, None] @ T[None])  # (S, p, w, w)
    return G if per_output else G.sum(axis=1)


def _modal_grams(modal, segments, chunk) -> np.ndarray:
    """``V_s = sum_k v_k v_k^T`` (S, dim, dim) of each segment, ``v_k = [Z_k (input-major) | u_k | 1 | y_k |
    P_k]`` (:func:`_block_gram`): a segment of at most :data:`SHORT` samples from its per-sample vectors,
    segments of similar length together (:func:`_sample_grams`), a longer one block by block."""
    S, n = len(segments), modal.n
    m, p = segments[0][0].shape[1], segments[0][1].shape[1]
    dim = n * m + m + 1 + p + n
    lengths = [u.shape[0] for u, _ in segments]
    V = np.empty((S, dim, dim))
    groups = _length_groups(lengths, max(int(chunk), SHORT))
    # every group's free-response powers are the first rows of the longest one's (each power on its own)
    powers = modal._powers_at(np.arange(max(lengths[j] for j in groups[-1]))) if len(groups) > 1 else None
    for group in groups:
        V[group] = _sample_grams(modal, [segments[j] for j in group], powers)
    for s, (u, y) in enumerate(segments):
        if lengths[s] > SHORT:
            V[s] = _block_gram(modal, u, y, chunk)
    return V


def _filterable(modal: _Modal) -> bool:
    """The modal path of :func:`_segment_grams` applies (eigenbasis well conditioned, weights bounded)."""
    return bool(modal.ok and np.max(np.abs(modal.Mr)) < 1e4 * max(1.0, np.max(np.abs(modal.C))))


def fit_bdx0_each(models, segments, *, d_zero=True, intercept=True, chunk=CHUNK, modals=None) -> list:
    """:func:`fit_bdx0` (no constraints, no leave-one-out) of several ``(A, C)`` on the same segments.

    The modal states of every model's modes are filtered in one pass over the segments (the modes
    side by side, as one block-diagonal modal form), so the per-sample Gram matrices of all of them come
    from one pass; each model's own is the selection of its modes' rows and columns -- the same
    sums, so the same solutions (what a search fitting several orders on one fold's pieces needs).
    A model whose modal form does not apply, or whose normal equations are ill-conditioned, is
    fitted by :func:`fit_bdx0` alone.  ``modals``: the models' :func:`modal_form`, when already formed.
    Returns a list of :class:`BDX0`, in the order of ``models``."""
    models = [(np.asarray(A, float), np.asarray(C, float)) for A, C in models]
    m, p = segments[0][0].shape[1], segments[0][1].shape[1]
    modals = list(modals) if modals is not None else [_Modal(A, C) for A, C in models]
    joint = [k for k, md in enumerate(modals) if _filterable(md)]
    V = {}
    if len(joint) > 1:
        union = object.__new__(_Modal)
        union.reps = [r for k in joint for r in modals[k].reps]
        union.n, union.p, union.ok = sum(modals[k].n for k in joint), p, True
        Vu = _modal_grams(union, segments, chunk)
        nu, o = union.n, 0
        for k in joint:
            n = modals[k].n
            states = np.arange(o, o + n)
            idx = np.concatenate([c * nu + states for c in range(m)]
                                 + [nu * m + np.arange(m + 1 + p), nu * m + m + 1 + p + states])
            V[k] = Vu[:, idx[:, None], idx[None, :]]
            o += n
    out = []
    for k, ((A, C), modal) in enumerate(zip(models, modals)):
        r = None
        if k in V:
            n = A.shape[0]
            offs, q = _layout(n, m, p, d_zero, intercept)
            r = _normal(modal, segments, offs, q, n, m, p, d_zero, intercept, None, chunk, V=V[k])
        out.append(r if r is not None else fit_bdx0(A, C, segments, d_zero=d_zero, intercept=intercept, chunk=chunk))
    return out


def _segment_gram(modal, u, y, offs, n, q, m, p, d_zero, intercept, chunk, per_output=False):
    """:func:`_segment_grams` of one segment: ``Phi^T Phi`` (w, w), or (p, w, w) with ``per_output``."""
    return _segment_grams(modal, [(u, y)], offs, n, q, m, p, d_zero, intercept, chunk, per_output)[0]


class _ScaledConstraints:
    """Constraints rewritten for the column-scaled unknowns ``d * theta``."""

    def __init__(self, constraints, d, offs, q):
        self.offs = offs
        if not constraints:
            self.constraints = None
            return
        out = []
        for EB, ED, f in constraints:
            EBs = EB / d[offs["B"]][None, :]
            EDs = None if ED is None or offs["D"].stop == offs["D"].start else ED / d[offs["D"]][None, :]
            out.append((EBs, EDs, f))
        self.constraints = out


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


def modal_form(A, C) -> _Modal:
    """The filtering form of ``(A, C)`` that :func:`simulate_segment`, :func:`estimate_x0_segment` and
    :func:`fitted_response` take as ``modal``: formed once for several calls with one model."""
    return _Modal(np.asarray(A, float), np.asarray(C, float))


def estimate_x0_segment(A, B, C, D, c, u, y, modal=None, chunk=CHUNK) -> np.ndarray:
    """Least-squares initial state (n,) of one segment with the model fixed."""
    return fitted_response(A, B, C, D, c, u, y, modal, chunk)[0]


def fitted_response(A, B, C, D, c, u, y, modal=None, chunk=CHUNK) -> tuple[np.ndarray, np.ndarray]:
    """``(x0, y_hat)``: the least-squares initial state of one segment with the model fixed and the
    output simulated from it, from one simulation (the forced response, plus the free one from x0);
    what ``estimate_x0_segment`` then ``simulate_segment`` give, without simulating twice."""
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
    out = forced.copy()
    for k0 in range(0, u.shape[0], chunk):
        L = min(chunk, u.shape[0] - k0)
        out[k0 : k0 + L] += modal.free_response(k0, L) @ x0
    return x0, out


def per_segment_offsets(A, C, segs, d_zero, cons, leave_one_out) -> BDX0:
    """B, D and every segment's own output offset (``offsets='per-segment'``): the joint least
    squares of :func:`fit_bdx0` on the model augmented by ``p`` constant states
    (``A_a = diag(A, I)``, ``C_a = [C I]``, their rows of ``B`` fixed at 0), whose initial values
    are the segments' offsets.  Each flight's trim (hover thrust, markers moved, battery) is its
    own, so no slow mode's initial state has to stand in for it.  The result's ``c`` is the
    sample-weighted mean offset (what the model assumes on a new flight), its ``x0s`` the states
    of ``A``."""
    n, p = A.shape[0], C.shape[0]
    m = segs[0][0].shape[1]
    Aa = np.block([[A, np.zeros((n, p))], [np.zeros((p, n)), np.eye(p)]])
    Ca = np.hstack([C, np.eye(p)])
    rows = [(i * m + b) for i in range(n, n + p) for b in range(m)]  # row-major vec(B_a)
    still = (np.eye((n + p) * m)[rows], None, np.zeros(len(rows)))
    widen = []
    for EB, ED, f in cons:  # constraints on B (n, m) act on the first n rows of B_a
        EBa = np.zeros((EB.shape[0], (n + p) * m))
        EBa[:, : n * m] = EB
        widen.append((EBa, ED, f))
    r = fit_bdx0(Aa, Ca, segs, d_zero=d_zero, intercept=False, constraints=[still, *widen],
                 leave_one_out=leave_one_out)
    weights = np.array([u.shape[0] for u, _ in segs], float)
    offsets = np.array([x[n:] for x in r.x0s])
    c = weights @ offsets / weights.sum()
    loo_c = []
    for j, x0s in enumerate(r.leave_one_out_x0s):  # a left-out flight gets the others' mean offset
        w = weights.copy()
        w[j] = 0.0
        loo_c.append(w @ np.array([x[n:] for x in x0s]) / w.sum())
    return BDX0(B=r.B[:n], D=r.D, c=c, x0s=tuple(x[:n] for x in r.x0s),
                leave_one_out=tuple((B[:n], D) for B, D in r.leave_one_out), leave_one_out_c=tuple(loo_c))


class OffsetProblem:
    """The B/D/offset least squares of one block for any assignment of offsets to its outputs
    (shared, or one per segment), from every segment's per-output Gram matrices formed once.

    The model is augmented by ``p`` constant states (``A_a = diag(A, I)``, ``C_a = [C I]``, their
    rows of ``B`` zero) whose initial values are segment ``s``'s own offsets ``delta_s``, next to a
    shared intercept ``c``; output ``i`` has either ``c_i`` (shared) or ``delta_{s,i}`` (its own per
    segment), never both.  An assignment is a selection of columns of the same Gram matrices, each
    segment's initial state and own offsets are eliminated locally (a Schur complement), so each
    assignment costs small solves only, and its leave-one-segment-out fit comes from the per-output
    Gram matrices without simulating.  A new flight gets ``c_i``, or for a per-segment output the
    sample-weighted mean of the segments' offsets (of the other segments, when one is left out)."""

    def __init__(self, A, C, segs, d_zero, cons):
        n, p = A.shape[0], C.shape[0]
        m = segs[0][0].shape[1]
        na = n + p
        Aa = np.block([[A, np.zeros((n, p))], [np.zeros((p, n)), np.eye(p)]])
        Ca = np.hstack([C, np.eye(p)])
        offs, q = _layout(na, m, p, d_zero, True)
        self.modal, self.offs, self.q, self.segs, self.R = _Modal(Aa, Ca), offs, q, segs, None
        self.Gi = [_segment_gram(self.modal, u, y, offs, na, q, m, p, d_zero, True, CHUNK, per_output=True)
                   for u, y in segs]  # per output: Phi_i^T Phi_i (p, w, w)
        self.G = [Gi.sum(axis=0) for Gi in self.Gi]
        self.dev = sum(np.sum((y - y.mean(axis=0)) ** 2, axis=0) for _, y in segs)
        self.samples = np.array([u.shape[0] for u, _ in segs], float)
        self.n, self.m, self.p, self.d_zero = n, m, p, d_zero
        b0 = na + offs["B"].start
        self._bcols = [b0 + b * na + j for b in range(m) for j in range(n)]  # input-major B of A's states
        self._dcols = list(range(na + offs["D"].start, na + offs["D"].stop))
        self._ccols = list(range(na + offs["c"].start, na + offs["c"].stop))
        self._cons = _internal_constraints(cons or None, n, m)

    def solve(self, own) -> BDX0:
        """B, D, the new-flight offset ``c``, the states of ``A`` of every segment and the solutions
        without each segment, with one offset per segment for the outputs ``i`` where ``own[i]`` and
        a shared one elsewhere.  Equilibrated normal equations, or, when they are ill-conditioned
        (a shared offset next to a slow mode), QR as :func:`fit_bdx0`."""
        n, m, p = self.n, self.m, self.p
        mine = [i for i in range(p) if own[i]]
        shared = [i for i in range(p) if not own[i]]
        local = list(range(n)) + [n + i for i in mine]
        theta = self._bcols + self._dcols + [self._ccols[i] for i in shared]
        cols = local + theta + [self.G[0].shape[0] - 1]
        nl, q = len(local), len(theta)
        offs = {"B": slice(0, n * m), "D": slice(n * m, n * m + len(self._dcols)),
                "c": slice(n * m + len(self._dcols), q)}
        loo = len(self.G) >= MIN_LEAVE_ONE_OUT
        solved = self._normal(cols, nl, offs, q, loo) or self._qr(cols, nl, offs, q, loo)
        thetas, states_of = solved
        out = []
        for j, th in enumerate(thetas):  # j = 0: all segments; j > 0: without segment j - 1
            states = states_of(th)
            c = np.zeros(p)
            c[shared] = th[offs["c"]]
            if mine:
                w = self.samples.copy()
                if j:
                    w[j - 1] = 0.0
                c[mine] = w @ np.array([x[n:] for x in states]) / w.sum()
            B = th[offs["B"]].reshape(m, n).T
            D = np.zeros((p, m)) if self.d_zero else th[offs["D"]].reshape(p, m)
            out.append((B, D, c, tuple(x[:n] for x in states)))
        B, D, c, x0s = out[0]
        return BDX0(B=B, D=D, c=c, x0s=x0s, leave_one_out=tuple((o[0], o[1]) for o in out[1:]),
                    leave_one_out_c=tuple(o[2] for o in out[1:]))

    def _normal(self, cols, nl, offs, q, loo):
        """``(thetas, states)`` from the Gram matrices (all segments, then without each one when
        ``loo``), or None if a system is ill-conditioned."""
        reduced, elim = [], []
        for G in self.G:
            d = np.sqrt(np.maximum(np.diag(G)[cols], 1e-300))
            Gs = G[np.ix_(cols, cols)] / np.outer(d, d)
            ev = np.linalg.eigvalsh(Gs[:nl, :nl])
            if ev[0] <= 1e-10 * ev[-1]:
                return None
            S = np.linalg.solve(Gs[:nl, :nl], Gs[:nl, nl:])
            reduced.append((Gs[nl:, nl:] - Gs[nl:, :nl] @ S) * np.outer(d[nl:], d[nl:]))
            elim.append((S, d))
        thetas = [_solve_normal(sum(reduced), self._cons, offs, q)]
        if loo:
            thetas += [_solve_normal(rest, self._cons, offs, q) for rest in _all_but_one(reduced)]
        if any(t is None for t in thetas):
            return None

        def states(th):
            v = np.concatenate([th, [-1.0]])
            return [-(S @ (v * ds[nl:])) / ds[:nl] for S, ds in elim]

        return thetas, states

    def _qr(self, cols, nl, offs, q, loo):
        """``(thetas, states)`` as :meth:`_normal`, from each segment's triangular factor of all
        columns (formed once): the factor of a selection of columns is the QR of its columns."""
        if self.R is None:
            self.R = []
            for u, y in self.segs:
                acc = StreamingR(self.G[0].shape[0])
                for rows in _chunks(self.modal, u, y, self.offs, self.n + self.p, self.q, self.m, self.p,
                                    self.d_zero, True, CHUNK):
                    acc.add(rows)
                self.R.append(acc.factor())
        tops, reduced = [], []
        for R in self.R:
            Rs = np.linalg.qr(R[:, cols], mode="r")
            tops.append(Rs[:nl])
            reduced.append(Rs[nl:, nl:])

        def solve(parts):
            acc = StreamingR(q + 1)
            for Rk in parts:
                acc.add(Rk)
            Rj = acc.factor()
            return _solve_constrained(Rj[:q, :q], Rj[:q, q], self._cons, offs, q)

        thetas = [solve(reduced)]
        if loo:
            thetas += [solve(reduced[:j] + reduced[j + 1:]) for j in range(len(reduced))]

        def states(th):
            return [np.linalg.lstsq(t[:, :nl], t[:, -1] - t[:, nl:-1] @ th, rcond=1e-12)[0] for t in tops]

        return thetas, states

    def leave_one_out_fit(self, r: BDX0) -> np.ndarray:
        """Fit per output [%] of every segment under ``r``'s solution without it (its initial state
        estimated with the model fixed, its output predicted from the reference), errors pooled over
        the segments: ``||e_i||^2 = z^T G_i z`` with ``z`` the left-out segment's unknowns and ``-1``."""
        n = self.n
        cols = list(range(n)) + self._bcols + self._dcols + self._ccols + [self.G[0].shape[0] - 1]
        err = 0.0
        for Gi, (B, D), c in zip(self.Gi, r.leave_one_out, r.leave_one_out_c):
            Gs = Gi[:, cols][:, :, cols]
            G = Gs.sum(axis=0)
            rest = np.concatenate([B.T.ravel(), [] if self.d_zero else D.ravel(), c, [-1.0]])
            d = np.sqrt(np.maximum(np.diag(G)[:n], 1e-300))
            x0 = -np.linalg.lstsq(G[:n, :n] / np.outer(d, d), (G[:n, n:] @ rest) / d, rcond=1e-12)[0] / d
            z = np.concatenate([x0, rest])
            err = err + np.maximum(np.einsum("j,ijk,k->i", z, Gs, z), 0.0)
        return 100.0 * (1.0 - np.sqrt(err / np.maximum(self.dev, 1e-300)))
