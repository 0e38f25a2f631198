"""Velocity estimate of a position record on a uniform grid: Kalman filter or RTS smoother.

The model is the one of the flight-side filter (:mod:`erg.estimator`): constant
velocity per axis, position measured, ``R`` the measurement variance [m^2],
``Q`` the white-acceleration noise intensity [m^2/s^3].  The filter is causal
(what the flight code sees); the Rauch-Tung-Striebel smoother uses the whole
record and is the default for identification datasets.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from erg.estimator import constant_velocity_model, per_axis, predict, update

METHODS = ("smoother", "filter")


@dataclass(frozen=True)
class StateEstimate:
    """Estimated position and velocity on the grid.

    Attributes
    ----------
    position : ndarray (n, 3), estimated position [m]
    velocity : ndarray (n, 3), estimated velocity [m/s]
    covariance : ndarray (n, 3, 2, 2), covariance of ``[p, p_dot]`` per axis
    method : str, ``filter`` or ``smoother``
    """

    position: np.ndarray
    velocity: np.ndarray
    covariance: np.ndarray
    method: str


def _initial_state(y: np.ndarray, R: np.ndarray, v0_std: float) -> tuple[np.ndarray, np.ndarray]:
    finite = np.isfinite(y)
    if not np.all(finite.any(axis=0)):
        raise ValueError("position record has an axis without any finite sample")
    first = np.argmax(finite, axis=0)
    p0 = y[first, np.arange(3)]
    x0 = np.column_stack([p0, np.zeros(3)])
    P0 = np.zeros((3, 2, 2))
    P0[:, 0, 0] = np.where(finite[0], R, 1.0)
    P0[:, 1, 1] = v0_std**2
    return x0, P0


def _forward(y, dt, R, Q, v0_std):
    n = y.shape[0]
    F, Qd = constant_velocity_model(dt, Q)
    R = per_axis(R, "R")
    xf = np.empty((n, 3, 2))
    Pf = np.empty((n, 3, 2, 2))
    xp = np.empty((n, 3, 2))
    Pp = np.empty((n, 3, 2, 2))
    x, P = _initial_state(y, R, v0_std)
    xp[0], Pp[0] = x, P
    xf[0], Pf[0] = x, P
    for k in range(1, n):
        x, P = predict(x, P, F, Qd)
        xp[k], Pp[k] = x, P
        x, P = update(x, P, y[k], R)
        xf[k], Pf[k] = x, P
    return F, xf, Pf, xp, Pp


def kalman_filter(y: np.ndarray, dt: float, *, R=1e-6, Q=0.01, v0_std: float = 1.0) -> StateEstimate:
    """Causal filter over a position record.

    Parameters
    ----------
    y : ndarray (n, 3), measured position [m] on a uniform grid; NaN = no measurement
    dt : float, grid period [s]
    R : float or (3,), measurement variance [m^2]
    Q : float or (3,), white-acceleration intensity [m^2/s^3]
    v0_std : float, initial velocity standard deviation [m/s]

    Returns
    -------
    StateEstimate, identical sample by sample to :class:`erg.estimator.VelocityKF`
    reset on the first sample and stepped on the others.
    """
    y = _check(y)
    _, xf, Pf, _, _ = _forward(y, dt, R, Q, v0_std)
    return StateEstimate(xf[:, :, 0].copy(), xf[:, :, 1].copy(), Pf, "filter")


def rts_smoother(y: np.ndarray, dt: float, *, R=1e-6, Q=0.01, v0_std: float = 1.0) -> StateEstimate:
    """Rauch-Tung-Striebel smoother over a position record (same arguments as :func:`kalman_filter`)."""
    y = _check(y)
    F, xf, Pf, xp, Pp = _forward(y, dt, R, Q, v0_std)
    n = y.shape[0]
    xs = xf.copy()
    Ps = Pf.copy()
    for k in range(n - 2, -1, -1):
        C = Pf[k] @ F.T @ np.linalg.inv(Pp[k + 1])  # (3, 2, 2)
        xs[k] = xf[k] + np.einsum("aij,aj->ai", C, xs[k + 1] - xp[k + 1])
        Ps[k] = Pf[k] + C @ (Ps[k + 1] - Pp[k + 1]) @ np.swapaxes(C, 1, 2)
    return StateEstimate(xs[:, :, 0].copy(), xs[:, :, 1].copy(), Ps, "smoother")


def estimate_velocity(
    y: np.ndarray,
    dt: float,
    *,
    method: str = "smoother",
    R=1e-6,
    Q=0.01,
    runs: list[tuple[int, int]] | None = None,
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
    """
    if method not in METHODS:
        raise ValueError(f"velocity method must be one of {METHODS}, got {method!r}")
    y = _check(y)
    fn = rts_smoother if method == "smoother" else kalman_filter
    out = np.full(y.shape, np.nan)
    for start, stop in [(0, y.shape[0])] if runs is None else runs:
        part = y[start:stop]
        if stop > start and np.all(np.isfinite(part).any(axis=0)):
            out[start:stop] = fn(part, dt, R=R, Q=Q).velocity
    return out


def _check(y) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[1] != 3 or y.shape[0] < 1:
        raise ValueError(f"position record must have shape (n, 3) with n >= 1, got {y.shape}")
    return y
