"""The plant: a quadrotor under the seed paper's PD position law and a lagging attitude loop.

Paper frame, z pointing DOWN (gravity ``+z``); quaternions ``[x, y, z, w]``
(Hamilton, body-to-world, as in :mod:`sysid.data.frames`).

Translational dynamics (``e3 = [0, 0, 1]``)::

    m p_ddot = -T R(q) e3 + m g e3 - D p_dot + w(t)

PD law with gravity compensation, eq. (3)-(4) of the seed paper::

    F = -Kp (p - v) - Kd p_dot - m g e3,        T = ||F||

Flying trajectory setpoints (position ``v``, velocity ``v_ref``, acceleration
``a_ref``), the law feeds the reference derivatives forward, as the Crazyflie
PID position controller does (:mod:`sysid.sim.crazyflie`)::

    F = -Kp (p - v) - Kd (p_dot - v_ref) + k_a m a_ref - m g e3

Attitude command, eq. (5): the minimal (zero-yaw) rotation taking the body
thrust axis onto ``-F / ||F||``, so that ``-T R(q_C) e3 = F``.  With z down,
eq. (5)'s ``alpha = arctan(sqrt(Fx^2 + Fy^2) / F_z)`` must be read with
``-F_z`` (the printed text uses an up-pointing z); ``F_x = F_y = 0`` gives the
identity.  The inner attitude loop is a first-order tracker on SO(3): the body
rate is the rotation vector of ``q^-1 q_C`` divided by ``attitude_tau``.  With
``attitude_tau = 0`` the attitude is ideal (``q = q_C``) and, without drag,
disturbance and active thrust limits, the closed loop is exactly the linear
model of :func:`linear_pd_model` (:func:`linear_ff_model` with feed-forward,
which also linearises the attitude lag).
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
    acceleration_feedforward : float, gain on the reference acceleration of
        trajectory setpoints: the law adds ``acceleration_feedforward m r_a``
        (0 = the Crazyflie PID controller, 1 = full feed-forward as in Mellinger's)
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
    acceleration_feedforward: float = 0.0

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
        if not (self.acceleration_feedforward >= 0 and math.isfinite(self.acceleration_feedforward)):
            raise ValueError(f"acceleration_feedforward must be >= 0, got {self.acceleration_feedforward!r}")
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
            "acceleration_feedforward": float(self.acceleration_feedforward),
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


INPUT_NAMES = {
    "position": ("ref_x", "ref_y", "ref_z"),
    "velocity": ("ref_vx", "ref_vy", "ref_vz"),
    "acceleration": ("ref_ax", "ref_ay", "ref_az"),
}
"""Input channel names of :func:`linear_ff_model`, as in :data:`sysid.data.dataset.INPUT_CHANNELS`."""


@dataclass(frozen=True)
class LinearModel:
    """A continuous LTI model whose inputs arrive after a transport delay.

    ``x_dot(t) = A x(t) + B u(t - delay)``, ``y(t) = C x(t) + D u(t - delay)``.

    Attributes
    ----------
    A : ndarray (n, n); B : ndarray (n, m); C : ndarray (p, n); D : ndarray (p, m)
    delay : float, input transport delay [s]
    inputs : tuple of m names (``ref_x`` ... [m], ``ref_vx`` ... [m/s], ``ref_ax`` ... [m/s^2])
    outputs : tuple of p names (``x, y, z`` [m])
    states : tuple of n names (``p_x`` [m], ``v_x`` [m/s], ``f_x`` [N], ...)
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    delay: float
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]

    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A`` [1/s] (the delay adds none in continuous time)."""
        return np.linalg.eigvals(self.A)

    def dc_gain(self) -> np.ndarray:
        """Steady-state gain ``D - C A^-1 B``, shape (p, m)."""
        return self.D - self.C @ np.linalg.solve(self.A, self.B)

    def discretize(self, dt: float):
        """Exact discrete model for inputs held constant over each period ``dt`` [s].

        The delay becomes ``d = ceil(delay / dt)`` blocks of shifted inputs
        appended to the state (a fractional part is exact too: the input of
        each period splits at ``delay - (d - 1) dt``), so the result is a plain
        LTI model ``x[k+1] = Ad x[k] + Bd u[k]``, ``y[k] = Cd x[k] + Dd u[k]``.

        Returns
        -------
        Ad : ndarray (n + d m, n + d m); Bd : ndarray (n + d m, m);
        Cd : ndarray (p, n + d m); Dd : ndarray (p, m)
        """
        from scipy.linalg import expm

        dt = float(dt)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be positive [s], got {dt!r}")
        n, m = self.B.shape

        def zoh(T):
            """(e^{A T}, int_0^T e^{A s} ds B)."""
            M = np.zeros((n + m, n + m))
            M[:n, :n], M[:n, n:] = self.A * T, self.B * T
            E = expm(M)
            return E[:n, :n], E[:n, n:]

        Phi, Gam = zoh(dt)
        if self.delay == 0:
            return Phi, Gam, self.C.copy(), self.D.copy()
        d = int(math.ceil(self.delay / dt - 1e-9))
        frac = self.delay - (d - 1) * dt  # in (0, dt]
        E_rest, G_rest = zoh(dt - frac)
        _, G_frac = zoh(frac)
        gam_old, gam_new = E_rest @ G_frac, G_rest  # inputs u[k-d] and u[k-d+1]
        N = n + d * m
        Ad, Bd = np.zeros((N, N)), np.zeros((N, m))
        Ad[:n, :n] = Phi
        Ad[:n, n + (d - 1) * m:] = gam_old
        if d == 1:
            Bd[:n] = gam_new
        else:
            Ad[:n, n + (d - 2) * m: n + (d - 1) * m] = gam_new
        Bd[n:n + m] = np.eye(m)
        for j in range(1, d):
            Ad[n + j * m: n + (j + 1) * m, n + (j - 1) * m: n + j * m] = np.eye(m)
        Cd = np.zeros((self.C.shape[0], N))
        Cd[:, :n] = self.C
        Cd[:, n + (d - 1) * m:] += self.D
        return Ad, Bd, Cd, np.zeros_like(self.D)


def linear_ff_model(
    params: QuadrotorParams | None = None,
    delay: float = 0.0,
    inputs=("position", "velocity"),
    attitude_lag: bool = True,
) -> LinearModel:
    """Linearisation about hover of the closed loop flying trajectory setpoints.

    Per axis ``m p_ddot = F - D p_dot`` with the feed-forward law
    ``F = -Kp (p - r) - Kd (p_dot - r_v) + k_a m r_a`` (:func:`pd_force`).
    With ``attitude_lag`` and ``attitude_tau > 0`` the horizontal force lags the
    command, ``tau f_dot = F - f`` (the thrust axis tracks the attitude command
    at first order; the thrust magnitude is instantaneous, so z has no lag):
    8 states ``[p (3); p_dot (3); f_x, f_y]``, otherwise 6 ``[p; p_dot]``.
    With ``attitude_tau = 0`` (and no drag, disturbance or active thrust
    limit) the nonlinear simulator is exactly this model.

    Parameters
    ----------
    params : QuadrotorParams, default the AR Drone values
    delay : float, transport delay of the reference into the loop [s] (e.g. the
        ``latency_s`` of a simulated flight's metadata)
    inputs : names among 'position', 'velocity', 'acceleration', in that order
        of columns (``ref_x, ref_y, ref_z, ref_vx, ...``)
    attitude_lag : bool, model the attitude lag as states

    Returns
    -------
    LinearModel, outputs x, y, z [m]
    """
    params = QuadrotorParams() if params is None else params
    inputs = tuple(inputs)
    if not inputs or any(i not in INPUT_NAMES for i in inputs) or len(set(inputs)) != len(inputs):
        raise ValueError(f"inputs must be distinct names among {', '.join(INPUT_NAMES)}, got {inputs!r}")
    if not (delay >= 0 and math.isfinite(delay)):
        raise ValueError(f"delay must be >= 0 [s], got {delay!r}")
    m = params.mass
    kp, kd, dr = np.diag(params.kp), np.diag(params.kd), np.diag(params.drag)
    ka = params.acceleration_feedforward * m * np.eye(3)
    gain = {"position": kp, "velocity": kd, "acceleration": ka}  # force per unit input [N]
    G = np.hstack([gain[i] for i in inputs])  # F = -Kp p - Kd p_dot + G u
    names = [n for i in inputs for n in INPUT_NAMES[i]]
    Z, I = np.zeros((3, 3)), np.eye(3)
    lag = attitude_lag and params.attitude_tau > 0
    if not lag:
        A = np.block([[Z, I], [-kp / m, -(kd + dr) / m]])
        B = np.vstack([np.zeros_like(G), G / m])
        states = [f"{q}_{a}" for q in ("p", "v") for a in "xyz"]
    else:
        tau = params.attitude_tau
        A = np.zeros((8, 8))
        A[0:3, 3:6] = I
        A[3:6, 3:6] = -dr / m
        A[3:5, 6:8] = np.eye(2) / m  # horizontal acceleration from the lagged force
        A[5, 2], A[5, 5] = -kp[2, 2] / m, -(kd[2, 2] + dr[2, 2]) / m
        A[6:8, 0:2] = -kp[:2, :2] / tau
        A[6:8, 3:5] = -kd[:2, :2] / tau
        A[6:8, 6:8] = -np.eye(2) / tau
        B = np.zeros((8, G.shape[1]))
        B[5] = G[2] / m
        B[6:8] = G[:2] / tau
        states = [f"{q}_{a}" for q in ("p", "v") for a in "xyz"] + ["f_x", "f_y"]
    C = np.zeros((3, A.shape[0]))
    C[:, :3] = I
    return LinearModel(A, B, C, np.zeros((3, B.shape[1])), float(delay), tuple(names), ("x", "y", "z"), tuple(states))


def pd_force(params: QuadrotorParams, p, p_dot, v, v_ref=None, a_ref=None) -> np.ndarray:
    """Required force ``F`` of eq. (4) [N], shape (..., 3), from p, p_dot, v (..., 3).

    With trajectory setpoints, ``v_ref`` [m/s] and ``a_ref`` [m/s^2] (..., 3) are
    fed forward: ``F = -Kp (p - v) - Kd (p_dot - v_ref) + k_a m a_ref - m g e3``.
    """
    p, p_dot, v = (np.asarray(a, dtype=float) for a in (p, p_dot, v))
    if v_ref is not None:
        p_dot = p_dot - np.asarray(v_ref, dtype=float)
    F = -np.asarray(params.kp) * (p - v) - np.asarray(params.kd) * p_dot
    if a_ref is not None:
        F = F + params.acceleration_feedforward * params.mass * np.asarray(a_ref, dtype=float)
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


def make_stepper(params: QuadrotorParams, h: float, feedforward: bool = False):
    """A fast RK4 step of the full plant, in plain Python floats.

    Parameters
    ----------
    params : QuadrotorParams
    h : float, default step [s]
    feedforward : bool, the reference ``v`` is a trajectory setpoint of 9 floats
        (position [m], velocity [m/s], acceleration [m/s^2]) instead of 3

    Returns
    -------
    step : callable ``step(state, v, t, dt=h) -> state``; ``state`` is a list of
        10 floats ``[p (3) [m], p_dot (3) [m/s], q (4) [x, y, z, w]]``, ``v`` a
        tuple of 3 (or 9) floats, ``t`` the start time [s].  ``dt`` may be negative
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
    ff = bool(feedforward)
    ka = float(params.acceleration_feedforward) * m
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
        if ff:
            rx, ry, rz, ux, uy, uz, bx, by, bz = v
            fx = -kpx * (px - rx) - kdx * (vx - ux) + ka * bx
            fy = -kpy * (py - ry) - kdy * (vy - uy) + ka * by
            fz = -kpz * (pz - rz) - kdz * (vz - uz) + ka * bz - mg
        else:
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
        if ideal and ff:
            cx, cy, cw = qcmd(
                -kpx * (out[0] - v[0]) - kdx * (out[3] - v[3]) + ka * v[6],
                -kpy * (out[1] - v[1]) - kdy * (out[4] - v[4]) + ka * v[7],
                -kpz * (out[2] - v[2]) - kdz * (out[5] - v[5]) + ka * v[8] - mg,
            )
            out[6:10] = (cx, cy, 0.0, cw)
        elif ideal:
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
