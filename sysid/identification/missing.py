"""Identification and evaluation with missing outputs: segments whose position is not measured everywhere.

A mocap that loses the body for a fraction of a second leaves a gap in the
output only; the reference (the input) is known throughout.  Ingestion keeps
such gaps inside their segment (:attr:`sysid.data.dataset.IOData.measured`), and
this module identifies through them instead of cutting the flight:

1. a first model from the complete stretches alone: N4SID
   (:class:`sysid.identification.n4sid.N4SID`) on every run of measured samples at
   least :data:`FIRST_STRETCH_S` long, each its own experiment (what cutting would
   keep, without the minimum segment length); when they cannot carry a fit, the
   first model is fitted on the outputs filled by linear interpolation;
2. fill the unmeasured outputs with the model: their conditional mean given every
   measured sample under the model's innovation form (the Kalman smoother's
   estimate, :func:`smooth_outputs`);
3. fit N4SID on the whole filled segments;
4. repeat 2-3 until the simulation fit on the measured training samples changes
   by less than :data:`TOLERANCE` percentage points on every output (at most
   :data:`MAX_ITERATIONS` fits in all).

With ``delay='auto'`` the input delay is searched once, on the first fit on whole segments,
whose choice (per axis in the decoupled structure) is the delay of the model returned: the later
refits (and the per-axis fit below) are given it, held fixed (searched again only where the
choice cannot be given as the ``delay`` option: per-axis delays that differ on data of more than
three outputs, whose axes have no names).  The first model is fitted at delay 0 and searches
none: it only starts the fill, which the refits correct, and a choice on its experiments, the
stretches, would not be the model's (it can differ: 4 samples instead of 0 on z of bench_search's
flights) while costing a second search (half of ``delay='auto'``'s time there).  The order is
chosen again at every fit (a search over a few orders costs little next to the delays').

Why the complete stretches first: the gaps of a mocap that loses the body on
fast edges sit where the response says most, and a model fitted through a
straight-line fill there learns a slower plant, whose own fill then corrects the
data only part of the way at each round.

The model returned is one fitted on the whole filled segments (the first model only
starts the fill: fitted on other experiments, its order and delay choices would rest
on other folds): of those fits, the one with the best simulation fit on the measured
training samples -- per axis in the decoupled structure, whose axes are identified
apart, by one more fit on the fills that gave each axis its best.  N4SID is no
likelihood maximiser: on weakly excited data a fill a few millimetres different can
move an axis by points, from one fit to the next, without settling; the fit on the
measured samples says which of them explains the data (on the Crazyflie-class
square flights it ranks the fits as a flight they never saw does).

The filled values only ever stand in for missing data: the fits that decide
convergence, the initial states and the one-step predictions here use measured
samples alone.  The same helpers serve validation (:mod:`sysid.validation.validate`).

Convention: signals are arrays ``(n_samples, n_channels)``; ``measured`` is a
boolean mask ``(n_samples,)``; the model maps ``u - u0`` to ``y - y0``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sysid.errors import IdentificationError
from sysid.identification.bdx0 import modal_form, simulate_segment
from sysid.identification.options import AXES
from sysid.identification.order import nrmse_fit

TOLERANCE = 0.1
"""Convergence: largest change of the measured-sample training fit between two fits [percentage points]."""

MAX_ITERATIONS = 6
"""Most N4SID fits of one identification with missing outputs (the first model's included)."""

FIRST_STRETCH_S = 1.5
"""Shortest run of measured samples the first model is fitted on [s] (and at least six horizons)."""

IMPULSE_TOLERANCE = 1e-9
"""The predictor's impulse response is truncated once below this fraction of its peak."""
DECAY_BLOCK = 64
"""Terms of a decaying response formed between two checks of its size (:func:`_decaying`)."""

CHUNK = 4096
"""Samples per block of the initial-state least squares (bounds its memory on long segments)."""

METHOD = ("iterated: a first N4SID model on the complete stretches (runs of measured samples), then N4SID on "
          "the whole segments with the unmeasured outputs filled by the model's smoother (their conditional mean "
          "given every measured output under the model's innovation form, "
          "sysid.identification.missing.smooth_outputs), refitted until the simulation fit on the measured "
          "training samples stops changing")


# -- masks and fills ----------------------------------------------------------------------

def measured_mask(measured, n: int, source: str = "segment") -> np.ndarray:
    """``measured`` (n,) as a bool array; None means all measured.

    Raises IdentificationError naming ``source`` for a wrong shape or no measured sample.
    """
    if measured is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(measured, dtype=bool)
    if m.shape != (n,):
        raise IdentificationError(source, f"measured mask must have shape ({n},), got {m.shape}")
    if not m.any():
        raise IdentificationError(source, "no output sample is measured")
    return m


def interpolate_missing(y, measured) -> np.ndarray:
    """``y`` (n, p) with unmeasured rows replaced by linear interpolation between measured ones
    (held flat before the first and after the last); the stored values there are not read."""
    y = np.asarray(y, dtype=float)
    m = measured_mask(measured, y.shape[0])
    out = y.copy()
    if m.all():
        return out
    k = np.arange(y.shape[0])
    for j in range(y.shape[1]):
        out[~m, j] = np.interp(k[~m], k[m], y[m, j])
    return out


# -- model helpers on measured samples ----------------------------------------------------

def _arrays(model):
    d = model.discrete
    if d is None:
        raise IdentificationError("model", "a continuous-only model needs dt (sample it first) to be run on data")
    n, m, p = d.A.shape[0], d.B.shape[1], d.C.shape[0]
    u0 = np.zeros(m) if model.u0 is None else np.asarray(model.u0, float)
    y0 = np.zeros(p) if model.y0 is None else np.asarray(model.y0, float)
    return d.A, d.B, d.C, d.D, u0, y0, n, m, p


class _RowsLS:
    """``min ||M x - r||`` over rows added block by block, reduced by QR as they come (no normal equations)."""

    def __init__(self, n: int):
        self.R = np.zeros((0, n + 1))

    def add(self, M, r) -> None:
        if M.shape[0]:
            self.R = np.linalg.qr(np.vstack([self.R, np.column_stack([M, r])]), mode="r")

    def solve(self) -> np.ndarray:
        n = self.R.shape[1] - 1
        x, *_ = np.linalg.lstsq(self.R[:, :n], self.R[:, n], rcond=1e-12)
        return x


def estimate_x0_measured(model, u, y, measured) -> np.ndarray:
    """Initial state (n,) that best explains the measured samples of a segment (least squares
    over the rows where ``measured``; the other rows of ``y`` are not read)."""
    A, B, C, D, u0, y0, n, _, p = _arrays(model)
    u, y = np.asarray(u, float), np.asarray(y, float)
    N = y.shape[0]
    m = measured_mask(measured, N)
    modal = modal_form(A, C)
    r = y - simulate_segment(A, B, C, D, y0, u - u0, np.zeros(n), modal)
    acc = _RowsLS(n)
    for t0 in range(0, N, CHUNK):  # rows C A^t of the measured samples
        rows = m[t0 : t0 + CHUNK]
        O = modal.free_response(t0, rows.size)[rows]
        acc.add(O.reshape(-1, n), r[t0 : t0 + CHUNK][rows].reshape(-1))
    return acc.solve()


def simulate_from_measured(model, u, y, measured) -> np.ndarray:
    """The model's simulation (n, p) of a segment from the initial state fitted on its measured samples."""
    return model.simulate(u, estimate_x0_measured(model, u, y, measured))


def _gains(model):
    """``(A, B, C, D, K, A - K C)`` of the model's discrete predictor (K = 0 without a noise model)."""
    A, B, C, D, _, _, n, _, p = _arrays(model)
    K = np.zeros((n, p)) if model.K is None else np.asarray(model.K, float)
    return A, B, C, D, K, A - K @ C


def _masked_states(model, du, dy, m, x0) -> np.ndarray:
    """One-step predicted states (N, n) of the Kalman predictor that skips unmeasured samples:
    ``x[t+1] = A x[t] + B du[t] + K (dy[t] - C x[t] - D du[t])`` where ``m[t]``, else
    ``A x[t] + B du[t]``, from ``x[0] = x0``."""
    A, B, C, D, K, Ak = _gains(model)
    Bu = du @ B.T
    drive = du @ (B - K @ D).T + dy @ K.T
    X = np.empty((du.shape[0], A.shape[0]))
    x, At, Akt = np.asarray(x0, float).copy(), A.T, Ak.T
    for t in range(du.shape[0]):
        X[t] = x
        x = x @ Akt + drive[t] if m[t] else x @ At + Bu[t]
    return X


def predict_measured(model, u, y, measured, k: int = 1, x0=None) -> np.ndarray:
    """k-step-ahead prediction (n, p) whose Kalman predictor uses measured outputs only.

    As :meth:`sysid.identification.model.StateSpaceModel.predict`, except that an
    unmeasured sample is no measurement update: the predictor runs open loop across
    a gap, and the values stored there are not read.  Without a Kalman gain this is
    plain simulation.
    """
    if int(k) < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    A, B, C, D, u0, y0, n, _, _ = _arrays(model)
    u, y = np.asarray(u, float), np.asarray(y, float)
    m = measured_mask(measured, y.shape[0])
    du = u - u0
    dy = np.where(m[:, None], y - y0, 0.0)
    x0 = np.zeros(n) if x0 is None else np.asarray(x0, float).reshape(n)
    X = _masked_states(model, du, dy, m, x0)
    Bu = du @ B.T
    for _ in range(int(k) - 1):
        Z = np.empty_like(X)
        Z[0] = x0
        Z[1:] = X[:-1] @ A.T + Bu[:-1]
        X = Z
    return X @ C.T + du @ D.T + y0


def predictor_x0_measured(model, u, y, measured) -> np.ndarray:
    """Initial state (n,) of the measured-only predictor (:func:`predict_measured`) that minimises
    its one-step prediction errors on the measured samples."""
    A, _, C, D, _, Ak = _gains(model)
    _, _, _, _, u0, y0, n, _, p = _arrays(model)
    u, y = np.asarray(u, float), np.asarray(y, float)
    N = y.shape[0]
    m = measured_mask(measured, N)
    du = u - u0
    dy = np.where(m[:, None], y - y0, 0.0)
    e = dy - _masked_states(model, du, dy, m, np.zeros(n)) @ C.T - du @ D.T  # errors from x0 = 0
    acc, P, rows, at = _RowsLS(n), np.eye(n), [], []
    for t in range(N):  # the errors' response to x0 is C P[t], P[t+1] = (Ak or A) P[t]
        if m[t]:
            rows.append(C @ P)
            at.append(t)
            P = Ak @ P
        else:
            P = A @ P
        if len(rows) * p >= CHUNK or (t == N - 1 and rows):
            acc.add(np.concatenate(rows), e[at].reshape(-1))
            rows, at = [], []
    return acc.solve()


# -- the smoother fill --------------------------------------------------------------------

def smooth_outputs(model, u, y, measured) -> np.ndarray:
    """``y`` (n, p) with its unmeasured rows replaced by the model's estimate from every measured sample.

    Under the innovation form ``x[t+1] = A x + B du + K e``, ``dy = C x + D du + e``,
    ``e ~ N(0, Re)`` (``Re`` = ``model.noise_cov``), the prediction errors ``e`` of the
    Kalman predictor are linear in the outputs and the initial state, and the joint
    density of a segment is ``prod_t N(e_t; 0, Re)``.  The unmeasured outputs and the
    initial state that minimise ``sum_t e_t' Re^-1 e_t`` with the measured outputs held
    are the conditional mean of the unmeasured outputs given the measured ones (what a
    Kalman smoother estimates), solved as sparse least-squares problems: the effect of
    an output on later errors, ``C (A - K C)^k K``, is truncated once below
    :data:`IMPULSE_TOLERANCE` of its peak, so gaps further apart than that are solved
    apart (and the initial state only with the gaps it reaches).  Without a Kalman gain
    (``model.K`` None) the fill is the simulation from the initial state fitted on the
    measured samples.  The values stored in the unmeasured rows are not read.
    """
    from sysid.data.segmentation import runs

    A, B, C, D, u0, y0, n, _, p = _arrays(model)
    u, y = np.asarray(u, float), np.asarray(y, float)
    N = y.shape[0]
    m = measured_mask(measured, N)
    if m.all():
        return y.copy()
    K = np.zeros((n, p)) if model.K is None else np.asarray(model.K, float)
    Re = np.asarray(model.noise_cov, float) if (model.K is not None and model.noise_cov is not None) else np.eye(p)
    try:
        W = np.linalg.inv(np.linalg.cholesky(Re))
    except np.linalg.LinAlgError:
        W = np.diag(1.0 / np.sqrt(np.maximum(np.diag(Re), 1e-300)))
    Ak = A - K @ C
    du = u - u0
    dy = np.where(m[:, None], y - y0, 0.0)  # unknowns at zero
    yhat = simulate_segment(Ak, np.hstack([B - K @ D, K]), C, np.hstack([D, np.zeros((p, p))]), np.zeros(p),
                            np.hstack([du, dy]), np.zeros(n))
    e0 = (dy - yhat) @ W.T  # weighted errors (N, p) with the unknowns at zero
    # d e[t] / d dy[j] = I (t = j), -C Ak^(t-j-1) K (t > j);  d e[t] / d x0 = -C Ak^t
    H = np.einsum("ab,kbc->kac", W, np.concatenate([np.eye(p)[None], -_decaying(C, Ak, K, N - 1)]))
    F = -np.einsum("ab,tbn->tan", W, _decaying(C, Ak, np.eye(n), N))
    out = y.copy()
    for r0, r1, gaps, with_x0 in _clusters(runs(~m), H.shape[0], F.shape[0], N):
        miss = np.concatenate([np.arange(a, b) for a, b in gaps])
        sol = _solve_window(e0[r0:r1], H, miss - r0, F[: r1 - r0] if with_x0 else None)
        out[miss] = sol.reshape(miss.size, p) + y0
    return out


def _decaying(C, Ak, G0, N: int) -> np.ndarray:
    """``C Ak^k G0`` for k = 0, 1, ... (at most N terms) until below :data:`IMPULSE_TOLERANCE` of the peak.

    The rows ``C Ak^k`` follow their own recursion (``p n^2`` a step, not the ``n^3`` of the powers),
    in blocks of :data:`DECAY_BLOCK` steps, each block's terms one product with ``G0``."""
    C, Ak, G0 = (np.asarray(M, dtype=float) for M in (C, Ak, G0))
    p, w = C.shape[0], G0.shape[1]
    out, peak, r = [], 0.0, C.copy()
    for k0 in range(0, N, DECAY_BLOCK):
        rows = np.empty((min(DECAY_BLOCK, N - k0),) + C.shape)
        for j in range(rows.shape[0]):
            rows[j] = r
            r = r @ Ak
        h = rows @ G0  # (b, p, w)
        size = np.max(np.abs(h), axis=(1, 2)) if h.size else np.zeros(rows.shape[0])
        top = np.maximum.accumulate(np.maximum(size, peak))
        stop = np.flatnonzero((top == 0.0) | (size < IMPULSE_TOLERANCE * top))
        if stop.size:
            out.append(h[: stop[0]])
            break
        out.append(h)
        peak = float(top[-1])
    return np.concatenate(out).reshape(-1, p, w) if out else np.zeros((0, p, w))


def _clusters(gaps, lags: int, x0_reach: int, N: int):
    """Windows ``(r0, r1, gaps, with_x0)`` whose unknowns affect no error outside them: gaps closer
    than ``lags`` samples share a window, which runs ``lags`` samples past its last gap; the initial
    state joins the window of the gaps that start within ``x0_reach`` samples."""
    out = []
    for a, b in gaps:
        if out and a < out[-1][1]:
            r0, r1, members, with_x0 = out[-1]
            out[-1] = (r0, max(r1, min(N, b + lags)), members + [(a, b)], with_x0)
        elif not out and a < x0_reach:
            out.append((0, min(N, max(x0_reach, b + lags)), [(a, b)], True))
        else:
            out.append((a, min(N, b + lags), [(a, b)], False))
    return out


def _solve_window(e0, H, miss, F):
    """Least-squares values (k p,) of the unknown outputs at rows ``miss`` of a window whose weighted
    errors with the unknowns at zero are ``e0`` (L, p); ``H`` (lags, p, p) the weighted error response
    to an output, ``F`` (k, p, n) or None to an initial state estimated alongside (zero after k).

    The normal equations are formed from ``H``'s lagged products (:func:`_normal_equations`), not
    from the Jacobian; the Jacobian is built only if their solve fails."""
    from scipy import sparse
    from scipy.sparse.linalg import spsolve

    M, rhs = _normal_equations(e0, H, miss, F)
    ridge = 1e-12 * float(M.diagonal().mean())
    sol = spsolve(M + ridge * sparse.identity(M.shape[0], format="csc"), rhs)
    if not np.all(np.isfinite(sol)):
        sol, *_ = np.linalg.lstsq(_jacobian(e0.shape[0], H, miss, F).toarray(), -e0.reshape(-1), rcond=1e-12)
    return np.atleast_1d(sol)[: miss.size * e0.shape[1]]


def _jacobian(L: int, H, miss, F):
    """The weighted errors' Jacobian (L p, k p [+ n]) in the unknown outputs [and the initial state]."""
    from scipy import sparse

    p = H.shape[1]
    lag, r, c = np.nonzero(np.abs(H) > 0)
    t = miss[:, None] + lag[None, :]
    inside = t < L
    rows = (t * p + r[None, :])[inside]
    cols = (np.arange(miss.size)[:, None] * p + c[None, :])[inside]
    vals = np.broadcast_to(H[lag, r, c], t.shape)[inside]
    J = sparse.csc_matrix((vals, (rows, cols)), shape=(L * p, miss.size * p))
    if F is not None:
        J = sparse.hstack([J, sparse.csc_matrix(_padded(F, L).reshape(L * p, -1))], format="csc")
    return J


def _padded(F, L: int) -> np.ndarray:
    """``F`` (k, p, n) as the window's L rows, zero after k (the initial state's decayed response)."""
    Fw = np.zeros((L,) + F.shape[1:])
    Fw[: F.shape[0]] = F[:L]
    return Fw


def _lagged_gram(H: np.ndarray) -> np.ndarray:
    """``G[d] = sum_s H[s + d]' H[s]`` (lags, p, p) for ``0 <= d < lags``, ``H`` (lags, p, p): the lagged
    products of every column pair as correlations by FFT (zero-padded: no wrap-around), not one
    product per lag."""
    lags, p, _ = H.shape
    size = 1 << max(1, int(2 * lags - 1).bit_length())
    Hh = np.fft.rfft(H, n=size, axis=0)  # (f, c, a)
    Gh = np.einsum("fca,fcb->fab", Hh, np.conj(Hh))  # sum_c H^[f, c, a] conj(H^[f, c, b])
    return np.fft.irfft(Gh, n=size, axis=0)[:lags]


def _normal_equations(e0, H, miss, F):
    """``J' J`` (sparse csc) and ``-J' e0`` of :func:`_jacobian` without forming J.

    The unknown at row ``m`` moves the errors ``m + s`` by ``H[s]``, so the block of two unknowns
    ``d = m_j - m_i >= 0`` apart is ``G[d] = sum_s H[s + d]' H[s]``: one (lags, p, p) table for the
    whole window.  The errors past the window's end (rows >= L) are not in the sum: only unknowns
    within ``lags`` of the end reach them, and their part is taken off as one dense product."""
    from scipy import sparse

    L, p = e0.shape
    lags, k = H.shape[0], miss.size
    Hf = H.reshape(lags * p, p)
    G = _lagged_gram(H)
    stop = np.searchsorted(miss, miss + lags)  # the unknowns j >= i within reach of i
    count = stop - np.arange(k)
    i = np.repeat(np.arange(k), count)
    j = i + np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count)
    blocks = G[miss[j] - miss[i]]
    late = np.flatnonzero(miss + lags > L)
    if late.size:  # take off the rows past the window's end
        E = np.zeros((lags, p, late.size, p))
        for q, a in enumerate(late):
            E[: miss[a] + lags - L, :, q, :] = H[L - miss[a]:]
        E = E.reshape(lags * p, late.size * p)
        past = (E.T @ E).reshape(late.size, p, late.size, p)
        pos = np.full(k, -1)
        pos[late] = np.arange(late.size)
        both = (pos[i] >= 0) & (pos[j] >= 0)
        blocks[both] -= past[pos[i[both]], :, pos[j[both]], :]
    e = e0[:, :, None] if F is None else np.concatenate([e0[:, :, None], _padded(F, L)], axis=2)
    e = np.concatenate([e, np.zeros((lags,) + e.shape[1:])])  # rows past the end reach nothing
    # sum_s H[s]' [e0 | Fw][m_i + s]: one product per unknown with its window of the rows (a view, no
    # gather of every unknown's window); the initial state's columns only over the rows where Fw is not
    # zero (its first len(F) rows), most of the work otherwise
    ef = e.reshape(-1, e.shape[2])
    reach = 0 if F is None else F.shape[0]
    cross = np.zeros((k, p, e.shape[2]))
    for q, row in enumerate(miss):
        cross[q, :, 0] = Hf.T @ ef[row * p : (row + lags) * p, 0]
        s = min(lags, reach - row)
        if s > 0:
            cross[q, :, 1:] = Hf[: s * p].T @ ef[row * p : (row + s) * p, 1:]
    a = np.arange(p)
    rows = (i[:, None, None] * p + a[None, :, None]) + 0 * a[None, None, :]
    cols = (j[:, None, None] * p + a[None, None, :]) + 0 * a[None, :, None]
    off = i != j
    r = [rows.ravel(), cols[off].ravel()]
    c = [cols.ravel(), rows[off].ravel()]
    v = [blocks.ravel(), blocks[off].ravel()]
    rhs = -cross[:, :, 0].reshape(-1)
    size = k * p
    if F is not None:
        Fw = _padded(F, L).reshape(L * p, -1)
        n = Fw.shape[1]
        ux = cross[:, :, 1:].reshape(size, n)  # (k p, n): J_u' J_x
        ur, xc = np.meshgrid(np.arange(size), size + np.arange(n), indexing="ij")
        r += [ur.ravel(), xc.T.ravel(), (size + np.arange(n)).repeat(n)]
        c += [xc.ravel(), ur.T.ravel(), np.tile(size + np.arange(n), n)]
        v += [ux.ravel(), ux.T.ravel(), (Fw.T @ Fw).ravel()]
        rhs = np.concatenate([rhs, -(Fw.T @ e0.reshape(-1))])
        size += n
    M = sparse.csc_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(size, size))
    return M, rhs


# -- identification -------------------------------------------------------------------------

def complete_stretches(segments, min_samples: int) -> list:
    """The runs of measured samples of ``segments`` (IOData) at least ``min_samples`` long, each as
    its own IOData (named ``<segment>@<first sample>``; a segment measured throughout stays whole)."""
    from sysid.data.segmentation import runs

    out = []
    for s in segments:
        if s.measured is None:
            out.append(s)
            continue
        for a, b in runs(s.measured):
            if b - a >= min_samples:
                out.append(dataclasses.replace(s, name=f"{s.name}@{a}", u=s.u[a:b], y=s.y[a:b], measured=None))
    return out


def _first_stretch(segments, options: dict) -> int:
    """Shortest stretch for the first model [samples]: :data:`FIRST_STRETCH_S`, and six horizons if one is given."""
    n = int(np.ceil(FIRST_STRETCH_S / float(segments[0].dt) - 1e-9))
    horizon = options.get("horizon")
    return max(n, 6 * int(horizon)) if isinstance(horizon, (int, np.integer)) and not isinstance(horizon, bool) else n


def measured_fit(model, segments) -> np.ndarray:
    """Simulation fit [%] per output pooled over the measured samples of ``segments`` (IOData),
    each from its initial state fitted on its measured samples."""
    ys, yh = [], []
    for s in segments:
        m = measured_mask(s.measured, s.y.shape[0], s.name)
        ys.append(np.asarray(s.y, float)[m])
        yh.append(simulate_from_measured(model, s.u, s.y, m)[m])
    return nrmse_fit(np.vstack(ys), np.vstack(yh))


def fit_with_missing(segments, n4sid_options: dict | None = None, *, tolerance: float = TOLERANCE,
                     max_iterations: int = MAX_ITERATIONS, progress=None):
    """N4SID on segments with unmeasured outputs, refilled by the model until its fit settles.

    Parameters
    ----------
    segments : list of IOData, the training segments; ``measured`` None = all measured
    n4sid_options : dict, options of :class:`sysid.identification.n4sid.N4SID`
    tolerance : float, convergence threshold on the measured-sample fit [percentage points]
    max_iterations : int >= 2, most N4SID fits
    progress : sysid.progress.ProgressSink, optional, passed to every fit

    Returns
    -------
    estimator : N4SID, fitted on the whole segments (its ``model_`` is the identified model): the
        fit with the best measured-sample fit of those on whole filled segments, per axis for the
        decoupled structure (see the module docstring)
    decisions : dict, what was done: method, missing samples and fraction, the first model,
        iterations, ``converged``, ``kept`` (the iteration kept, per axis when decoupled), with
        ``delay='auto'`` the ``delay`` held in the refits and the iteration that searched it, the
        tolerance and cap, and per iteration what it was fitted on, the chosen order and delay (and
        whether the delay was searched), the measured-sample fit per output [%] and the largest
        change of the fill it leads to [m]
    """
    from sysid.identification.n4sid import N4SID

    segments = list(segments)
    if int(max_iterations) < 2:
        raise ValueError(f"max_iterations must be >= 2, got {max_iterations!r}")
    options = dict(n4sid_options or {})
    masks = [measured_mask(s.measured, np.shape(s.y)[0], s.name) for s in segments]
    fills = [interpolate_missing(s.y, mk) for s, mk in zip(segments, masks)]
    scored = [dataclasses.replace(s, measured=mk) for s, mk in zip(segments, masks)]
    searched = options.get("delay", N4SID().delay) == "auto"
    # the first model only starts the fill: at delay 0, the delay searched on whole segments
    stretches, first, first_failure = _first_model(segments, {**options, "delay": 0} if searched else options,
                                                   progress)
    held = {}  # with delay='auto': the first fit on whole segments, whose delay the later refits are given

    def refit(ys):
        given = options if not held else {**options, "delay": held["given"]}
        est = N4SID(**given).fit([dataclasses.replace(s, y=y, measured=None) for s, y in zip(segments, ys)],
                                 progress=progress)
        if searched and not held and _as_option(est.delay_) is not None:
            held.update(delay=dict(est.delay_), given=_as_option(est.delay_), model=est.model_,
                        iteration=len(history) + 1)
        return est

    history, whole, previous, converged = [], [], None, False
    for it in range(1, int(max_iterations) + 1):
        on_stretches = it == 1 and first is not None
        est = first if on_stretches else refit(fills)
        model = est.model_
        fit = measured_fit(model, scored)
        if not on_stretches:
            whole.append((it, est, fit, fills))
        new = [smooth_outputs(model, s.u, f, mk) for s, f, mk in zip(segments, fills, masks)]
        change = max((float(np.max(np.abs(a[~mk] - b[~mk]))) for a, b, mk in zip(new, fills, masks)
                      if (~mk).any()), default=0.0)
        fitted_on = ("complete stretches" if on_stretches else
                     "outputs filled by linear interpolation" if it == 1 else "outputs filled by the previous model")
        history.append({"iteration": it, "fitted_on": fitted_on, "order": int(model.order),
                        "delay": dict(est.delay_), "delay_searched": est.delay == "auto",
                        "measured_fit_percent": [float(f) for f in fit], "next_fill_change_m": change})
        if previous is not None and np.all(np.abs(fit - previous) < tolerance):
            converged = True
            break
        previous, fills = fit, new
    est, kept = _best(whole, segments, scored, refit)
    if held and est.model_ is not held["model"]:
        est = _as_searched(est, held["model"], held["iteration"], options["delay"])
    decisions = {
        "method": METHOD,
        **_missing_counts(segments, masks),
        "first_model": ({"fitted_on": "complete stretches", "stretches": len(stretches),
                         "min_stretch_s": _first_stretch(segments, options) * segments[0].dt}
                        if first is not None else
                        {"fitted_on": "outputs filled by linear interpolation",
                         "why": first_failure or "no run of measured samples is long enough"}),
        "iterations": len(history),
        "converged": converged,
        "kept": kept,
        **({"delay": {"mode": "auto", "per_axis": held["delay"], "searched_on_iteration": held["iteration"],
                      "rule": f"chosen by the delay search of iteration {held['iteration']} (the first fit on "
                              "whole segments), held fixed in the refits after it"}} if held else {}),
        "measured_fit_percent": [float(f) for f in measured_fit(est.model_, scored)],
        "tolerance_percent_points": float(tolerance),
        "max_iterations": int(max_iterations),
        "history": history,
    }
    if not converged:
        decisions["warning"] = (f"the measured-sample fit still changed by more than {tolerance:g} points after "
                                f"{max_iterations} fits; the best of them on the measured samples is kept")
    return est, decisions


def _first_model(segments, options: dict, progress=None):
    """``(stretches, first model or None, why it failed or None)``: N4SID on the complete stretches
    (:func:`complete_stretches`, at least :func:`_first_stretch` samples each)."""
    from sysid.identification.n4sid import N4SID

    stretches = complete_stretches(segments, _first_stretch(segments, options))
    if not stretches:
        return stretches, None, None
    try:
        return stretches, N4SID(**options).fit(stretches, progress=progress), None
    except (IdentificationError, np.linalg.LinAlgError, ValueError) as exc:
        return stretches, None, getattr(exc, "problem", str(exc))


def _missing_counts(segments, masks) -> dict:
    """The unmeasured samples: per segment that has any (``segments``), in all (``n_unmeasured``) and
    as a fraction of every sample (``missing_fraction``)."""
    n_missing = sum(int((~mk).sum()) for mk in masks)
    return {"segments": {s.name: int((~mk).sum()) for s, mk in zip(segments, masks) if (~mk).any()},
            "n_unmeasured": n_missing, "missing_fraction": n_missing / max(1, sum(mk.size for mk in masks))}


def _as_option(delay: dict):
    """The per-axis delay ``delay`` (``N4SID.delay_``) as the ``delay`` option: one integer when the
    axes share it, else the per-axis dict (of the axes x, y, z the data has); None when it cannot be
    given (unnamed axes, beyond three outputs, with different delays: the refits then search again)."""
    values = set(delay.values())
    if len(values) == 1:
        return int(next(iter(values)))
    return {a: int(delay[a]) for a in AXES if a in delay} if set(delay) <= set(AXES) else None


def _as_searched(est, searched, iteration: int, asked):
    """``est``, a refit given the delay held from the search of fit ``iteration`` (whose model is
    ``searched``), with its model's records saying so (:meth:`N4SID.set_records`): the delay
    decisions (the model's, and each axis's the search's own, candidates and all) name the iteration
    searched on, and the parameters the delay asked for (``asked``), not the one given to the refit."""
    model = est.model_
    decisions = {**model.decisions,
                 "delay": {**model.decisions["delay"], "mode": "auto", "searched_on_iteration": iteration}}
    if "per_axis" in model.decisions:
        decisions["per_axis"] = {
            a: {**d, "delay": {**searched.decisions["per_axis"][a]["delay"], "searched_on_iteration": iteration}}
            for a, d in model.decisions["per_axis"].items()}
    return est.set_records(decisions=decisions, parameters={"delay": asked})


def _best(whole, segments, scored, refit):
    """The fit on whole segments with the best measured-sample fit, and what was kept.

    ``whole``: ``(iteration, estimator, fit per output, the fills it was fitted on)``.  In the
    decoupled structure each axis is identified from its own channels alone, so the best
    iteration of each axis is taken: one more fit on the fills that gave each axis its best
    (each column from its own iteration) reproduces those axes' blocks exactly.
    """
    fits = np.array([np.where(np.isfinite(f), f, -np.inf) for _, _, f, _ in whole])
    top = int(np.argmax(fits.mean(axis=1)))
    it, est, _, _ = whole[top]
    if est.model_.structure != "decoupled" or est.model_.n_outputs < 2:
        return est, {"rule": "the fit with the best mean measured-sample fit", "iteration": it}
    pick = [int(np.argmax(fits[:, j])) for j in range(fits.shape[1])]
    axes = list(est.model_.outputs)
    kept = {"rule": "per axis, the fit with the best measured-sample fit (the decoupled axes are "
                    "identified apart)", "per_axis": {a: whole[k][0] for a, k in zip(axes, pick)}}
    if len(set(pick)) == 1:
        return whole[pick[0]][1], kept
    ys = [np.column_stack([whole[k][3][i][:, j] for j, k in enumerate(pick)]) for i in range(len(segments))]
    return refit(ys), kept
