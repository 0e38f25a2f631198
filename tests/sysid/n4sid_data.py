"""Simulated identification data for the N4SID tests (generated, never downloaded).

Truth: the seed paper's appendix model (tests/conftest.py), discretised by
zero-order hold at 120 Hz; output noise 1 mm; step programs around hover
like the paper's flights (no take-off): piecewise-constant references.
"""

from __future__ import annotations

import numpy as np

from sysid.dataset import IOData
from sysid.realization import c2d_zoh

DT = 1.0 / 120.0
HOVER = np.array([0.0, 0.0, -1.0])


def step_program(rng, n_samples, *, hold=(3.0, 7.0), amplitude=0.6, axes=(0, 1, 2), dt=DT):
    """Piecewise-constant reference (n_samples, 3) [m] around hover; steps on ``axes``."""
    u = np.tile(HOVER, (n_samples, 1))
    for a in axes:
        k = 0
        level = HOVER[a]
        while k < n_samples:
            length = int(rng.uniform(*hold) / dt)
            u[k : k + length, a] = level
            level = HOVER[a] + rng.uniform(-amplitude, amplitude)
            k += length
    return u


def simulate(A, B, C, u, *, x0=None, noise=1e-3, rng=None, dt=DT, y0=None, process=0.0):
    """Discrete ZOH simulation of a continuous model; y (n, p) with white output noise [m]
    and optional white process noise of std ``process`` on every state (per sample)."""
    Ad, Bd = c2d_zoh(A, B, dt)
    n = A.shape[0]
    # start at the equilibrium of the first reference unless told otherwise
    x = np.linalg.solve(np.eye(n) - Ad, Bd @ u[0]) if x0 is None else np.asarray(x0, float)
    X = np.empty((u.shape[0], n))
    for k in range(u.shape[0]):
        X[k] = x
        x = Ad @ x + Bd @ u[k]
        if process:
            x = x + rng.normal(scale=process, size=n)
    y = X @ C.T
    if y0 is not None:
        y = y + y0
    if rng is not None and noise:
        y = y + rng.normal(scale=noise, size=y.shape)
    return y


def segments(A, B, C, rng, *, n_segments=4, seconds=40.0, noise=1e-3, name="sim", y0=None, process=0.0,
             **program):
    """Segments of step flights: list of IOData."""
    out = []
    for s in range(n_segments):
        n = int(seconds / DT)
        u = step_program(rng, n, **program)
        y = simulate(A, B, C, u, noise=noise, rng=rng, y0=y0, process=process)
        out.append(IOData(name=f"{name}:seg{s}", u=u, y=y, dt=DT, axes=("x", "y", "z")))
    return out


def rel_eig_error(found, true):
    """Largest relative error of matched eigenvalues (sorted by imaginary, then real part)."""
    f = np.sort_complex(np.asarray(found, complex))
    t = np.sort_complex(np.asarray(true, complex))
    if f.size != t.size:
        return np.inf
    from scipy.optimize import linear_sum_assignment

    cost = np.abs(f[:, None] - t[None, :]) / np.abs(t)[None, :]
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())
