"""Prediction from a measured state: start at the measured position and velocity, roll ahead.

System-identification benchmarks of quadrotors grade a model by how far its prediction from the
measured state drifts over a horizon (the drone's own onboard controller needs exactly that):
at every sample ``t0`` the model state is the one the measurement gives,

    dx(t0) = S m(t0) + U U^T dx_prior(t0),   m = [p - y0 - D du;  p_dot - C B du],   du = u - u0

with ``S = pinv([C; C A])`` (``p_dot = C A x + C B u`` with the direct term of the input) and ``U``
the coordinates ``[p; p_dot]`` does not fix.  Those (an attitude lag per axis) come from the
model itself, run on the record up to ``t0``: ``dx_prior(t0) = Ad dx(t0 - 1) + Bd du(t0 - 1)``, the
discrete twin of the governor's reduced-order observer (:class:`erg.Governor`; it uses no
measurement after ``t0``).  A model whose unmeasured part is not stable (``U^T Ad U`` with an
eigenvalue of modulus >= 1) takes them at zero (the minimum-norm state), as the governor takes
them at the equilibrium.  Exactly 6 states: ``dx(t0) = S m(t0)``.  The discrete model then runs
``H`` steps on the recorded inputs; the error at ``t0 + H`` counts where both ``t0`` and
``t0 + H`` are measured.  A model with input-delay states runs as its plant
(:func:`sysid.identification.delay.undelay`) driven by the recorded inputs of ``d_j`` samples
earlier: the delay states hold nothing the record does not, so they are known, not guessed.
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


def predict_from_measured(model, u, p, v, horizon: int, measured=None) -> np.ndarray:
    """Positions (n, 3) predicted ``horizon`` samples ahead from the measured state.

    Parameters
    ----------
    model : StateSpaceModel with three position outputs
    u : ndarray (n, m), inputs [m, m/s]; p : ndarray (n, 3), measured positions [m];
    v : ndarray (n, 3), measured velocity estimate [m/s]
    horizon : int >= 1 [samples]
    measured : ndarray (n,) bool or None, the samples whose ``p`` is a measurement (None: every
        finite one); the others (a dropout's fill) start no prediction and do not correct the model state

    Returns
    -------
    p_hat : ndarray (n, 3); row ``t`` predicted from the state at ``t - horizon`` (NaN for
    ``t < horizon``)
    """
    h = int(horizon)
    if h < 1:
        raise ValueError(f"horizon must be >= 1 sample, got {horizon!r}")
    from sysid.identification.delay import undelay

    model, delays = undelay(model)
    d = model.discrete
    A, B = _continuous_A(model)
    C, D = np.asarray(d.C, float), np.asarray(d.D, float)
    S = np.linalg.pinv(np.vstack([C, C @ A]))
    u, p, v = (np.asarray(a, float) for a in (u, p, v))
    du = u - np.asarray(model.u0, float)
    for j, k in enumerate(delays):  # the input that reaches the plant: the one of k samples before
        if k:
            du[:, j] = np.concatenate([np.full(min(k, du.shape[0]), du[0, j]), du[: max(du.shape[0] - k, 0), j]])
    y0 = np.asarray(model.y0, float)
    n = u.shape[0]
    out = np.full((n, p.shape[1]), np.nan)
    if n <= h:
        return out
    starts = np.arange(n - h)
    Ad, Bd = np.asarray(d.A, float), np.asarray(d.B, float)
    meas = np.hstack([p - y0 - du @ D.T, v - du @ (C @ B).T])
    if measured is not None:
        meas[~np.asarray(measured, dtype=bool)] = np.nan
    X = _observed_states(S, Ad, Bd, meas, du)[starts]
    X[~np.isfinite(meas[starts]).all(axis=1)] = np.nan  # a prediction starts from a measured state only
    for j in range(h):
        X = X @ Ad.T + du[starts + j] @ Bd.T
    out[starts + h] = X @ C.T + du[starts + h] @ D.T + y0
    return out


def _observed_states(S, Ad, Bd, meas, du) -> np.ndarray:
    """Model state (n_samples, n) at every sample: the measured part ``S m`` and, for the
    coordinates ``m`` does not fix, the model's own prediction from the sample before (zero when
    that part of the model is not stable); a sample with no measurement is predicted whole."""
    N, n = meas.shape[0], S.shape[0]
    Us, sv, _ = np.linalg.svd(S, full_matrices=True)
    rank = int((sv > 1e-9 * max(float(sv.max()), 1e-300)).sum())
    U = Us[:, rank:]
    measured = np.isfinite(meas).all(axis=1)
    if U.shape[1] == 0 or np.max(np.abs(np.linalg.eigvals(U.T @ Ad @ U))) >= 1.0:
        return np.where(measured[:, None], np.nan_to_num(meas) @ S.T, np.nan)
    P = U @ U.T
    X = np.empty((N, n))
    SmT = np.nan_to_num(meas) @ S.T
    drive = du @ Bd.T
    x = SmT[int(np.argmax(measured))] if measured.any() else np.zeros(n)
    for k in range(N):
        if measured[k]:
            x = SmT[k] + P @ x
        X[k] = x
        x = Ad @ x + drive[k]
    return X


def mean_position_error(model, segments, horizon: int) -> float | None:
    """Mean Euclidean error [m] of :func:`predict_from_measured` over ``segments``.

    ``segments``: iterable of ``(u, p, v, measured)`` (``measured`` (n,) bool or None: every
    sample).  Counts the targets whose start and target samples are both measured; None when
    there is none.
    """
    total, count = 0.0, 0
    h = int(horizon)
    for u, p, v, measured in segments:
        p_hat = predict_from_measured(model, u, p, v, h, measured)
        ok = np.isfinite(p_hat).all(axis=1)
        if measured is not None:
            m = np.asarray(measured, dtype=bool)
            ok[h:] &= m[h:] & m[:-h]  # (the first h rows are NaN: no start before them)
        err = np.linalg.norm(p_hat[ok] - np.asarray(p, float)[ok], axis=1)
        total += float(err.sum())
        count += int(err.size)
    return None if count == 0 else total / count
