"""Online velocity estimate from mocap positions: the paper's linear Kalman filter.

Constant-velocity model, one independent 2-state filter per axis (state
``[p, p_dot]``), position measured only.  :func:`predict` and :func:`update` process the
three axes together as arrays of shape ``(3, ...)``; :meth:`VelocityKF.step` runs their
operations axis by axis in floats.  Depends on numpy (and the standard library) only and
holds no module state.

Noise parameters (the seed paper: ``R = 1e-6 I``, ``Q = 0.01 I``, diagonal):

``R``  measurement noise variance of each position coordinate [m^2].
``Q``  process noise intensity of each axis: white acceleration noise of power
       spectral density ``Q`` [m^2/s^3], discretised exactly over the sample
       period ``dt``, so the filter behaves the same at any frame rate.

Reading ``Q`` instead as a per-step covariance on ``[p, p_dot]`` makes the
velocity gain scale with the frame rate, and at 120 Hz gives a velocity error
about ten times larger on a step response; see ``tests/erg/test_estimator.py``.
"""

from __future__ import annotations

import math

import numpy as np

N_AXES = 3
H = np.array([1.0, 0.0])
"""Measurement row of each axis: position only."""


def per_axis(value, name: str) -> np.ndarray:
    """Broadcast a scalar, per-axis (3,) or diagonal (3, 3) noise parameter to shape (3,), checked positive."""
    arr = np.asarray(value, dtype=float)
    if arr.shape == (N_AXES, N_AXES):
        if np.any(arr[~np.eye(N_AXES, dtype=bool)] != 0):
            raise ValueError(f"{name} must be diagonal (the filter is one independent filter per axis), got {value!r}")
        arr = np.diag(arr)
    try:
        arr = np.broadcast_to(arr, (N_AXES,)).copy()
    except ValueError:
        raise ValueError(f"{name} must be a scalar, 3 values or a diagonal 3x3 matrix, got shape {arr.shape}") from None
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be finite and positive (scalar or 3 values), got {value!r}")
    return arr


def constant_velocity_model(dt: float, Q) -> tuple[np.ndarray, np.ndarray]:
    """Discrete constant-velocity model of each axis over one period.

    Parameters
    ----------
    dt : float, sample period [s], > 0
    Q : float or array (3,), white-acceleration noise intensity per axis [m^2/s^3]

    Returns
    -------
    F : ndarray (2, 2), state transition ``[[1, dt], [0, 1]]``
    Qd : ndarray (3, 2, 2), process noise covariance per axis over ``dt``
    """
    dt = float(dt)
    if not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt must be finite and positive [s], got {dt!r}")
    return np.array([[1.0, dt], [0.0, 1.0]]), np.array(_noise_lists(dt, per_axis(Q, "Q").tolist()))


def _noise_lists(dt: float, q) -> list:
    """The process noise covariance per axis over ``dt`` as nested lists (3, 2, 2), for per-axis
    intensities ``q``: ``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]`` (what :meth:`VelocityKF.step` takes at
    every new ``dt``: a mocap clock's jittered frame intervals make most steps one)."""
    b00, b01 = dt**3 / 3.0, dt**2 / 2.0
    return [[[qa * b00, qa * b01], [qa * b01, qa * dt]] for qa in q]


def predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Time update of every axis: ``x`` (3, 2), ``P`` (3, 2, 2) -> predicted (x, P)."""
    return x @ F.T, F @ P @ F.T + Qd


def update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Measurement update of every axis with position ``z`` (3,) [m], variance ``R`` (3,).

    Axes whose measurement is not finite keep the predicted state.
    """
    ok = np.isfinite(z)
    if not np.any(ok):
        return x, P
    S = P[:, 0, 0] + R
    K = P[:, :, 0] / S[:, None]  # (3, 2)
    innov = np.where(ok, z - x[:, 0], 0.0)
    gain = np.where(ok[:, None], K, 0.0)
    x_new = x + gain * innov[:, None]
    P_new = P - gain[:, :, None] * P[:, None, 0, :]
    return x_new, 0.5 * (P_new + np.swapaxes(P_new, 1, 2))


def _step_axes(xs, Ps, dt: float, qd, zs, rs):
    """:func:`predict` then :func:`update` (when ``zs`` is not None) in Python floats, axis by axis, with
    their operations in their order: what :meth:`VelocityKF.step` runs at every frame (on the arrays, numpy's
    per-call overhead made the step 3.4x as long: 117 against 34 us).  ``xs`` (3, 2), ``Ps`` (3, 2, 2), ``qd``
    (3, 2, 2) and ``zs``, ``rs`` (3,) are nested lists, ``zs`` with at least one finite value (else
    None: update() keeps the predicted state and covariance as they are); returns the new ``(xs, Ps)``."""
    out_x, out_P = [], []
    for a in range(N_AXES):
        p, v = xs[a]
        (p00, p01), (p10, p11) = Ps[a]
        (q00, q01), (q10, q11) = qd[a]
        p = p + v * dt  # x @ F.T
        a00, a01 = p00 + dt * p10, p01 + dt * p11  # F @ P (its second row is P's)
        p00, p01, p10, p11 = a00 + a01 * dt + q00, a01 + q01, p10 + p11 * dt + q10, p11 + q11  # (F P) F^T + Qd
        if zs is not None:
            z = zs[a]
            if math.isfinite(z):
                s = p00 + rs[a]
                k0, k1 = (p00 / s, p10 / s) if s != 0.0 else (math.nan, math.nan)
                e = z - p
                p, v = p + k0 * e, v + k1 * e
                p00, p01, p10, p11 = p00 - k0 * p00, p01 - k0 * p01, p10 - k1 * p00, p11 - k1 * p01
            p01 = p10 = 0.5 * (p01 + p10)  # symmetrised, as update() returns it
        out_x.append([p, v])
        out_P.append([[p00, p01], [p10, p11]])
    return out_x, out_P


DT_MAX = 3600.0
"""Longest ``dt`` [s] :meth:`VelocityKF.step` integrates; a longer one is invalid input (estimate kept)."""

KF_STATUSES = ("ok", "predicted", "repeated", "invalid-input")


class VelocityKF:
    """Online constant-velocity Kalman filter of the three position axes.

    :meth:`step` never raises inside the control loop: each call sets :attr:`status`
    (one of ``KF_STATUSES``) and :attr:`reason` --- ``"ok"`` (predicted and fused),
    ``"predicted"`` (no finite measurement on some axis: those axes only predict),
    ``"repeated"`` (``dt == 0``, e.g. a repeated mocap timestamp: the frame carries no
    new time, the estimate is kept), ``"invalid-input"`` (``dt`` not a real number,
    not finite, negative or above ``DT_MAX``: the estimate is kept; or a measurement
    of the wrong shape or type: time passes, nothing is fused).

    Parameters
    ----------
    dt : float, nominal sample period [s] (used when :meth:`step` gets no ``dt``)
    R : float, array (3,) or diagonal (3, 3), position measurement variance [m^2] (paper: 1e-6)
    Q : float, array (3,) or diagonal (3, 3), white-acceleration noise intensity [m^2/s^3] (paper: 0.01)
    v0_std : float, standard deviation of the initial velocity [m/s]

    Examples
    --------
    >>> kf = VelocityKF(1 / 120)
    >>> kf.reset(np.zeros(3))
    >>> p_hat, v_hat = kf.step(np.array([0.001, 0.0, 0.0]))

    The filter a bundle was certified with: ``VelocityKF.from_bundle(bundle)``.
    """

    @classmethod
    def from_bundle(cls, bundle, v0_std: float = 1.0) -> "VelocityKF":
        """The filter whose settings ``bundle.estimator`` carries (rate, R, Q).

        Parameters
        ----------
        bundle : erg.Bundle (or its ``estimator`` dict)
        """
        est = getattr(bundle, "estimator", bundle)
        if not isinstance(est, dict) or est.get("kind") != "constant-velocity-kf":
            raise ValueError(f"bundle estimator is not a constant-velocity-kf: {est!r}")
        rate = float(est["rate_hz"])
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"estimator.rate_hz must be finite and positive, got {rate!r}")
        return cls(1.0 / rate, R=per_axis(est["R"], "R"), Q=per_axis(est["Q"], "Q"), v0_std=v0_std)

    def __init__(self, dt: float, R=1e-6, Q=0.01, v0_std: float = 1.0):
        self.dt = dt
        self.R = R
        self.Q = Q
        self.v0_std = v0_std
        self._x = None
        self._P = None
        self._model = None  # (dt, Q's bytes, Qd as lists) of the last step: a steady loop discretises once
        self._q = None  # (Q's bytes, per-axis Q)
        self._r = None  # (R's bytes, per-axis R)
        self.status = "ok"
        self.reason = ""

    @property
    def covariance(self) -> np.ndarray:
        """Current state covariance per axis, (3, 2, 2) [m^2, m^2/s, m^2/s^2]."""
        self._check_reset()
        return self._P.copy()

    def reset(self, p0: np.ndarray, v0: np.ndarray | None = None) -> None:
        """Start from position ``p0`` (3,) [m] and velocity ``v0`` (3,) [m/s] (default 0)."""
        p0 = np.asarray(p0, dtype=float).reshape(N_AXES)
        if not np.all(np.isfinite(p0)):
            raise ValueError(f"reset needs a finite position p0, got {p0!r}")
        v0 = np.zeros(N_AXES) if v0 is None else np.asarray(v0, dtype=float).reshape(N_AXES)
        R = per_axis(self.R, "R")
        self._x = np.column_stack([p0, v0])
        self._P = np.zeros((N_AXES, 2, 2))
        self._P[:, 0, 0] = R
        self._P[:, 1, 1] = float(self.v0_std) ** 2

    def step(self, p_meas: np.ndarray, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Advance one frame and fuse the measurement.

        Parameters
        ----------
        p_meas : ndarray (3,), measured position [m]; NaN components (occluded
            frame) are skipped: the filter only predicts on those axes
        dt : float, time since the previous step [s] (default: the nominal ``dt``)

        Returns
        -------
        p_hat : ndarray (3,), filtered position [m]
        v_hat : ndarray (3,), filtered velocity [m/s]

        :attr:`status` and :attr:`reason` say what the step did (see the class docstring).
        """
        self._check_reset()
        dt = self.dt if dt is None else dt
        status, reason = _check_dt(dt)
        if status:
            self.status, self.reason = status, reason
            return self._x[:, 0].copy(), self._x[:, 1].copy()
        z = _measurement(p_meas)
        dt = float(dt)
        model = self._model
        qkey = np.asarray(self.Q, dtype=float).tobytes()  # by value: an array edited in place is seen
        if model is None or model[0] != dt or model[1] != qkey:
            if self._q is None or self._q[0] != qkey:
                self._q = (qkey, per_axis(self.Q, "Q").tolist())
            self._model = model = (dt, qkey, _noise_lists(dt, self._q[1]))
        rkey = np.asarray(self.R, dtype=float).tobytes()
        if self._r is None or self._r[0] != rkey:
            self._r = (rkey, per_axis(self.R, "R").tolist())
        zs = None if z is None else z.tolist()
        missed = [] if zs is None else [a for a, v in enumerate(zs) if not math.isfinite(v)]
        fused = None if zs is None or len(missed) == N_AXES else zs
        xs, Ps = _step_axes(self._x.tolist(), self._P.tolist(), dt, model[2], fused, self._r[1])
        self._x, self._P = np.array(xs), np.array(Ps)
        if zs is None:
            self.status, self.reason = "invalid-input", "p_meas is not 3 real numbers: predicted only"
        else:
            self.status = "predicted" if missed else "ok"
            self.reason = f"no finite measurement on axes {missed}" if missed else ""
        return self._x[:, 0].copy(), self._x[:, 1].copy()

    def _check_reset(self) -> None:
        if self._x is None:
            raise RuntimeError("VelocityKF: call reset(p0) before step()")


def _check_dt(dt) -> tuple[str, str]:
    """``("", "")`` for a ``dt`` the filter integrates, else its status and reason."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)):
        return "invalid-input", f"dt must be a real number [s], got {type(dt).__name__}: estimate kept"
    try:
        dt = float(dt)
    except OverflowError:
        return "invalid-input", "dt overflows a float: estimate kept"
    if dt == 0.0:
        return "repeated", "dt = 0 (a repeated timestamp): estimate kept"
    if not (np.isfinite(dt) and 0.0 < dt <= DT_MAX):
        return "invalid-input", f"dt must be finite, > 0 and <= {DT_MAX:g} s, got {dt!r}: estimate kept"
    return "", ""


def _measurement(p_meas):
    """``p_meas`` as a float array (3,), or None when it is not 3 real numbers."""
    try:
        z = np.asarray(p_meas)
        if z.shape != (N_AXES,) or z.dtype.kind not in "fiu":
            return None
        return z.astype(float)
    except (TypeError, ValueError, OverflowError):
        return None
