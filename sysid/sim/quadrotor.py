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

import functools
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


_DERIV = """\
    fx = nkpx * ({px} - rx) - kdx * {vx_ref}{ffx}
    fy = nkpy * ({py} - ry) - kdy * {vy_ref}{ffy}
    fz = nkpz * ({pz} - rz) - kdz * {vz_ref}{ffz} - mg
    sq = fx * fx + fy * fy
    T = sqrt(sq + fz * fz)
{clamp}\
{qcmd}\
{attitude}\
{dist}\
    nT = -T
    {ax} = (nT * nx{drag_x} + dx) / m
    {ay} = (nT * ny{drag_y} + dy) / m
    {az} = (nT * nz{drag_z} + dz) / m + g
    if {pz} >= 0.0 and {vz} >= 0.0 and {az} > 0.0:
        {az} = 0.0
"""
"""One derivative evaluation of the plant (eq. (3)-(5), the attitude loop, the ground), on the
stage's state names; the same float operations, in the same order, as a call of the plain
derivative (``-kpx * e`` is ``(-kpx) * e``, ``-T * nx`` is ``(-T) * nx``, and ``T``'s first
partial sum is ``sxy``'s argument)."""

_QCMD = """\
    sxy = sqrt({sq})
    half = 0.5 * atan2(sxy, -{fz})
    if sxy > 0.0:
        k = sin(half) / sxy
        cx = {fy} * k
        cy = -{fx} * k
        cw = cos(half)
    elif {fz} > 0.0:
        cx, cy, cw = 1.0, 0.0, 0.0
    else:
        cx, cy, cw = 0.0, 0.0, 1.0
"""
"""Attitude command of eq. (5), z down: ``(cx, cy, 0, cw)``."""

_LAG = """\
    ex = {qw} * cx - {qz} * cy - {qx} * cw
    ey = {qw} * cy + {qz} * cx - {qy} * cw
    ez = -{qx} * cy + {qy} * cx - {qz} * cw
    ew = {qw} * cw + {qx} * cx + {qy} * cy
    if ew < 0.0:
        ex, ey, ez, ew = -ex, -ey, -ez, -ew
    n = sqrt(ex * ex + ey * ey + ez * ez)
    gain = (2.0 * atan2(n, ew) / n if n > 1e-12 else 2.0) * inv_tau
    wbx, wby, wbz = ex * gain, ey * gain, ez * gain
    {dqx} = 0.5 * ({qw} * wbx + {qy} * wbz - {qz} * wby)
    {dqy} = 0.5 * ({qw} * wby + {qz} * wbx - {qx} * wbz)
    {dqz} = 0.5 * ({qw} * wbz + {qx} * wby - {qy} * wbx)
    {dqw} = -0.5 * ({qx} * wbx + {qy} * wby + {qz} * wbz)
    nx = 2.0 * ({qx} * {qz} + {qy} * {qw})
    ny = 2.0 * ({qy} * {qz} - {qx} * {qw})
    nz = 1.0 - 2.0 * ({qx} * {qx} + {qy} * {qy})
"""
"""The first-order attitude tracker on SO(3): error ``conj(q) q_C``, body rate, ``q_dot``; the
body thrust axis ``R(q) e3`` in the world."""

_IDEAL = """\
    nx = 2.0 * (cx * 0.0 + cy * cw)
    ny = 2.0 * (cy * 0.0 - cx * cw)
    nz = 1.0 - 2.0 * (cx * cx + cy * cy)
"""
"""The ideal attitude ``q = q_C``: the body thrust axis of the command."""


@functools.lru_cache(maxsize=None)
def _stepper_code(ideal: bool, ff: bool, const_dist: bool, drag_free: tuple, clamp: bool):
    """The compiled :func:`_stepper_source` of a case (compiling costs as much as 500 steps)."""
    source = _stepper_source(ideal, ff, const_dist, drag_free, clamp)
    return compile(source, f"<sysid.sim.quadrotor step ideal={ideal} feedforward={ff}>", "exec")


def _stepper_source(ideal: bool, ff: bool, const_dist: bool, drag_free: tuple, clamp: bool) -> str:
    """Source of the RK4 step with its four derivative evaluations written out (see :func:`make_stepper`)."""
    S = [f"s{j}" for j in range(10)]
    stage_state = {"a": S, "b": [f"y{j}" for j in range(10)], "c": [f"z{j}" for j in range(10)],
                   "d": [f"w{j}" for j in range(10)]}
    stage_time = {"a": "t", "b": "th", "c": "th", "d": "td"}
    lines = ["def step(s, v, t, dt=h):", "    hh = 0.5 * dt", "    " + ", ".join(S) + " = s"]
    if ff:
        lines += ["    rx, ry, rz, ux, uy, uz, bx, by, bz = v",
                  "    kabx, kaby, kabz = ka * bx, ka * by, ka * bz"]
    else:
        lines += ["    rx, ry, rz = v"]
    if not const_dist:
        lines += ["    th, td = t + hh, t + dt"]
    previous = None
    for stage in "abcd":
        x = stage_state[stage]
        if previous is not None:
            scale = "dt" if stage == "d" else "hh"
            rates = stage_state[previous][3:6] + [f"{previous}{j}" for j in range(3, 10)]
            for j in range(6 if ideal else 10):
                lines.append(f"    {x[j]} = s{j} + {scale} * {rates[j]}")
        names = dict(px=x[0], py=x[1], pz=x[2], vx=x[3], vy=x[4], vz=x[5], qx=x[6], qy=x[7], qz=x[8], qw=x[9],
                     ax=f"{stage}3", ay=f"{stage}4", az=f"{stage}5",
                     dqx=f"{stage}6", dqy=f"{stage}7", dqz=f"{stage}8", dqw=f"{stage}9")
        for axis, j in (("x", 3), ("y", 4), ("z", 5)):
            names[f"v{axis}_ref"] = f"({x[j]} - u{axis})" if ff else x[j]
            names[f"ff{axis}"] = f" + kab{axis}" if ff else ""
            names[f"drag_{axis}"] = "" if drag_free["xyz".index(axis)] else f" - dr{axis} * {x[j]}"
        names["clamp"] = ("    if T < tmin:\n        T = tmin\n    elif T > tmax:\n        T = tmax\n"
                          if clamp else "")
        names["qcmd"] = _QCMD.format(sq="sq", fx="fx", fy="fy", fz="fz")
        names["attitude"] = _IDEAL if ideal else _LAG.format(**names)
        names["dist"] = "" if const_dist else f"    dx, dy, dz = map(float, dist({stage_time[stage]}))\n"
        lines += _DERIV.format(**names).splitlines()
        previous = stage
    lines.append("    sixth = dt / 6.0")
    rates = {p: stage_state[p][3:6] + [f"{p}{j}" for j in range(3, 10)] for p in "bcd"}
    for j in range(6 if ideal else 10):
        a = f"s{j + 3}" if j < 3 else f"a{j}"
        lines.append(f"    o{j} = s{j} + sixth * ({a} + 2.0 * ({rates['b'][j]} + {rates['c'][j]}) + {rates['d'][j]})")
    lines += ["    if o2 > 0.0:", "        o2 = 0.0", "        if o5 > 0.0:", "            o5 = 0.0"]
    if ideal:
        vref = ("(o3 - ux)", "(o4 - uy)", "(o5 - uz)") if ff else ("o3", "o4", "o5")
        extra = (" + kabx", " + kaby", " + kabz") if ff else ("", "", "")
        lines += [f"    gx = nkpx * (o0 - rx) - kdx * {vref[0]}{extra[0]}",
                  f"    gy = nkpy * (o1 - ry) - kdy * {vref[1]}{extra[1]}",
                  f"    gz = nkpz * (o2 - rz) - kdz * {vref[2]}{extra[2]} - mg"]
        lines += _QCMD.format(sq="gx * gx + gy * gy", fx="gx", fy="gy", fz="gz").splitlines()
        lines.append("    return [o0, o1, o2, o3, o4, o5, cx, cy, 0.0, cw]")
    else:
        lines += ["    n = sqrt(o6 ** 2 + o7 ** 2 + o8 ** 2 + o9 ** 2)",
                  "    return [o0, o1, o2, o3, o4, o5, o6 / n, o7 / n, o8 / n, o9 / n]"]
    return "\n".join(lines) + "\n"


def make_stepper(params: QuadrotorParams, h: float, feedforward: bool = False):
    """A fast RK4 step of the full plant, in plain Python floats.

    The step is written out for the plant's case (ideal or lagging attitude, trajectory
    setpoints or not, a constant or a callable disturbance, no drag on an axis, active thrust
    limits): four derivative evaluations in line, without a call, a tuple or a branch on the
    case per evaluation (:data:`_DERIV`).  Every case performs the float operations of the
    plain RK4 of eq. (3)-(5) in the same order, so the flights are the same to the last bit.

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
    kpx, kpy, kpz = params.kp
    drag = params.drag
    dist = params.disturbance
    const_dist = not callable(dist)
    tmin = float(params.thrust_min)
    tmax = math.inf if params.thrust_max is None else float(params.thrust_max)
    tau = float(params.attitude_tau)
    ideal = tau == 0.0
    # no drag on an axis: ``a - 0.0 * v + d`` is ``a + d`` to the bit for a finite velocity unless d is -0.0
    drag_free = tuple(const_dist and drag[j] == 0.0 and math.copysign(1.0, dist[j]) > 0 for j in range(3))
    namespace = {
        "h": h, "m": float(params.mass), "g": float(params.gravity), "mg": float(params.mass) * float(params.gravity),
        "nkpx": -kpx, "nkpy": -kpy, "nkpz": -kpz, "tmin": tmin, "tmax": tmax,
        "inv_tau": 0.0 if ideal else 1.0 / tau, "ka": float(params.acceleration_feedforward) * float(params.mass),
        "dist": dist, "sqrt": math.sqrt, "atan2": math.atan2, "sin": math.sin, "cos": math.cos,
        **dict(zip(("kdx", "kdy", "kdz"), params.kd)), **dict(zip(("drx", "dry", "drz"), drag)),
    }
    if const_dist:
        namespace.update(zip(("dx", "dy", "dz"), dist))
    exec(_stepper_code(ideal, bool(feedforward), const_dist, drag_free, tmin > 0.0 or tmax < math.inf), namespace)
    return namespace["step"]
