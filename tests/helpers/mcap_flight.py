"""A plausible simulated flight built directly with numpy (fixtures of the MCAP tests)."""

from __future__ import annotations

import numpy as np

from sysid.sim.flight import EPOCH_NS, Flight


def make_flight(seed: int = 0, duration: float = 6.0, rate_hz: float = 120.0, n_nan: int = 5) -> Flight:
    """Steps in the reference, a second-order response, 1 mm noise, ``n_nan`` occluded frames."""
    rng = np.random.default_rng(seed)
    n = int(duration * rate_hz)
    t = np.arange(n) / rate_hz
    t_ns = EPOCH_NS + np.rint(t * 1e9).astype(np.int64) + rng.integers(-200_000, 200_000, n)
    ref_t = np.array([0.0, 1.0, 2.5, 4.0])
    steps = np.array([[0.0, 0.0, -1.2], [0.5, 0.0, -1.2], [0.5, -0.3, -1.0], [0.0, 0.0, -1.2]])
    held = steps[np.searchsorted(ref_t, t, side="right") - 1]
    truth = held * (1 - np.exp(-2.0 * (t - np.floor(t))))[:, None] + held * 0.0
    pos = truth + rng.normal(scale=1e-3, size=(n, 3))
    yaw = 0.2 * np.sin(t)
    quat = np.column_stack([0.01 * np.sin(3 * t), 0.01 * np.cos(2 * t), np.sin(yaw / 2), np.cos(yaw / 2)])
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    nan = rng.choice(np.arange(10, n - 10), size=n_nan, replace=False)
    pos[nan] = np.nan
    quat[nan] = np.nan
    return Flight(
        t_ns=t_ns,
        position=pos,
        quaternion=quat,
        ref_t_ns=EPOCH_NS + np.rint(ref_t * 1e9).astype(np.int64),
        ref_position=steps,
        truth_position=truth,
        truth_velocity=np.zeros((n, 3)),
        truth_quaternion=quat,
        truth_reference=held,
        meta={"seed": seed},
    )
