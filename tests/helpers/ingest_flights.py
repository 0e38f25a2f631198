"""Synthetic step-response flights as :class:`~sysid.data.logs.types.RawLog` objects (for ingestion tests).

The plant is the paper's pre-stabilised quadrotor linearised: per axis
``m p_ddot = -Kp (p - r) - Kd p_dot`` (m = 0.47 kg, Kp = diag(0.5, 0.5, 0.8),
Kd = diag(0.5, 0.5, 0.4)), integrated exactly between events, so the truth
(position, velocity, reference at every frame) is known to machine precision.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from sysid.data import frames
from sysid.data.logs.types import PoseStream, RawLog, ReferenceStream

EPOCH_NS = 1_700_000_000_000_000_000
M, KP, KD = 0.47, np.array([0.5, 0.5, 0.8]), np.array([0.5, 0.5, 0.4])

# (time [s], reference [m]) in the paper frame: take-off, steps on every axis, landing
STEPS = (
    (0.0, (0.0, 0.0, 0.0)),
    (1.0, (0.0, 0.0, -1.2)),
    (8.0, (0.5, 0.0, -1.2)),
    (15.0, (0.5, -0.4, -1.2)),
    (22.0, (0.0, -0.4, -1.2)),
    (29.0, (0.0, -0.4, -0.8)),
    (36.0, (0.0, -0.4, 0.0)),
)


def _axis_flow(tau: np.ndarray, axis: int) -> np.ndarray:
    """Transition matrices (k, 2, 2) of ``[p - r, v]`` of one axis over durations ``tau`` (k,) [s]."""
    A = np.array([[0.0, 1.0], [-KP[axis] / M, -KD[axis] / M]])
    lam, V = np.linalg.eig(A)
    Vi = np.linalg.inv(V)
    E = np.exp(lam[None, :] * tau[:, None])  # (k, 2)
    return np.real(np.einsum("ij,kj,jl->kil", V, E, Vi))


def simulate(duration=44.0, rate=120.0, steps=STEPS, jitter_ns=300_000, seed=0):
    """Truth of a flight at jittered mocap frame times.

    Returns dict with ``t_ns`` (n,), ``position``, ``velocity``, ``reference`` (n, 3) (paper frame),
    ``ref_t_ns`` (m,), ``ref_position`` (m, 3).
    """
    rng = np.random.default_rng(seed)
    period = 1e9 / rate
    n = int(duration * rate)
    t_ns = EPOCH_NS + np.rint(np.arange(n) * period).astype(np.int64)
    t_ns = t_ns + rng.integers(-jitter_ns, jitter_ns + 1, size=n)
    t_ns[0] = EPOCH_NS
    # reference: the step program, republished every 0.1 s
    times = sorted({round(t * 10) / 10 for t in np.arange(0, duration, 0.1)} | {s[0] for s in steps})
    ref_t_ns = EPOCH_NS + np.rint(np.array(times) * 1e9).astype(np.int64)
    step_t = np.array([s[0] for s in steps])
    ref_position = np.array([steps[i][1] for i in np.searchsorted(step_t, times, side="right") - 1], dtype=float)
    # exact solution between reference changes: [p - r, v] evolves freely
    change = np.flatnonzero(np.r_[True, np.any(np.diff(ref_position, axis=0) != 0, axis=1)])
    t_change = ref_t_ns[change]
    r_change = ref_position[change]
    position = np.empty((n, 3))
    velocity = np.empty((n, 3))
    reference = np.empty((n, 3))
    state = np.zeros((3, 2))  # per axis [p, v] at the start of the current interval
    state[:, 0] = r_change[0]
    which = np.searchsorted(t_change, t_ns, side="right") - 1
    for c in range(t_change.size):
        r = r_change[c]
        t_end = t_change[c + 1] if c + 1 < t_change.size else None
        sel = np.flatnonzero(which == c)
        taus = (t_ns[sel] - t_change[c]) / 1e9
        if t_end is not None:
            taus = np.r_[taus, (t_end - t_change[c]) / 1e9]
        for a in range(3):
            phi = _axis_flow(taus, a)
            x0 = np.array([state[a, 0] - r[a], state[a, 1]])
            xs = phi @ x0
            position[sel, a] = xs[: sel.size, 0] + r[a]
            velocity[sel, a] = xs[: sel.size, 1]
            if t_end is not None:
                state[a] = [xs[-1, 0] + r[a], xs[-1, 1]]
        reference[sel] = r
    return {
        "t_ns": t_ns,
        "position": position,
        "velocity": velocity,
        "reference": reference,
        "ref_t_ns": ref_t_ns,
        "ref_position": ref_position,
    }


def make_rawlog(truth=None, *, noise=1e-3, frame="enu", seed=1, path="synthetic.mcap") -> RawLog:
    """A RawLog of a simulated flight, measured with Gaussian noise [m], in ``frame``."""
    truth = simulate() if truth is None else truth
    rng = np.random.default_rng(seed)
    p = truth["position"] + noise * rng.standard_normal(truth["position"].shape)
    n = p.shape[0]
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return RawLog(
        path=path,
        sha256="0" * 64,
        format="mcap",
        pose=PoseStream(
            truth["t_ns"].copy(),
            frames.position_from_paper(frame, p),
            frames.quaternion_from_paper(frame, q),
            "/mocap/pose",
            "geometry_msgs/msg/PoseStamped",
        ),
        reference=ReferenceStream(
            truth["ref_t_ns"].copy(),
            frames.position_from_paper(frame, truth["ref_position"]),
            "/reference",
            "geometry_msgs/msg/PointStamped",
        ),
        frame=frame,
    )


def with_pose(raw: RawLog, *, t_ns=None, position=None, quaternion=None) -> RawLog:
    """Copy of ``raw`` with some pose arrays replaced."""
    pose = raw.pose
    return replace(
        raw,
        pose=replace(
            pose,
            t_ns=pose.t_ns if t_ns is None else t_ns,
            position=pose.position if position is None else position,
            quaternion=pose.quaternion if quaternion is None else quaternion,
        ),
    )
