"""Trajectory setpoints: smooth position references with their velocity and acceleration.

A :class:`TrajectoryProgram` is what a Crazyflie-class ground station streams:
position, velocity and acceleration setpoints sampled from one smooth curve, so
the velocity is exactly the derivative of the position (and the acceleration
that of the velocity).  The curve is a piecewise quintic Hermite spline through
knots (position, velocity and acceleration given at each knot, hence C2), plus
an optional windowed multisine overlay.  Paper frame, z down: altitude is
negative.

Builders: :func:`smoothed_square` (minimum-jerk legs between the corners of a
square, stopping at each corner), :func:`random_waypoints` (smooth pass-through
spline over random points of a box) and :func:`multisine` (sum of sines on
disjoint frequency sets per axis, so the axes are uncorrelated).  Each starts
on the ground at the origin, climbs to ``base``, flies, returns to ``base`` and
lands, all with minimum-jerk legs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AXES = ("x", "y", "z")


def _quintic_coefficients(t, p, v, a):
    """Coefficients (m-1, 6, 3) of ``p(t0 + s) = sum_j c_j s^j`` on each knot interval."""
    T = np.diff(t)[:, None]
    p0, p1, v0, v1, a0, a1 = p[:-1], p[1:], v[:-1], v[1:], a[:-1], a[1:]
    dp = p1 - p0
    c3 = (20.0 * dp - (8.0 * v1 + 12.0 * v0) * T - (3.0 * a0 - a1) * T**2) / (2.0 * T**3)
    c4 = (-30.0 * dp + (14.0 * v1 + 16.0 * v0) * T + (3.0 * a0 - 2.0 * a1) * T**2) / (2.0 * T**4)
    c5 = (12.0 * dp - 6.0 * (v1 + v0) * T - (a0 - a1) * T**2) / (2.0 * T**5)
    return np.stack([p0, v0, 0.5 * a0, c3, c4, c5], axis=1)


def _smoothstep(x):
    """Quintic smoothstep on [0, 1] and its first two derivatives in ``x``."""
    x = np.clip(x, 0.0, 1.0)
    return (
        x**3 * (10.0 - 15.0 * x + 6.0 * x**2),
        30.0 * x**2 * (1.0 - x) ** 2,
        60.0 * x * (1.0 - x) * (1.0 - 2.0 * x),
    )


@dataclass(frozen=True)
class Multisine:
    """A windowed sum of sines added to a trajectory.

    ``s_j(t) = sum_k amplitudes[k, j] sin(2 pi frequencies[k] (t - start) + phases[k, j])``
    multiplied by a window that rises from 0 to 1 over ``ramp`` s after
    ``start`` and falls back to 0 over the last ``ramp`` s before ``stop``
    (quintic smoothstep, so the sum stays C2).

    Parameters
    ----------
    start, stop : float, window [s]
    ramp : float, length of each window ramp [s]
    frequencies : ndarray (k,), [Hz]
    amplitudes : ndarray (k, 3), [m]
    phases : ndarray (k, 3), [rad]
    """

    start: float
    stop: float
    ramp: float
    frequencies: np.ndarray
    amplitudes: np.ndarray
    phases: np.ndarray

    def sample(self, t):
        """Offset, its velocity and acceleration at times ``t`` (n,) [s]: three (n, 3) arrays."""
        t = np.asarray(t, dtype=float).reshape(-1)
        tau = t - self.start
        w = 2.0 * np.pi * np.asarray(self.frequencies, dtype=float)
        arg = tau[:, None, None] * w[None, :, None] + self.phases[None]  # (n, k, 3)
        amp = self.amplitudes[None]
        s = np.sum(amp * np.sin(arg), axis=1)
        ds = np.sum(amp * w[None, :, None] * np.cos(arg), axis=1)
        dds = -np.sum(amp * (w**2)[None, :, None] * np.sin(arg), axis=1)
        up, dup, ddup = _smoothstep(tau / self.ramp)
        down, ddown, dddown = _smoothstep((self.stop - t) / self.ramp)
        win = up * down
        dwin = dup * down / self.ramp - up * ddown / self.ramp
        ddwin = ddup * down / self.ramp**2 - 2.0 * dup * ddown / self.ramp**2 + up * dddown / self.ramp**2
        inside = ((t > self.start) & (t < self.stop))[:, None]
        win, dwin, ddwin = (np.where(inside, x[:, None], 0.0) for x in (win, dwin, ddwin))
        return win * s, dwin * s + win * ds, ddwin * s + 2.0 * dwin * ds + win * dds

    def to_dict(self) -> dict:
        return {
            "start": float(self.start),
            "stop": float(self.stop),
            "ramp": float(self.ramp),
            "frequencies": np.asarray(self.frequencies).tolist(),
            "amplitudes": np.asarray(self.amplitudes).tolist(),
            "phases": np.asarray(self.phases).tolist(),
        }


@dataclass(frozen=True)
class TrajectoryProgram:
    """A smooth reference with consistent position, velocity and acceleration.

    Parameters
    ----------
    knots : ndarray (m,), strictly increasing knot times [s], ``knots[0] == 0``
    positions : ndarray (m, 3), position at each knot [m]
    velocities : ndarray (m, 3), velocity at each knot [m/s]; the last must be 0
    accelerations : ndarray (m, 3), acceleration at each knot [m/s^2]; the last must be 0
    duration : float or None, flight length [s]; None = last knot + 5 s.  After
        the last knot the reference holds the last position.
    name : str, label recorded in the flight's metadata
    overlay : Multisine or None, added to the spline
    feedforward_gain, feedforward_lag : float, the planner that publishes the feed-forward:
        velocity ``feedforward_gain * p_dot(t - feedforward_lag)`` and acceleration likewise
        (defaults 1 and 0 s: the exact derivatives).  Real planners publish a velocity that is
        not exactly the derivative of the position they stream (a lagged or scaled planner
        output, issue 23 item 9); flights whose planners differ are what lets identification
        tell the response to the position setpoint from the response to its feed-forward.
    """

    knots: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    duration: float | None = None
    name: str = ""
    overlay: Multisine | None = None
    feedforward_gain: float = 1.0
    feedforward_lag: float = 0.0

    def __post_init__(self):
        t = np.array(self.knots, dtype=float).reshape(-1)
        arrays = [np.array(getattr(self, k), dtype=float) for k in ("positions", "velocities", "accelerations")]
        if t.size < 2 or any(a.shape != (t.size, 3) for a in arrays):
            raise ValueError(
                f"TrajectoryProgram: knots (m,) with m >= 2 and positions/velocities/accelerations "
                f"(m, 3) must match, got {np.shape(self.knots)} and {[a.shape for a in arrays]}"
            )
        if not (np.all(np.isfinite(t)) and all(np.all(np.isfinite(a)) for a in arrays)):
            raise ValueError("TrajectoryProgram: knots and knot values must be finite")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ValueError("TrajectoryProgram: knots must start at 0 s and be strictly increasing")
        if np.any(arrays[1][-1] != 0) or np.any(arrays[2][-1] != 0):
            raise ValueError("TrajectoryProgram: the last knot must be at rest (zero velocity and acceleration)")
        if self.duration is not None and not (float(self.duration) >= t[-1]):
            raise ValueError(f"TrajectoryProgram: duration {self.duration} s ends before the last knot {t[-1]} s")
        for a in [t, *arrays]:
            a.flags.writeable = False
        object.__setattr__(self, "knots", t)
        for key, a in zip(("positions", "velocities", "accelerations"), arrays):
            object.__setattr__(self, key, a)
        if self.duration is not None:
            object.__setattr__(self, "duration", float(self.duration))
        gain, lag = float(self.feedforward_gain), float(self.feedforward_lag)
        if not (math.isfinite(gain) and gain >= 0 and math.isfinite(lag) and lag >= 0):
            raise ValueError(f"TrajectoryProgram: feedforward_gain and feedforward_lag must be finite and >= 0, "
                             f"got {self.feedforward_gain!r} and {self.feedforward_lag!r} [s]")
        object.__setattr__(self, "feedforward_gain", gain)
        object.__setattr__(self, "feedforward_lag", lag)
        coef = _quintic_coefficients(t, *arrays)
        coef.flags.writeable = False
        object.__setattr__(self, "_coef", coef)

    @property
    def end(self) -> float:
        """Flight length [s]: ``duration``, or 5 s after the last knot."""
        return self.duration if self.duration is not None else float(self.knots[-1]) + 5.0

    def sample(self, t):
        """Reference at times ``t`` (n,) [s].

        Returns
        -------
        position : ndarray (n, 3) [m]
        velocity : ndarray (n, 3) [m/s], the published feed-forward: the exact derivative of
            ``position`` unless the planner lags or scales it (``feedforward_gain``, ``feedforward_lag``)
        acceleration : ndarray (n, 3) [m/s^2], the derivative of ``velocity``
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        if self.feedforward_gain == 1.0 and self.feedforward_lag == 0.0:
            return self._exact(t)
        p = self._exact(t)[0]
        _, v, a = self._exact(t - self.feedforward_lag)
        return p, self.feedforward_gain * v, self.feedforward_gain * a

    def _exact(self, t):
        """Position and its exact first and second derivatives at ``t`` (n,) [s]."""
        last = self.knots.size - 2
        idx = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, last)
        s = np.clip(t - self.knots[idx], 0.0, self.knots[idx + 1] - self.knots[idx])[:, None]
        c = self._coef[idx]  # (n, 6, 3)
        p = c[:, 0] + s * (c[:, 1] + s * (c[:, 2] + s * (c[:, 3] + s * (c[:, 4] + s * c[:, 5]))))
        v = c[:, 1] + s * (2 * c[:, 2] + s * (3 * c[:, 3] + s * (4 * c[:, 4] + s * 5 * c[:, 5])))
        a = 2 * c[:, 2] + s * (6 * c[:, 3] + s * (12 * c[:, 4] + s * 20 * c[:, 5]))
        outside = ((t < self.knots[0]) | (t > self.knots[-1]))[:, None]
        v = np.where(outside, 0.0, v)
        a = np.where(outside, 0.0, a)
        p = np.where((t >= self.knots[-1])[:, None], self.positions[-1], p)  # the end, exactly
        if self.overlay is not None:
            dp, dv, da = self.overlay.sample(t)
            p, v, a = p + dp, v + dv, a + da
        return p, v, a

    def at(self, t) -> np.ndarray:
        """Position reference at time(s) ``t`` [s]: (3,) for a scalar, (n, 3) for an array."""
        p = self.sample(t)[0]
        return p[0] if np.ndim(t) == 0 else p

    def to_dict(self) -> dict:
        """JSON-serialisable description."""
        return {
            "name": self.name,
            "kind": "trajectory",
            "knots": self.knots.tolist(),
            "positions": self.positions.tolist(),
            "velocities": self.velocities.tolist(),
            "accelerations": self.accelerations.tolist(),
            "overlay": None if self.overlay is None else self.overlay.to_dict(),
            "duration": self.end,
            "feedforward": {"gain": self.feedforward_gain, "lag_s": self.feedforward_lag},
        }


class _Path:
    """Knot list builder: minimum-jerk legs (rest to rest) and pass-through knots."""

    def __init__(self, start, hold):
        self.t = [0.0]
        self.p = [np.asarray(start, dtype=float)]
        self.v = [np.zeros(3)]
        self.a = [np.zeros(3)]
        if hold > 0:
            self.stay(hold)

    def go(self, target, duration, velocity=(0.0, 0.0, 0.0)):
        self.t.append(round(self.t[-1] + float(duration), 9))  # no drift of the sums in the metadata
        self.p.append(np.asarray(target, dtype=float))
        self.v.append(np.asarray(velocity, dtype=float))
        self.a.append(np.zeros(3))

    def stay(self, duration):
        if duration > 0:
            self.go(self.p[-1], duration)

    def build(self, name, tail=0.0, overlay=None) -> TrajectoryProgram:
        return TrajectoryProgram(
            np.array(self.t), np.array(self.p), np.array(self.v), np.array(self.a),
            duration=self.t[-1] + tail, name=name, overlay=overlay,
        )


def _check_base(base):
    base = np.asarray(base, dtype=float).reshape(-1)
    if base.shape != (3,) or not np.all(np.isfinite(base)) or not base[2] < 0:
        raise ValueError(f"base must be 3 finite numbers above the ground (z < 0, z down), got {base!r}")
    return base


def _positive(**values):
    for name, value in values.items():
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name} must be positive, got {value!r}")


def smoothed_square(
    side=1.0,
    leg_time=2.0,
    dwell=1.0,
    laps=3,
    altitudes=(0.0, -0.3, 0.3),
    base=(0.0, 0.0, -1.0),
    takeoff_time=2.5,
    takeoff_hold=3.0,
    landing_time=2.5,
    ground_hold=1.0,
) -> TrajectoryProgram:
    """Laps of a horizontal square with minimum-jerk legs between its corners.

    The drone takes off to ``base``, flies to the first corner and around the
    square of side ``side`` centred on ``base``, stopping ``dwell`` s at every
    corner; lap ``i`` is flown at altitude offset ``altitudes[i % len]`` (z
    down: negative is higher, reached by a minimum-jerk climb at the first
    corner) and in the opposite direction of the previous lap.  Each leg of
    length ``L`` lasting ``T`` s peaks at ``1.875 L / T`` m/s and
    ``5.77 L / T^2`` m/s^2 (defaults: 0.94 m/s and 1.44 m/s^2).

    Parameters
    ----------
    side : float, [m]
    leg_time, dwell : float, [s]
    laps : int
    altitudes : sequence of float, offsets of the lap altitudes from ``base`` [m]
    base : (3,) centre of the square [m]
    takeoff_time, takeoff_hold, landing_time, ground_hold : float, [s]

    Returns
    -------
    TrajectoryProgram
    """
    base = _check_base(base)
    _positive(side=side, leg_time=leg_time, laps=laps, takeoff_time=takeoff_time, landing_time=landing_time)
    if not altitudes or any(base[2] + a > -0.2 for a in altitudes):
        raise ValueError(f"altitudes {altitudes!r} bring the square within 0.2 m of the ground")
    h = 0.5 * float(side)
    corners = [(h, h), (h, -h), (-h, -h), (-h, h)]
    path = _Path(np.r_[base[:2], 0.0], ground_hold)
    path.go(base, takeoff_time)
    path.stay(takeoff_hold)
    for lap in range(int(laps)):
        z = base[2] + float(altitudes[lap % len(altitudes)])
        order = corners if lap % 2 == 0 else corners[::-1]
        order = order + order[:1]
        for n, (x, y) in enumerate(order):
            target = (base[0] + x, base[1] + y, z)
            if n == 0 and path.p[-1][2] != z:  # new altitude: reach the first corner, then climb
                path.go((target[0], target[1], path.p[-1][2]), leg_time)
                path.stay(dwell)
            path.go(target, leg_time)
            path.stay(dwell)
    path.go(base, leg_time)
    path.stay(takeoff_hold)
    path.go(np.r_[base[:2], 0.0], landing_time)
    return path.build("smoothed-square", tail=2.0)


def random_waypoints(
    rng,
    n_waypoints=14,
    box=((-1.0, 1.0), (-1.0, 1.0), (-1.5, -0.6)),
    speed=0.9,
    max_speed=1.9,
    max_acceleration=2.5,
    base=(0.0, 0.0, -1.0),
    takeoff_time=2.5,
    takeoff_hold=3.0,
    landing_time=2.5,
    ground_hold=1.0,
) -> TrajectoryProgram:
    """A smooth spline through random waypoints, passing them without stopping.

    Waypoints are uniform in ``box``; the time between two of them is their
    distance over ``speed`` (at least 0.5 s); the velocity at a waypoint is the
    central difference of its neighbours (Catmull-Rom), the acceleration there
    is zero.  The whole path is then slowed down uniformly, if needed, until
    its speed stays below ``max_speed`` and its acceleration below
    ``max_acceleration``.  It starts and ends at rest at ``base``.

    Parameters
    ----------
    rng : numpy.random.Generator or int seed
    n_waypoints : int
    box : ((xmin, xmax), (ymin, ymax), (zmin, zmax)) [m], z down
    speed, max_speed : float, [m/s]
    max_acceleration : float, [m/s^2]
    base : (3,) [m]
    takeoff_time, takeoff_hold, landing_time, ground_hold : float, [s]

    Returns
    -------
    TrajectoryProgram
    """
    rng = np.random.default_rng(rng)
    base = _check_base(base)
    box = np.asarray(box, dtype=float)
    if box.shape != (3, 2) or not np.all(box[:, 1] > box[:, 0]) or box[2, 1] > -0.2:
        raise ValueError(f"box must be 3 (low, high) ranges [m] at least 0.2 m above the ground, got {box!r}")
    _positive(speed=speed, max_speed=max_speed, max_acceleration=max_acceleration, n_waypoints=n_waypoints)
    points = np.vstack([base, rng.uniform(box[:, 0], box[:, 1], (int(n_waypoints), 3)), base])
    legs = np.maximum(np.linalg.norm(np.diff(points, axis=0), axis=1) / speed, 0.5)
    times = np.r_[0.0, np.cumsum(legs)]
    vel = np.zeros_like(points)
    vel[1:-1] = (points[2:] - points[:-2]) / (times[2:] - times[:-2])[:, None]
    # uniform time scaling: velocity / k, acceleration / k^2
    probe = TrajectoryProgram(times, points, vel, np.zeros_like(points))
    _, v, a = probe.sample(np.linspace(0.0, times[-1], 20 * int(times[-1]) + 200))
    k = max(1.0, np.linalg.norm(v, axis=1).max() / max_speed,
            math.sqrt(np.linalg.norm(a, axis=1).max() / max_acceleration))
    path = _Path(np.r_[base[:2], 0.0], ground_hold)
    path.go(base, takeoff_time)
    path.stay(takeoff_hold)
    for n in range(1, points.shape[0]):
        path.go(points[n], k * legs[n - 1], vel[n] / k)
    path.stay(takeoff_hold)
    path.go(np.r_[base[:2], 0.0], landing_time)
    return path.build("random-waypoints", tail=2.0)


def multisine(
    rng,
    excitation_time=40.0,
    period=20.0,
    max_frequency=1.0,
    amplitude=(0.5, 0.5, 0.25),
    max_speed=1.5,
    max_acceleration=2.5,
    ramp=2.0,
    base=(0.0, 0.0, -1.0),
    takeoff_time=2.5,
    takeoff_hold=3.0,
    landing_time=2.5,
    ground_hold=1.0,
) -> TrajectoryProgram:
    """A multisine about ``base`` on all three axes at once, between take-off and landing.

    The harmonics ``h / period`` up to ``max_frequency`` are dealt to the axes in
    turn (x gets h = 1, 4, 7, ..., y gets 2, 5, ..., z gets 3, 6, ...), so the
    three inputs share no frequency.  Amplitudes fall as ``1 / h`` (a flat
    velocity spectrum), phases are random; each axis is scaled so its peak
    offset is ``amplitude`` and its speed and acceleration stay below
    ``max_speed`` and ``max_acceleration``.  The excitation fades in and out
    over ``ramp`` s.

    Parameters
    ----------
    rng : numpy.random.Generator or int seed
    excitation_time : float, length of the excitation [s]
    period : float, fundamental period [s]
    max_frequency : float, [Hz]
    amplitude : 3 floats, peak offset per axis [m]
    max_speed : float, [m/s]; max_acceleration : float, [m/s^2]
    ramp : float, [s]
    base : (3,) [m]
    takeoff_time, takeoff_hold, landing_time, ground_hold : float, [s]

    Returns
    -------
    TrajectoryProgram
    """
    rng = np.random.default_rng(rng)
    base = _check_base(base)
    duration = float(excitation_time)
    _positive(excitation_time=duration, period=period, max_frequency=max_frequency, ramp=ramp,
              max_speed=max_speed, max_acceleration=max_acceleration)
    amplitude = np.asarray(amplitude, dtype=float).reshape(-1)
    if amplitude.shape != (3,) or np.any(amplitude < 0) or base[2] + amplitude[2] > -0.2:
        raise ValueError(f"amplitude must be 3 offsets >= 0 [m] that keep 0.2 m above the ground, got {amplitude!r}")
    if not 2 * ramp < duration:
        raise ValueError(f"ramp {ramp} s is too long for an excitation of {duration} s")
    n_harm = int(math.floor(max_frequency * period + 1e-9))
    if n_harm < 3:
        raise ValueError(f"max_frequency * period must allow 3 harmonics, got {max_frequency} Hz x {period} s")
    h = np.arange(1, n_harm + 1)
    freqs = h / float(period)
    amps = np.zeros((n_harm, 3))
    for axis in range(3):
        amps[(h - 1) % 3 == axis, axis] = 1.0 / h[(h - 1) % 3 == axis]
    phases = rng.uniform(0.0, 2.0 * np.pi, (n_harm, 3))
    start = ground_hold + takeoff_time + takeoff_hold
    unit = Multisine(start, start + duration, ramp, freqs, amps, phases)
    grid = np.linspace(start, start + duration, int(200 * duration) + 1)
    p, v, a = unit.sample(grid)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.nanmin(np.vstack([
            amplitude / np.abs(p).max(axis=0),
            max_speed / np.abs(v).max(axis=0),
            max_acceleration / np.abs(a).max(axis=0),
        ]), axis=0)
    overlay = Multisine(start, start + duration, ramp, freqs, amps * scale, phases)
    path = _Path(np.r_[base[:2], 0.0], ground_hold)
    path.go(base, takeoff_time)
    path.stay(takeoff_hold + duration + takeoff_hold)
    path.go(np.r_[base[:2], 0.0], landing_time)
    return path.build("multisine", tail=2.0, overlay=overlay)
