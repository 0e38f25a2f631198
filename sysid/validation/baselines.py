"""Baseline models a validated model must beat.

Convention: signals are arrays ``(n_samples, n_channels)``, positions [m],
channel ``j`` of the input (reference) drives channel ``j`` of the output.

- identity: position = reference, what a governor assuming perfect tracking believes.
- first order per axis: ``tau y' + y = g u + c``, sampled by zero-order hold,
  fitted by output-error least squares (simulation, not one-step equation error).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal


def identity_response(u) -> np.ndarray:
    """The identity model's output: ``y_hat = u``, shape (n_samples, m) [m]."""
    return np.asarray(u, float).copy()


@dataclass(frozen=True)
class FirstOrderBaseline:
    """First-order lag per axis, ``x[k+1] = a x[k] + (1 - a)(g u[k] + c)``, ``y = x``.

    Attributes
    ----------
    dt : float, sample period [s]
    time_constant : ndarray (p,), tau [s]
    gain : ndarray (p,), DC gain g [m/m]
    offset : ndarray (p,), c [m]
    fitted_on : tuple of str, names of the segments it was fitted on
    """

    dt: float
    time_constant: np.ndarray
    gain: np.ndarray
    offset: np.ndarray
    fitted_on: tuple[str, ...] = ()

    def simulate(self, u, x0) -> np.ndarray:
        """Output for input ``u`` (n_samples, p) [m] from initial position ``x0`` (p,) [m]."""
        u = np.asarray(u, float)
        x0 = np.asarray(x0, float).reshape(-1)
        return np.column_stack(
            [
                _simulate_axis(self.time_constant[j], self.gain[j], self.offset[j], u[:, j], x0[j], self.dt)
                for j in range(u.shape[1])
            ]
        )

    def as_dict(self) -> dict:
        return {
            "kind": "first-order per axis (output-error least squares)",
            "time_constant_s": self.time_constant.tolist(),
            "gain": self.gain.tolist(),
            "offset_m": self.offset.tolist(),
            "fitted_on": list(self.fitted_on),
        }


def _simulate_axis(tau, g, c, u, x0, dt) -> np.ndarray:
    a = np.exp(-dt / tau)
    out, _ = signal.lfilter([0.0, 1.0 - a], [1.0, -a], g * u + c, zi=[x0])
    return out


def _rows(name, u, y, measured=None):
    """``(name, u, y, rows)``: the rows that count, and ``y`` interpolated across the others."""
    if measured is None:
        return name, u, y, slice(None)
    from sysid.identification.missing import interpolate_missing

    return name, u, interpolate_missing(y, measured), np.asarray(measured, dtype=bool)


def fit_first_order(segments, dt: float) -> FirstOrderBaseline:
    """Fit the first-order baseline on training segments, each axis on its own.

    Parameters
    ----------
    segments : list of (name, u, y) or (name, u, y, measured) with u, y arrays (n_i, p) [m]
        and ``measured`` (n_i,) bool or None: only measured samples count (the simulation
        starts from the first sample interpolated between measured ones)
    dt : float, sample period [s]

    Returns
    -------
    FirstOrderBaseline
    """
    if not segments:
        raise ValueError("fit_first_order needs at least one segment")
    names = tuple(seg[0] for seg in segments)
    segments = [_rows(*seg) for seg in segments]
    p = segments[0][2].shape[1]
    taus, gains, offsets = np.empty(p), np.empty(p), np.empty(p)
    for j in range(p):
        def residuals(theta, j=j):
            tau, g, c = np.exp(theta[0]), theta[1], theta[2]
            return np.concatenate(
                [(y[:, j] - _simulate_axis(tau, g, c, u[:, j], y[0, j], dt))[m] for _, u, y, m in segments]
            )

        sol = optimize.least_squares(residuals, x0=[0.0, 1.0, 0.0], method="lm")
        taus[j], gains[j], offsets[j] = np.exp(sol.x[0]), sol.x[1], sol.x[2]
    return FirstOrderBaseline(dt, taus, gains, offsets, names)
