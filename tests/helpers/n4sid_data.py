"""Simulated identification data for the N4SID tests (generated, never downloaded).

Truth: the seed paper's appendix model (tests/helpers/paper.py), discretised by
zero-order hold at 120 Hz; output noise 1 mm; step programs around hover
like the paper's flights (no take-off): piecewise-constant references.
"""

from __future__ import annotations

import numpy as np

from sysid.data.dataset import IOData
from sysid.identification.realization import c2d_zoh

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


FF_DT = 0.01
FF_GAINS = ((6.0, 4.0), (6.0, 4.0), (9.0, 5.0))
"""Per axis (Kp, Kd) of the feed-forward loop ``p'' = Kp (r - p) + Kd (r_v - p')`` [1/s^2, 1/s]."""


def ff_axis(kp, kd):
    """Continuous (A, B, C) of one axis driven by (r, r_v): x = [p, p'], position out."""
    return (np.array([[0.0, 1.0], [-kp, -kd]]), np.array([[0.0, 0.0], [kp, kd]]), np.array([[1.0, 0.0]]))


def ff_segments(rng, *, n_segments=3, seconds=30.0, delay=0, noise=5e-4, name="ff", steps=False, lead=20):
    """Flights of a loop with velocity feed-forward and an input delay of ``delay`` samples.

    References: smoothed random waypoints r with r_v the velocity ``lead`` samples ahead (a planner
    feeding forward where it is heading; with r_v = dr/dt exactly, the columns of r and r_v would
    not be separately informative: (Kp + Kd s) r is a position-only model with a zero), or with
    ``steps`` piecewise-constant steps with r_v = 0.  Returns IOData with u = [r_x, r_y, r_z, r_vx, r_vy, r_vz], y = position.
    """
    dt = FF_DT
    out = []
    for s in range(n_segments):
        n = int(seconds / dt)
        U, Y = np.zeros((n, 6)), np.zeros((n, 3))
        for a, (kp, kd) in enumerate(FF_GAINS):
            if steps:
                r = step_program(rng, n, hold=(1.0, 3.0), amplitude=0.5, axes=(a,), dt=dt)[:, a]
                rv = np.zeros(n)
            else:
                knots = np.cumsum(rng.uniform(0.8, 2.0, size=int(seconds) + 2))
                vals = rng.uniform(-0.6, 0.6, size=knots.size)
                t = np.arange(n) * dt
                r = np.interp(t, knots - knots[0], vals)
                w = int(0.5 / dt)
                kernel = np.ones(w) / w
                r = np.convolve(np.pad(r, (w, w), mode="edge"), kernel, mode="same")[w:-w]
                rv = np.gradient(r, dt)
                rv = np.concatenate([rv[lead:], np.full(lead, rv[-1])])
            A, B, C = ff_axis(kp, kd)
            Ad, Bd = c2d_zoh(A, B, dt)
            u = np.column_stack([r, rv])
            x = np.array([r[0], 0.0])
            ys = np.empty(n)
            for k in range(n):
                ys[k] = x[0]
                x = Ad @ x + Bd @ u[max(k - delay, 0)]
            U[:, a], U[:, 3 + a] = r, rv
            Y[:, a] = ys + rng.normal(scale=noise, size=n)
        out.append(IOData(f"{name}{s}:seg0", U, Y, dt))
    return out


def ff_dataset(seg, sha: str, *, velocity: bool = True, n_segments: int = 1):
    """A Dataset of one feed-forward flight (IOData from :func:`ff_segments`), split into ``n_segments``."""
    from sysid.data.dataset import Dataset, Segment

    n = seg.u.shape[0]
    cuts = np.linspace(0, n, n_segments + 1).astype(int)
    segs = tuple(Segment(f"seg{j}", int(a), int(b), ("x", "y", "z")) for j, (a, b) in enumerate(zip(cuts, cuts[1:])))
    return Dataset(
        dt=seg.dt, t=np.arange(n) * seg.dt, position=seg.y, quaternion=np.full((n, 4), np.nan),
        reference=seg.u[:, :3], velocity=np.zeros((n, 3)), valid=np.ones(n, bool),
        interpolated=np.zeros(n, bool), outlier=np.zeros(n, bool), segments=segs,
        metadata={"sha256": sha * 64, "source": f"ff-{sha}.csv"},
        reference_velocity=seg.u[:, 3:] if velocity else None,
    )
