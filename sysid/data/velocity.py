"""Velocity estimate of a position record on a uniform grid: Kalman filter or RTS smoother.

The model is the one of the flight-side filter (:mod:`erg.estimator`): constant
velocity per axis, position measured, ``R`` the measurement variance [m^2],
``Q`` the white-acceleration noise intensity [m^2/s^3].  The filter is causal
(what the flight code sees); the Rauch-Tung-Striebel smoother uses the whole
record and is the default for identification datasets.

Long records are fast: the covariance recursion does not depend on the data,
so once it has converged (a few dozen samples after the start or a missing
measurement) the filter and the smoother are linear time-invariant
recursions, run in bulk by :func:`scipy.signal.lfilter` as real second-order recursions.  Near
the start and around missing samples the exact time-varying recursion runs;
its covariance depends only on where it started and on which samples were
missing since, so each such path's covariances and gains are computed once per
process and reused (on every log of that grid and noise); after a gap of whole
missing frames entered from the steady state, the gains of the recovery are
computed once per gap length and reused.  Both paths agree
with the textbook recursion to rounding (see ``tests/sysid/data/test_velocity.py``).
The bulk recursions run block by block, the filter state handed on (bit for bit
one pass), and the smoother writes over the filtered states.  The three axes are
independent filters, and :func:`estimate_velocity` runs them one axis at a time
(the same arithmetic as all three together), so a record holds one ``(n, 1, 2)``
state array besides the velocity it returns.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from erg.estimator import constant_velocity_model, per_axis, update

METHODS = ("smoother", "filter")
_RTOL = 1e-12  # covariance counts as converged within this relative distance


@dataclass(frozen=True)
class StateEstimate:
    """Estimated position and velocity on the grid.

    Attributes
    ----------
    position : ndarray (n, 3), estimated position [m]
    velocity : ndarray (n, 3), estimated velocity [m/s]
    method : str, ``filter`` or ``smoother``
    """

    position: np.ndarray
    velocity: np.ndarray
    method: str


class _Model:
    """Matrices of the axes (three, or one: :meth:`axis`) and the steady state of their Riccati recursion.

    The covariance recursion runs on Python floats, axis by axis (a covariance is ``(P00, P01, P11)``
    per axis: :func:`_predicted`, :func:`_updated`, :func:`_smoother_gain`): its steps are 2 x 2, where
    numpy's per-call overhead is most of the cost.  The steady matrices the bulk recursions use
    (``Pf``, ``Pp``, ``K``, ``C``, ``A``, ``D``) are arrays (d, ...).
    """

    def __init__(self, dt, R, Q):
        self.F, self.Qd = constant_velocity_model(dt, Q)
        self.R = per_axis(R, "R")
        self.f = float(self.F[0, 1])
        self.q = [(float(Qa[0, 0]), float(Qa[0, 1]), float(Qa[1, 1])) for Qa in self.Qd]
        self.r = [float(r) for r in self.R]
        self._steady_state()

    def axis(self, a: int) -> "_Model":
        """The model of axis ``a`` alone (arrays of one axis; its own recovery cache)."""
        one = object.__new__(_Model)
        one.F, one.Qd, one.R, one.f = self.F, self.Qd[a : a + 1], self.R[a : a + 1], self.f
        for name in ("q", "r", "_pf", "_pp", "_tol"):
            setattr(one, name, getattr(self, name)[a : a + 1])
        for name in ("Pf", "Pp", "K", "C", "A", "D"):
            setattr(one, name, getattr(self, name)[a : a + 1])
        one._empty_caches()
        return one

    def _steady_state(self) -> None:
        P = np.tile(np.diag([1.0, 1.0]), (self.R.size, 1, 1))
        for _ in range(10_000):
            Pp = self.F @ P @ self.F.T + self.Qd
            _, P_new = update(np.zeros((self.R.size, 2)), Pp, np.zeros(self.R.size), self.R)
            done = bool((np.abs(P_new - P) <= 1e-14 * np.abs(P)).all())  # np.allclose(rtol=1e-14, atol=0)
            P = P_new
            if done:
                break
        self.Pf = P
        self.Pp = self.F @ P @ self.F.T + self.Qd
        self._pf = [(float(Pa[0, 0]), float(Pa[0, 1]), float(Pa[1, 1])) for Pa in self.Pf]
        self._pp = [(float(Pa[0, 0]), float(Pa[0, 1]), float(Pa[1, 1])) for Pa in self.Pp]
        self._tol = [tuple(_RTOL * abs(x) for x in Pa) for Pa in self._pf]  # of :meth:`steady`
        self.K = self.Pp[:, :, 0] / (self.Pp[:, 0, 0] + self.R)[:, None]  # (d, 2)
        self.C = self.Pf @ self.F.T @ np.linalg.inv(self.Pp)  # (d, 2, 2) smoother gain
        H = np.array([[1.0, 0.0]])
        self.A = (np.eye(2) - self.K[:, :, None] * H) @ self.F  # x_k = A x_{k-1} + K y_k
        self.D = np.eye(2) - self.C @ self.F  # xs_k = C xs_{k+1} + D xf_k
        self._empty_caches()

    def _empty_caches(self) -> None:
        """The model's caches, empty: recovery gains per gap length, and the off-steady steps."""
        self._recovery: dict[int, tuple | None] = {}
        self._off_steady = _Step(self._pp, None, None, True)  # root: the steady state itself
        self._starts: dict[bytes, _Step] = {}  # roots: the initial covariances
        self._kept = 0  # steps this model's cache holds (at most _STEPS_MAX)

    def _predicted(self, P: list) -> list:
        return [_predicted(Pa, self.f, q) for Pa, q in zip(P, self.q)]

    def _gains(self, P: list, Pp: list) -> list:
        """RTS gains (per axis, (C00, C01, C10, C11)) after the filtered covariances ``P``, whose predictions are ``Pp``."""
        return [_smoother_gain(Pa, Ppa, self.f) for Pa, Ppa in zip(P, Pp)]

    def recovery(self, m: int):
        """Gains after ``m`` wholly missing frames entered from the steady state.

        Returns ``(K_seq, C_seq)``: filter gains (zero while missing) and smoother gains
        of the T steps until the covariance is steady again (the last step is steady), each
        step's per axis (``(K0, K1)``, ``(C00, C01, C10, C11)``), or None if it does not settle.
        """
        if m not in self._recovery:
            Pp, K_seq, C_seq = self._pp, [], []
            missing = [(0.0, 0.0)] * len(self.r)
            for j in range(m + 10_000):
                if j >= m:
                    K, P = zip(*[_updated(Ppa, r) for Ppa, r in zip(Pp, self.r)])
                else:
                    K, P = missing, Pp
                Pp = self._predicted(P)
                K_seq.append(K)
                C_seq.append(self._gains(P, Pp))
                if j >= m and self.steady(P):
                    break
            else:
                K_seq = None
            self._recovery[m] = None if K_seq is None else (K_seq, C_seq)
        return self._recovery[m]

    def steady(self, P: list) -> bool:
        """Whether the covariances ``P`` (per axis) are the steady state's, within ``_RTOL`` relative."""
        for (a, b, c), (ta, tb, tc), (sa, sb, sc) in zip(P, self._tol, self._pf):
            if not (abs(a - sa) <= ta and abs(b - sb) <= tb and abs(c - sc) <= tc):  # NaN: not steady
                return False
        return True

    def start(self, P0: np.ndarray) -> "_Step":
        """The root of the cached steps from the initial covariance ``P0`` (d, 2, 2), with its smoother gain."""
        key = P0.tobytes()
        root = self._starts.get(key)
        if root is None:
            P = [(float(Pa[0, 0]), float(Pa[0, 1]), float(Pa[1, 1])) for Pa in P0]
            Pp = self._predicted(P)
            root = _Step(Pp, None, self._gains(P, Pp), self.steady(P))
            if self._kept < _STEPS_MAX:
                self._starts[key] = root
                self._kept += 1
        return root

    def off_steady_step(self, before: "_Step", seen: np.ndarray) -> "_Step":
        """The step after ``before`` with the axes ``seen`` (d,) measured, from the cache of the paths
        off the steady state (computed the first time)."""
        key = seen.tobytes()
        step = before.next.get(key)
        if step is None:
            flags = seen.tolist()
            P, gain = [], []
            for Ppa, r, s in zip(before.Pp, self.r, flags):
                K, Pa = _updated(Ppa, r) if s else ((0.0, 0.0), Ppa)
                P.append(Pa)
                gain.append(K)
            steady = self.steady(P)
            Pp = None if steady else self._predicted(P)
            step = _Step(Pp, gain if any(flags) else None, None if steady else self._gains(P, Pp), steady)
            if self._kept < _STEPS_MAX:
                before.next[key] = step
                self._kept += 1
        return step


def _predicted(P: tuple, f: float, q: tuple) -> tuple:
    """One axis' time update ``F P F' + Qd`` of ``P`` = (P00, P01, P11), ``F = [[1, f], [0, 1]]``."""
    a, b, c = P
    t = b + f * c
    return a + f * b + t * f + q[0], t + q[1], c + q[2]


def _updated(P: tuple, r: float) -> tuple[tuple, tuple]:
    """One axis' measurement update of ``P`` (position measured, variance ``r``): the gain (K0, K1) and
    the covariance, symmetrised as :func:`erg.estimator.update` computes it."""
    a, b, c = P
    s = a + r
    k0, k1 = a / s, b / s
    return (k0, k1), (a - k0 * a, 0.5 * ((b - k0 * b) + (b - k1 * a)), c - k1 * b)


def _smoother_gain(P: tuple, Pp: tuple, f: float) -> tuple:
    """One axis' RTS gain ``P F' Pp^-1`` (C00, C01, C10, C11) after the filtered ``P``, predicted ``Pp``."""
    a, b, c = P
    A, B, C = Pp
    det = A * C - B * B
    u0, u1 = a + b * f, b + c * f  # P F', first column (the second is (b, c))
    return (u0 * C - b * B) / det, (b * A - u0 * B) / det, (u1 * C - c * B) / det, (c * A - u1 * B) / det


class _Step:
    """One step of the covariance recursion off the steady state: the predictions ``Pp`` of the covariances
    after it (the next step's, per axis (P00, P01, P11); None once steady again), the filter gain it
    applies (per axis (K0, K1), zero on unmeasured axes; None if no axis is measured), the smoother gain
    (per axis (C00, C01, C10, C11); None once steady again), and the steps after it by which axes they measure."""

    __slots__ = ("Pp", "gain", "C", "steady", "next")

    def __init__(self, Pp, gain, C, steady):
        self.Pp, self.gain, self.C, self.steady, self.next = Pp, gain, C, steady, {}


_STEPS_MAX = 1 << 12
"""Most off-steady steps one axis model caches (about 950 bytes each with the recovery gains, 3.9 MB); later
ones are computed, not kept.  The budget is the model's own, so it is freed with the model: a count shared by every model of the
process once filled up for good in a long-lived process and cached nothing after (caching affects the
time only, never the values).  With :func:`_cached_axes`'s 4 grids of 3 axes, at most 47 MB."""


@functools.lru_cache(maxsize=4)
def _cached_axes(dt: float, R: tuple, Q: tuple) -> tuple[_Model, ...]:
    model = _Model(dt, np.array(R), np.array(Q))
    return tuple(model.axis(a) for a in range(3))


def _axis_models(dt, R, Q) -> tuple[_Model, ...]:
    """The three one-axis models of ``(dt, R, Q)``, shared by every record of that grid and noise: the
    steady state and the recovery gains of each gap length are computed once per process, not once per
    log (they depend on the model alone; the same arrays a fresh :class:`_Model` computes)."""
    dt = float(dt)
    constant_velocity_model(dt, Q)  # checks dt and Q, as a fresh model does, before R
    return _cached_axes(dt, tuple(per_axis(R, "R").tolist()), tuple(per_axis(Q, "Q").tolist()))


_BLOCK = 1 << 15
"""Samples per block of :func:`_lti_run` (the recursion carries its state across blocks exactly)."""


def _lti_run(M, B, x0, u, out=None):
    """``x_k = M x_{k-1} + B u_k`` for k = 0..m-1 from ``x_{-1} = x0``, per axis.

    M : (d, 2, 2); B : (d, 2, p); x0 : (d, 2); u : (m, d, p) -> x : (m, d, 2), written
    into ``out`` when given (d axes; ``out`` may be ``u``'s own memory, as the smoother
    passes it: each block is read before it is written).

    Each state component obeys a real second-order recursion with the characteristic
    polynomial of ``M`` (Cayley-Hamilton: ``M^2 - t M + d I = 0``)::

        x_k = t x_{k-1} - d x_{k-2} + B u_k + (M - t I) B u_{k-1}

    for every k >= 0, with ``u_{-1} = 0`` and ``x_{-2} = M^{-1} x0`` (``M`` is
    invertible: ``det(I - K H) det(F) = 1 - K_0 > 0`` for the filter, ``det(P_f) / det(P_p) > 0``
    for the smoother gain).  It runs in :func:`scipy.signal.lfilter` on real data -- one
    pass per component, where the modes of ``M`` (a complex pair for these filters) would
    need complex arithmetic; with one input (the filter) ``lfilter`` applies the two input
    gains as its numerator.  Run block by block, the filter state handed on, which is the
    same arithmetic as one pass.
    """
    m, d, p = u.shape
    out = np.empty((m, d, 2)) if out is None else out
    for a in range(d):
        Ma = M[a]
        t, det = float(np.trace(Ma)), float(np.linalg.det(Ma))
        den = [1.0, -t, det]
        B0 = B[a]  # (2, p): gain of u_k
        B1 = (Ma - t * np.eye(2)) @ B0  # (2, p): gain of u_{k-1}
        x_prev = np.asarray(x0[a], dtype=float)
        x_prev2 = np.linalg.solve(Ma, x_prev)
        if p == 1:  # one input: lfilter applies the two input gains itself (numerator), u_{-1} = 0
            nums = [[B0[r, 0], B1[r, 0]] for r in range(2)]
            state = [_initial_conditions(den, x_prev[r], x_prev2[r]) for r in range(2)]
            for b in range(0, m, _BLOCK):
                blk = slice(b, b + _BLOCK)
                ua = u[blk, a, 0]
                if np.shares_memory(ua, out):
                    ua = ua.copy()
                for r in range(2):
                    out[blk, a, r], state[r] = lfilter(nums[r], den, ua, zi=state[r])
            continue
        state = [_initial_conditions(den, x_prev[r], x_prev2[r]) for r in range(2)]
        u_last = np.zeros(p)  # u_{-1}
        for b in range(0, m, _BLOCK):
            blk = slice(b, b + _BLOCK)
            ua = [np.array(u[blk, a, j]) for j in range(p)]  # copies (always): out may alias u
            lagged = [np.concatenate(([u_last[j]], ua[j][:-1])) for j in range(p)]
            u_last = np.array([ua[j][-1] for j in range(p)])
            for r in range(2):
                drive = B0[r, 0] * ua[0] + B1[r, 0] * lagged[0]
                for j in range(1, p):
                    drive += B0[r, j] * ua[j] + B1[r, j] * lagged[j]
                out[blk, a, r], state[r] = lfilter([1.0], den, drive, zi=state[r])
    return out


def _initial_conditions(den, y1: float, y2: float) -> np.ndarray:
    """``lfilter``'s state (2,) for the outputs ``y1``, ``y2`` before the first sample and no input before it
    (:func:`scipy.signal.lfiltic`'s, to the bit, without its generality)."""
    return np.array([-(den[1] * y1 + den[2] * y2), -(den[2] * y1)])


def _initial_state(y: np.ndarray, R: np.ndarray, v0_std: float) -> tuple[np.ndarray, np.ndarray]:
    finite = np.isfinite(y)
    if not np.all(finite.any(axis=0)):
        raise ValueError("position record has an axis without any finite sample")
    d = y.shape[1]
    first = np.argmax(finite, axis=0)
    p0 = y[first, np.arange(d)]
    x0 = np.column_stack([p0, np.zeros(d)])
    P0 = np.zeros((d, 2, 2))
    P0[:, 0, 0] = np.where(finite[0], R, 1.0)
    P0[:, 1, 1] = v0_std**2
    return x0, P0


def _forward(y, model: _Model, v0_std):
    """Filtered states (n, 3, 2), steady flags (n,), and the smoother gains off the steady state.

    Off the steady state the exact recursion runs, its covariances and gains taken from the
    model's cache of the paths from the initial covariance or the steady state
    (:meth:`_Model.off_steady_step`); after a gap of whole missing frames entered from the
    steady state, the gains of the recovery (the same for every gap of that length) come
    from :meth:`_Model.recovery`.
    """
    n = y.shape[0]
    finite = np.isfinite(y)
    measured = finite.all(axis=1)
    blank = ~finite.any(axis=1)
    unmeasured = np.flatnonzero(~measured)  # (u,), few: the index lists stand for (n,) tables
    blank_at = np.flatnonzero(blank)
    run_last = np.append(np.flatnonzero(np.diff(blank_at) != 1), blank_at.size - 1)

    def nxt(k):  # index of the next sample (>= k) not fully measured
        i = np.searchsorted(unmeasured, k)
        return int(unmeasured[i]) if i < unmeasured.size else n

    def nxt_seen(k):  # for a blank k: index of the next sample not blank
        return int(blank_at[run_last[np.searchsorted(run_last, np.searchsorted(blank_at, k))]]) + 1

    def n_unmeasured(a, b):  # samples not fully measured in a:b
        return int(np.searchsorted(unmeasured, b) - np.searchsorted(unmeasured, a))

    d, f = y.shape[1], model.f
    xf = np.empty((2, d, n)).transpose(2, 1, 0)  # (n, d, 2), each component contiguous in time
    steady = np.zeros(n, dtype=bool)
    gains: dict[int, np.ndarray] = {}
    x, P0 = _initial_state(y, model.R, v0_std)
    xf[0] = x
    path = model.start(P0)  # the exact recursion's cached step
    gains[0] = path.C
    is_steady = path.steady
    steady[0] = is_steady
    k = 1
    while k < n:
        if is_steady and measured[k]:
            j = nxt(k)
            _lti_run(model.A, model.K[:, :, None], xf[k - 1], y[k:j][:, :, None], out=xf[k:j])
            steady[k:j] = True
            k = j
            continue
        if is_steady and blank[k]:
            m = nxt_seen(k) - k
            rec = model.recovery(m)
            if rec is not None and k + len(rec[0]) <= n:
                K_seq, C_seq = rec
                T = len(K_seq)
                if n_unmeasured(k + m, k + T) == 0:
                    for a in range(d):
                        xf[k : k + T, a, 0], xf[k : k + T, a, 1] = _recovered(
                            float(xf[k - 1, a, 0]), float(xf[k - 1, a, 1]), y[k : k + T, a].tolist(), m,
                            [K[a] for K in K_seq], f)
                    for j in range(T):
                        gains[k + j] = C_seq[j]
                    steady[k + T - 1] = True
                    del gains[k + T - 1]
                    k += T
                    continue
        # the exact recursion: its covariance depends only on where it started (the initial covariance
        # or the steady state) and on which axes were seen since, so its steps are cached by those
        if is_steady:
            path = model._off_steady
        seen = finite[k]
        path = model.off_steady_step(path, seen)
        for a in range(d):
            p, v = float(xf[k - 1, a, 0]), float(xf[k - 1, a, 1])
            p = p + v * f  # predict
            if path.gain is not None and seen[a]:  # update, as erg.estimator.update computes it
                k0, k1 = path.gain[a]
                e = float(y[k, a]) - p
                p, v = p + k0 * e, v + k1 * e
            xf[k, a, 0], xf[k, a, 1] = p, v
        is_steady = path.steady
        steady[k] = is_steady
        if not is_steady:
            gains[k] = path.C
        k += 1
    return xf, steady, gains


def kalman_filter(y: np.ndarray, dt: float, *, R=1e-6, Q=0.01, v0_std: float = 1.0) -> StateEstimate:
    """Causal filter over a position record.

    Parameters
    ----------
    y : ndarray (n, 3), measured position [m] on a uniform grid; NaN = no measurement
    dt : float, grid period [s]
    R : float or (3,), measurement variance [m^2]
    v0_std : float, initial velocity standard deviation [m/s]
    Q : float or (3,), white-acceleration intensity [m^2/s^3]

    Returns
    -------
    StateEstimate, equal (to rounding) sample by sample to
    :class:`erg.estimator.VelocityKF` reset on the first sample and stepped on the others.
    """
    y = _check(y)
    xf, _, _ = _forward(y, _Model(dt, R, Q), v0_std)
    return StateEstimate(xf[:, :, 0].copy(), xf[:, :, 1].copy(), "filter")


def rts_smoother(y: np.ndarray, dt: float, *, R=1e-6, Q=0.01, v0_std: float = 1.0) -> StateEstimate:
    """Rauch-Tung-Striebel smoother over a position record (same arguments as :func:`kalman_filter`)."""
    xs = _smoothed(_check(y), _Model(dt, R, Q), v0_std)
    return StateEstimate(xs[:, :, 0].copy(), xs[:, :, 1].copy(), "smoother")


def _smoothed(y: np.ndarray, model: _Model, v0_std: float) -> np.ndarray:
    """Smoothed states (n, d, 2) of ``y`` (n, d), written over the filtered ones (the
    backward pass reads each filtered state just before it replaces it)."""
    xs, steady, gains = _forward(y, model, v0_std)
    n, d = y.shape
    off_steady = np.flatnonzero(~steady)  # few; a steady k's stretch starts after the last of them before k
    run_starts = np.flatnonzero(np.diff(off_steady, prepend=-2) != 1)  # where each run of them starts in it
    k = n - 2
    while k >= 0:
        if steady[k]:
            j = int(np.searchsorted(off_steady, k)) - 1
            i = int(off_steady[j]) + 1 if j >= 0 else 0
            run = xs[i : k + 1][::-1]
            _lti_run(model.C, model.D, xs[k + 1], run, out=run)
            k = i - 1
            continue
        j = int(np.searchsorted(off_steady, k))  # k's place among them, and the start of its run
        i = int(off_steady[run_starts[np.searchsorted(run_starts, j, side="right") - 1]])
        C_run = [gains[t] for t in range(i, k + 1)]
        for a in range(d):
            xs[i : k + 1, a, 0], xs[i : k + 1, a, 1] = _smoothed_run(
                xs[i : k + 1, a, 0].tolist(), xs[i : k + 1, a, 1].tolist(), float(xs[k + 1, a, 0]),
                float(xs[k + 1, a, 1]), [C[a] for C in C_run], model.f)
        k = i - 1
    return xs


def _recovered(p: float, v: float, y: list, m: int, K_seq: list, f: float) -> tuple[list, list]:
    """One axis' filtered positions and velocities over a recovery (:meth:`_Model.recovery`) from the
    state ``(p, v)`` before it: ``m`` predictions, then updates by ``y[j]`` with the gains ``K_seq[j]``."""
    ps, vs = [], []
    for j, (k0, k1) in enumerate(K_seq):
        p = p + v * f
        if j >= m:
            e = y[j] - p
            p, v = p + k0 * e, v + k1 * e
        ps.append(p)
        vs.append(v)
    return ps, vs


def _smoothed_run(ps: list, vs: list, p_next: float, v_next: float, C_run: list, f: float) -> tuple[list, list]:
    """One axis' smoothed states over a run of steps off the steady state, backwards from the smoothed
    state ``(p_next, v_next)`` after it: ``xs_k = xf_k + C_k (xs_{k+1} - F xf_k)`` with the gains ``C_run``."""
    for t in range(len(ps) - 1, -1, -1):
        c00, c01, c10, c11 = C_run[t]
        p, v = ps[t], vs[t]
        dp, dv = p_next - (p + v * f), v_next - v
        p_next, v_next = p + (c00 * dp + c01 * dv), v + (c10 * dp + c11 * dv)
        ps[t], vs[t] = p_next, v_next
    return ps, vs


def estimate_velocity(
    y: np.ndarray,
    dt: float,
    *,
    method: str = "smoother",
    R=1e-6,
    Q=0.01,
    runs: list[tuple[int, int]] | None = None,
    measured: np.ndarray | None = None,
) -> np.ndarray:
    """Velocity (n, 3) [m/s] of a position record, estimated separately on each run.

    Parameters
    ----------
    y : ndarray (n, 3), position [m]; NaN = no measurement (the estimate predicts through it)
    dt : float, grid period [s]
    method : ``smoother`` (default, offline) or ``filter`` (causal)
    R, Q : noise parameters, see :mod:`erg.estimator`
    runs : list of (start, stop), index ranges estimated independently (never across
        the boundaries, e.g. long gaps); default one run over everything.
        Samples outside every run get NaN.
    measured : ndarray (n,) of bool, optional, the samples that are measurements; the
        others count as NaN (the same as passing ``np.where(measured[:, None], y, nan)``,
        without that copy)

    Each run is estimated axis by axis (the axes are independent filters): the same
    result as all three at once, holding one axis' states at a time.
    """
    if method not in METHODS:
        raise ValueError(f"velocity method must be one of {METHODS}, got {method!r}")
    y = _check(y)
    if measured is not None:
        measured = np.asarray(measured, dtype=bool)
        if measured.shape != (y.shape[0],):
            raise ValueError(f"measured must have shape ({y.shape[0]},), got {measured.shape}")
    axes = _axis_models(dt, R, Q)
    out = np.full(y.shape, np.nan, order="F")  # column by column: each axis contiguous
    for start, stop in [(0, y.shape[0])] if runs is None else runs:
        if stop <= start:
            continue
        for a, one in enumerate(axes):
            col = _column(y, measured, start, stop, a)[:, None]
            if not np.isfinite(col).any():  # an axis never measured: the run has no estimate
                out[start:stop] = np.nan
                break
            x = _smoothed(col, one, 1.0) if method == "smoother" else _forward(col, one, 1.0)[0]
            out[start:stop, a] = x[:, 0, 1]
            del x, col
    return out


def _column(y, measured, start, stop, a) -> np.ndarray:
    """Axis ``a`` of ``y[start:stop]`` (contiguous), NaN where not ``measured``."""
    col = y[start:stop, a]
    return np.where(measured[start:stop], col, np.nan) if measured is not None else np.ascontiguousarray(col)


def _check(y) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[1] != 3 or y.shape[0] < 1:
        raise ValueError(f"position record must have shape (n, 3) with n >= 1, got {y.shape}")
    return y
