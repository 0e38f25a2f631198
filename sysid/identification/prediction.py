"""Prediction from a measured state: start at the measured position and velocity, roll ahead.

System-identification benchmarks of quadrotors grade a model by how far its prediction from the
measured state drifts over a horizon (the drone's own onboard controller needs exactly that):
at every sample ``t0`` the model state is the one the measurement gives,

    dx(t0) = pinv([C; C A]) [p(t0) - y0 - D du(t0);  p_dot(t0) - C B du(t0)],   du = u - u0

(the minimum-norm state with that position and velocity: exact for 6 states; ``p_dot = C A x +
C B u`` with the direct term of the input), and the discrete model runs ``H`` steps on the
recorded inputs.  The error at ``t0 + H`` counts where both ``t0`` and ``t0 + H`` are measured.
Arrays are ``(n_samples, n_channels)``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg


def _continuous_A(model) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of ``model``: its own, else the matrix logarithm of its discrete part."""
    if model.continuous is not None:
        return np.asarray(model.continuous.A, float), np.asarray(model.continuous.B, float)
    d = model.discrete
    n, m = d.B.shape
    M = np.block([[d.A, d.B], [np.zeros((m, n)), np.eye(m)]])
    L = np.real(scipy.linalg.logm(M)) / float(model.dt)
    return L[:n, :n], L[:n, n:]


def predict_from_measured(model, u, p, v, horizon: int) -> np.ndarray:
    """Positions (n, 3) predicted ``horizon`` samples ahead from the measured state.

    Parameters
    ----------
    model : StateSpaceModel with three position outputs
    u : ndarray (n, m), inputs [m, m/s]; p : ndarray (n, 3), measured positions [m];
    v : ndarray (n, 3), measured velocity estimate [m/s]
    horizon : int >= 1 [samples]

    Returns
    -------
    p_hat : ndarray (n, 3); row ``t`` predicted from the state at ``t - horizon`` (NaN for
    ``t < horizon``)
    """
    h = int(horizon)
    if h < 1:
        raise ValueError(f"horizon must be >= 1 sample, got {horizon!r}")
    d = model.discrete
    A, B = _continuous_A(model)
    C, D = np.asarray(d.C, float), np.asarray(d.D, float)
    S = np.linalg.pinv(np.vstack([C, C @ A]))
    u, p, v = (np.asarray(a, float) for a in (u, p, v))
    du = u - np.asarray(model.u0, float)
    y0 = np.asarray(model.y0, float)
    n = u.shape[0]
    out = np.full((n, p.shape[1]), np.nan)
    if n <= h:
        return out
    starts = np.arange(n - h)
    meas = np.hstack([p[starts] - y0 - du[starts] @ D.T, v[starts] - du[starts] @ (C @ B).T])
    X = meas @ S.T
    Ad, Bd = np.asarray(d.A, float), np.asarray(d.B, float)
    for j in range(h):
        X = X @ Ad.T + du[starts + j] @ Bd.T
    out[starts + h] = X @ C.T + du[starts + h] @ D.T + y0
    return out


def mean_position_error(model, segments, horizon: int) -> float | None:
    """Mean Euclidean error [m] of :func:`predict_from_measured` over ``segments``.

    ``segments``: iterable of ``(u, p, v, measured)`` (``measured`` (n,) bool or None: every
    sample).  Counts the targets whose start and target samples are both measured; None when
    there is none.
    """
    total, count = 0.0, 0
    h = int(horizon)
    for u, p, v, measured in segments:
        p_hat = predict_from_measured(model, u, p, v, h)
        ok = np.isfinite(p_hat).all(axis=1)
        if measured is not None:
            m = np.asarray(measured, dtype=bool)
            ok[h:] &= m[h:] & m[:-h]  # (the first h rows are NaN: no start before them)
        err = np.linalg.norm(p_hat[ok] - np.asarray(p, float)[ok], axis=1)
        total += float(err.sum())
        count += int(err.size)
    return None if count == 0 else total / count
