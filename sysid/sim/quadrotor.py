"""The plant: a quadrotor under the seed paper's PD position law and a lagging attitude loop.

Paper frame, z pointing DOWN (gravity ``+z``); quaternions ``[x, y, z, w]``
(Hamilton, body-to-world, as in :mod:`sysid.frames`).

Translational dynamics (``e3 = [0, 0, 1]``)::

    m p_ddot = -T R(q) e3 + m g e3 - D p_dot + w(t)

PD law with gravity compensation, eq. (3)-(4) of the seed paper::

    F = -Kp (p - v) - Kd p_dot - m g e3,        T = ||F||

Attitude command, eq. (5): the minimal (zero-yaw) rotation taking the body
thrust axis onto ``-F / ||F||``, so that ``-T R(q_C) e3 = F``.  With z down,
eq. (5)'s ``alpha = arctan(sqrt(Fx^2 + Fy^2) / F_z)`` must be read with
``-F_z`` (the printed text uses an up-pointing z); ``F_x = F_y = 0`` gives the
identity.  The inner attitude loop is a first-order tracker on SO(3): the body
rate is the rotation vector of ``q^-1 q_C`` divided by ``attitude_tau``.  With
``attitude_tau = 0`` the attitude is ideal (``q = q_C``) and, without drag,
disturbance and active thrust limits, the closed loop is exactly the linear
model of :func:`linear_pd_model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

Disturbance = Sequence[float] | Callable[[float], Sequence[float]]


def _triple(name: str, value) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.size != 3 or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (a diagonal), got {value!r}")
    return tuple(float(a) for a in arr)


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical and control parameters of the simulated quadrotor (AR Drone defaults).

    Parameters
    ----------
    mass : float, [kg]
    gravity : float, [m/s^2]
    kp : 3 floats, diagonal of the proportional gain Kp [N/m]
    kd : 3 floats, diagonal of the derivative gain Kd [N s/m]
    attitude_tau : float, time constant of the inner attitude loop [s]; 0 = ideal
    drag : 3 floats, diagonal linear drag D [N s/m] (force ``-D p_dot``)
    thrust_min, thrust_max : float, thrust limits [N]; ``thrust_max=None`` = unlimited
    disturbance : 3 floats [N] (constant world-frame force) or a callable
        ``f(t [s]) -> (3,)`` [N]
    """

    mass: float = 0.47
    gravity: float = 9.81
    kp: tuple[float, float, float] = (0.5, 0.5, 0.8)
    kd: tuple[float, float, float] = (0.5, 0.5, 0.4)
    attitude_tau: float = 0.1
    drag: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thrust_min: float = 0.0
    thrust_max: float | None = None
    disturbance: Disturbance = field(default=(0.0, 0.0, 0.0))

    def __post_init__(self):
        for name in ("kp", "kd", "drag"):
            object.__setattr__(self, name, _triple(name, getattr(self, name)))
        if not callable(self.disturbance):
            object.__setattr__(self, "disturbance", _triple("disturbance", self.disturbance))
        if not (self.mass > 0 and math.isfinite(self.mass)):
            raise ValueError(f"mass must be a positive finite number [kg], got {self.mass!r}")
        if not (self.gravity >= 0 and math.isfinite(self.gravity)):
            raise ValueError(f"gravity must be >= 0 [m/s^2], got {self.gravity!r}")
        if not (self.attitude_tau >= 0 and math.isfinite(self.attitude_tau)):
            raise ValueError(f"attitude_tau must be >= 0 [s], got {self.attitude_tau!r}")
        if min(self.kp) <= 0 or min(self.kd) <= 0:
            raise ValueError(f"kp and kd must be positive, got kp={self.kp}, kd={self.kd}")
        if min(self.drag) < 0:
            raise ValueError(f"drag must be >= 0, got {self.drag}")
        if not (self.thrust_min >= 0):
            raise ValueError(f"thrust_min must be >= 0 [N], got {self.thrust_min!r}")
        if self.thrust_max is not None and not (self.thrust_max > self.thrust_min):
            raise ValueError(
                f"thrust_max must exceed thrust_min={self.thrust_min} [N], got {self.thrust_max!r}"
            )

    def to_dict(self) -> dict:
        """JSON-serialisable description (a callable disturbance is named, not serialised)."""
        dist = self.disturbance
        if callable(dist):
            dist = f"callable:{getattr(dist, '__qualname__', type(dist).__name__)}"
        else:
            dist = list(dist)
        return {
            "mass": float(self.mass),
            "gravity": float(self.gravity),
            "kp": list(self.kp),
            "kd": list(self.kd),
            "attitude_tau": float(self.attitude_tau),
            "drag": list(self.drag),
            "thrust_min": float(self.thrust_min),
            "thrust_max": None if self.thrust_max is None else float(self.thrust_max),
            "disturbance": dist,
        }


def linear_pd_model(params: QuadrotorParams | None = None):
    """Continuous model of the ideal closed loop ``m p_ddot = -Kp (p - v) - Kd p_dot``.

    Parameters
    ----------
    params : QuadrotorParams, default AR Drone values (drag is included if set)

    Returns
    -------
    A : ndarray (6, 6), state ``[p; p_dot]`` [m, m/s]
    B : ndarray (6, 3), input: applied reference ``v`` [m]
    C : ndarray (3, 6), output: position [m]
    D : ndarray (3, 3), zeros
    """
    params = QuadrotorParams() if params is None else params
    m = params.mass
    kp, kd, dr = np.diag(params.kp), np.diag(params.kd), np.diag(params.drag)
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-kp / m, -(kd + dr) / m]])
    B = np.vstack([np.zeros((3, 3)), kp / m])
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    return A, B, C, np.zeros((3, 3))


def pd_force(params: QuadrotorParams, p, p_dot, v) -> np.ndarray:
    """Required force ``F`` of eq. (4) [N], shape (..., 3), from p, p_dot, v (..., 3)."""
    p, p_dot, v = (np.asarray(a, dtype=float) for a in (p, p_dot, v))
    F = -np.asarray(params.kp) * (p - v) - np.asarray(params.kd) * p_dot
    F[..., 2] -= params.mass * params.gravity
    return F


def attitude_command(F) -> np.ndarray:
    """Attitude command ``q_C`` of eq. (5) (z down), ``[x, y, z, w]``, shape (..., 4).

    ``R(q_C) e3 = -F / ||F||``; zero yaw; identity when ``F_x = F_y = 0``
    (and ``F_z < 0``).
    """
    F = np.asarray(F, dtype=float)
    s = np.hypot(F[..., 0], F[..., 1])
    half = 0.5 * np.arctan2(s, -F[..., 2])
    safe = np.where(s > 0, s, 1.0)
    k = np.where(s > 0, np.sin(half) / safe, 0.0)
    q = np.stack([F[..., 1] * k, -F[..., 0] * k, np.zeros_like(s), np.cos(half)], axis=-1)
    flipped = (s == 0) & (F[..., 2] > 0)  # pointing straight down: half turn about x
    return np.where(flipped[..., None], np.array([1.0, 0.0, 0.0, 0.0]), q)


def make_stepper(params: QuadrotorParams, h: float):
    """A fast RK4 step of the full plant, in plain Python floats.

    Parameters
    ----------
    params : QuadrotorParams
    h : float, default step [s]

    Returns
    -------
    step : callable ``step(state, v, t, dt=h) -> state``; ``state`` is a list of
        10 floats ``[p (3) [m], p_dot (3) [m/s], q (4) [x, y, z, w]]``, ``v`` a
        tuple of 3 floats [m], ``t`` the start time [s].  ``dt`` may be negative
        (used to sample between grid points).  Ground contact (``z <= 0``) is
        enforced after the step.
    """
    m, g = float(params.mass), float(params.gravity)
    kpx, kpy, kpz = params.kp
    kdx, kdy, kdz = params.kd
    drx, dry, drz = params.drag
    tmin = float(params.thrust_min)
    tmax = math.inf if params.thrust_max is None else float(params.thrust_max)
    tau = float(params.attitude_tau)
    ideal = tau == 0.0
    inv_tau = 0.0 if ideal else 1.0 / tau
    mg = m * g
    dist = params.disturbance
    const_dist = not callable(dist)
    if const_dist:
        wx, wy, wz = dist
    sqrt, atan2, sin, cos = math.sqrt, math.atan2, math.sin, math.cos

    def qcmd(fx, fy, fz):
        """Attitude command of eq. (5), z down: (x, y, w); its z component is 0."""
        sxy = sqrt(fx * fx + fy * fy)
        half = 0.5 * atan2(sxy, -fz)
        if sxy > 0.0:
            k = sin(half) / sxy
            return fy * k, -fx * k, cos(half)
        if fz > 0.0:
            return 1.0, 0.0, 0.0
        return 0.0, 0.0, 1.0

    def deriv(s, v, t):
        px, py, pz, vx, vy, vz, qx, qy, qz, qw = s
        rx, ry, rz = v
        fx = -kpx * (px - rx) - kdx * vx
        fy = -kpy * (py - ry) - kdy * vy
        fz = -kpz * (pz - rz) - kdz * vz - mg
        T = sqrt(fx * fx + fy * fy + fz * fz)
        if T < tmin:
            T = tmin
        elif T > tmax:
            T = tmax
        cx, cy, cw = qcmd(fx, fy, fz)
        if ideal:
            qx, qy, qz, qw = cx, cy, 0.0, cw
            dqx = dqy = dqz = dqw = 0.0
        else:
            # error e = conj(q) * q_C  (q_C has zero z component)
            ex = qw * cx - qz * cy - qx * cw
            ey = qw * cy + qz * cx - qy * cw
            ez = -qx * cy + qy * cx - qz * cw
            ew = qw * cw + qx * cx + qy * cy
            if ew < 0.0:
                ex, ey, ez, ew = -ex, -ey, -ez, -ew
            n = sqrt(ex * ex + ey * ey + ez * ez)
            gain = (2.0 * atan2(n, ew) / n if n > 1e-12 else 2.0) * inv_tau
            wbx, wby, wbz = ex * gain, ey * gain, ez * gain
            # q_dot = 0.5 q * (w_body, 0)
            dqx = 0.5 * (qw * wbx + qy * wbz - qz * wby)
            dqy = 0.5 * (qw * wby + qz * wbx - qx * wbz)
            dqz = 0.5 * (qw * wbz + qx * wby - qy * wbx)
            dqw = -0.5 * (qx * wbx + qy * wby + qz * wbz)
        # body thrust axis in the world: R(q) e3
        nx = 2.0 * (qx * qz + qy * qw)
        ny = 2.0 * (qy * qz - qx * qw)
        nz = 1.0 - 2.0 * (qx * qx + qy * qy)
        if const_dist:
            dx, dy, dz = wx, wy, wz
        else:
            dx, dy, dz = (float(a) for a in dist(t))
        ax = (-T * nx - drx * vx + dx) / m
        ay = (-T * ny - dry * vy + dy) / m
        az = (-T * nz - drz * vz + dz) / m + g
        if pz >= 0.0 and vz >= 0.0 and az > 0.0:  # resting on the ground
            az = 0.0
        return (vx, vy, vz, ax, ay, az, dqx, dqy, dqz, dqw)

    def step(s, v, t, dt=h):
        hh = 0.5 * dt
        s0, s1, s2, s3, s4, s5, s6, s7, s8, s9 = s
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = deriv(s, v, t)
        b0, b1, b2, b3, b4, b5, b6, b7, b8, b9 = deriv(
            (s0 + hh * a0, s1 + hh * a1, s2 + hh * a2, s3 + hh * a3, s4 + hh * a4,
             s5 + hh * a5, s6 + hh * a6, s7 + hh * a7, s8 + hh * a8, s9 + hh * a9), v, t + hh)
        c0, c1, c2, c3, c4, c5, c6, c7, c8, c9 = deriv(
            (s0 + hh * b0, s1 + hh * b1, s2 + hh * b2, s3 + hh * b3, s4 + hh * b4,
             s5 + hh * b5, s6 + hh * b6, s7 + hh * b7, s8 + hh * b8, s9 + hh * b9), v, t + hh)
        d0, d1, d2, d3, d4, d5, d6, d7, d8, d9 = deriv(
            (s0 + dt * c0, s1 + dt * c1, s2 + dt * c2, s3 + dt * c3, s4 + dt * c4,
             s5 + dt * c5, s6 + dt * c6, s7 + dt * c7, s8 + dt * c8, s9 + dt * c9), v, t + dt)
        c = dt / 6.0
        out = [
            s0 + c * (a0 + 2.0 * (b0 + c0) + d0), s1 + c * (a1 + 2.0 * (b1 + c1) + d1),
            s2 + c * (a2 + 2.0 * (b2 + c2) + d2), s3 + c * (a3 + 2.0 * (b3 + c3) + d3),
            s4 + c * (a4 + 2.0 * (b4 + c4) + d4), s5 + c * (a5 + 2.0 * (b5 + c5) + d5),
            s6 + c * (a6 + 2.0 * (b6 + c6) + d6), s7 + c * (a7 + 2.0 * (b7 + c7) + d7),
            s8 + c * (a8 + 2.0 * (b8 + c8) + d8), s9 + c * (a9 + 2.0 * (b9 + c9) + d9),
        ]
        if out[2] > 0.0:
            out[2] = 0.0
            if out[5] > 0.0:
                out[5] = 0.0
        if ideal:
            cx, cy, cw = qcmd(
                -kpx * (out[0] - v[0]) - kdx * out[3],
                -kpy * (out[1] - v[1]) - kdy * out[4],
                -kpz * (out[2] - v[2]) - kdz * out[5] - mg,
            )
            out[6:10] = (cx, cy, 0.0, cw)
        else:
            n = sqrt(out[6] ** 2 + out[7] ** 2 + out[8] ** 2 + out[9] ** 2)
            out[6] /= n
            out[7] /= n
            out[8] /= n
            out[9] /= n
        return out

    return step
