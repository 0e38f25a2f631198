"""Generated data for the validation tests: flights of the seed paper's appendix model.

The appendix model (tests/helpers/paper.py) is sampled by zero-order hold at the
mocap rate and driven by random single-axis reference steps; the position is
measured with white noise (about 1 mm, as the paper's mocap).  The true model
is therefore known exactly, which is what the whiteness tests need.
"""

from __future__ import annotations

import hashlib

import numpy as np
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D

from sysid.data.dataset import Dataset, Segment
from sysid.identification.model import Matrices, StateSpaceModel
from sysid.identification.realization import c2d_zoh

DT = 1.0 / 120.0
BASE = np.array([0.0, 0.0, -1.2])


def reference_steps(rng, n_samples, dt=DT, hold=(3.0, 6.0), amplitude=(0.2, 0.6)):
    """Piecewise-constant single-axis steps about BASE, (n_samples, 3) [m]."""
    ref = np.tile(BASE, (n_samples, 1))
    k, axis = int(2.0 / dt), 0
    while k < n_samples:
        target = BASE.copy()
        target[axis] += rng.uniform(*amplitude) * rng.choice([-1.0, 1.0])
        ref[k:] = target
        k += int(rng.uniform(*hold) / dt)
        axis = (axis + 1) % 3
    return ref


def simulate_appendix(u, rng, noise=1e-3, dt=DT, process=0.0):
    """Measured position (n, 3) [m] of the appendix model under reference ``u``, from the initial equilibrium.

    ``process`` is the std of a white disturbance on the velocity states per sample [m/s].
    """
    Ad, Bd = c2d_zoh(PAPER_A, PAPER_B, dt)
    x = -np.linalg.solve(PAPER_A, PAPER_B @ u[0])
    y = np.empty_like(u)
    w = np.zeros((u.shape[0], 6))
    w[:, 3:] = process * rng.standard_normal((u.shape[0], 3))
    for k in range(u.shape[0]):
        y[k] = PAPER_C @ x
        x = Ad @ x + Bd @ u[k] + w[k]
    return y + noise * rng.standard_normal(y.shape)


def appendix_dataset(seed, n_segments=3, segment_s=40.0, noise=1e-3, dt=DT, name="flight", process=0.0):
    """One flight of ``n_segments`` equal segments; its id is derived from ``name`` and ``seed``."""
    rng = np.random.default_rng(seed)
    n_seg = int(segment_s / dt)
    n = n_seg * n_segments
    u = reference_steps(rng, n, dt)
    y = simulate_appendix(u, rng, noise, dt, process)
    sha = hashlib.sha256(f"{name}-{seed}".encode()).hexdigest()
    return Dataset(
        dt=dt,
        t=np.arange(n) * dt,
        position=y,
        quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        reference=u,
        velocity=np.zeros((n, 3)),
        valid=np.ones(n, bool),
        interpolated=np.zeros(n, bool),
        outlier=np.zeros(n, bool),
        segments=tuple(Segment(f"seg{i}", i * n_seg, (i + 1) * n_seg, ("x", "y", "z")) for i in range(n_segments)),
        metadata={"sha256": sha, "source": f"{name}-{seed}.mcap", "rate_hz": 1.0 / dt},
    )


def split_of(datasets):
    """The provenance split identify records with holdout='last' (last flight held out)."""
    from sysid.data.dataset import split_segments

    train, val = split_segments(datasets, "last")
    return {"training": [s.name for s in train], "validation": [s.name for s in val], "holdout": "last"}


def kalman_gain(process, noise, dt=DT):
    """Steady-state innovation-form gain K (6, 3) and innovation covariance (3, 3) for the noise of simulate_appendix."""
    from scipy.linalg import solve_discrete_are

    Ad, _ = c2d_zoh(PAPER_A, PAPER_B, dt)
    Q = np.diag([0.0] * 3 + [process**2] * 3)
    R = noise**2 * np.eye(3)
    P = solve_discrete_are(Ad.T, PAPER_C.T, Q, R)
    S = PAPER_C @ P @ PAPER_C.T + R
    return Ad @ P @ PAPER_C.T @ np.linalg.inv(S), S


def true_model(datasets, dt=DT, K=None, noise_cov=None):
    """The appendix model as an identified model would carry it (split recorded; noise model if K given)."""
    Ad, Bd = c2d_zoh(PAPER_A, PAPER_B, dt)
    return StateSpaceModel(
        K=K,
        noise_cov=noise_cov,
        dt=dt,
        discrete=Matrices(Ad, Bd, PAPER_C, PAPER_D),
        continuous=Matrices(PAPER_A, PAPER_B, PAPER_C, PAPER_D),
        structure="decoupled",
        state_basis="position-velocity (approximately)",
        decisions={"order": {"chosen": 6, "rule": "true model"}},
        provenance={"datasets": [d.id for d in datasets], "split": split_of(datasets), "parameters": {}},
    )


def wrong_order_model(datasets, dt=DT):
    """A deliberately wrong (order 3: first order per axis) model, least-squares fitted on the training segments."""
    from sysid.validation.baselines import fit_first_order

    train = [s for d in datasets[:-1] for s in d.io_segments()]
    fo = fit_first_order([(s.name, s.u, s.y) for s in train], dt)
    a = np.exp(-dt / fo.time_constant)
    return StateSpaceModel(
        dt=dt,
        discrete=Matrices(np.diag(a), np.diag((1 - a) * fo.gain), np.eye(3), np.zeros((3, 3))),
        continuous=None,
        y0=fo.offset,
        structure="decoupled",
        decisions={"order": {"chosen": 3, "rule": "deliberately wrong"}},
        provenance={"datasets": [d.id for d in datasets], "split": split_of(datasets), "parameters": {}},
    )
