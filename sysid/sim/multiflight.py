"""Several short Crazyflie-class setpoint flights, each in its own place of the room.

What a user's public Crazyflie logs look like (issue 23): flights of about 20 s at
100 Hz, each streaming a position setpoint with a velocity feed-forward, each
flown somewhere else in the room at its own hover altitude, each starting while
the drone is still moving from what came before.  The feed-forward is a planner's
velocity: the derivative of the position setpoint smoothed and lagged, not its
exact derivative (with the exact derivative the two inputs are not separately
identifiable).

The closed loop is the linearised Crazyflie PID position controller with the
attitude lag and the setpoint latency (:func:`sysid.sim.quadrotor.linear_ff_model`
on :func:`sysid.sim.crazyflie.crazyflie_plant`), sampled exactly at the mocap
rate; the mocap adds white position noise, and an optional slowly varying
disturbance force (draft, ground effect) acts on the drone.  Paper frame, z down;
arrays ``(n_samples, n_channels)``; inputs ``[ref_x, ref_y, ref_z, ref_vx,
ref_vy, ref_vz]`` [m, m/s], outputs positions [m].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from sysid.data.dataset import IOData
from sysid.sim.crazyflie import LATENCY, crazyflie_plant
from sysid.sim.quadrotor import LinearModel, linear_ff_model

DT = 0.01
"""Mocap and setpoint period [s] (100 Hz)."""


@dataclass(frozen=True)
class MultiFlight:
    """Flights of one vehicle and the true closed loop that flew them.

    Attributes
    ----------
    flights : tuple of IOData, one per flight (``u`` (n, 6), ``y`` (n, 3))
    truth : LinearModel, the closed loop (latency included as ``delay``)
    centers : ndarray (n_flights, 3), where each flight was flown [m]
    """

    flights: tuple
    truth: LinearModel

    centers: np.ndarray

    def dc_gain(self) -> np.ndarray:
        """True steady-state gain (3, 6) from ``[ref_x..z, ref_vx..vz]`` to position."""
        return self.truth.dc_gain()


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Moving average over ``width`` samples along axis 0, edges held."""
    if width <= 1:
        return x
    k = np.ones(width) / width
    pad = np.pad(x, ((width, width), (0, 0)), mode="edge")
    return np.column_stack([np.convolve(pad[:, j], k, mode="same") for j in range(x.shape[1])])[width:-width]


def _lowpass(x: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """First-order low-pass of time constant ``tau`` [s], starting at ``x[0]``."""
    a = np.exp(-dt / tau)
    out = np.empty_like(x)
    acc = x[0].copy()
    for k in range(x.shape[0]):
        acc = a * acc + (1.0 - a) * x[k]
        out[k] = acc
    return out


def setpoints(rng, n: int, center, *, dt: float = DT, amplitude=(0.4, 0.4, 0.25), leg=(0.6, 1.8),
              smoothing: float = 0.4, ff_tau: float = 0.15, ff_lag: float = 0.05, ff_gain: float = 0.9):
    """A planner's setpoints around ``center``: position (n, 3) and velocity feed-forward (n, 3).

    Position: random waypoints within ``center +- amplitude`` [m], reached in legs of
    ``leg`` seconds (linear, then smoothed over ``smoothing`` s).  Velocity: the
    derivative of the position, scaled by ``ff_gain``, low-passed with time constant
    ``ff_tau`` [s] and delayed by ``ff_lag`` [s].
    """
    center = np.asarray(center, float)
    t = np.arange(n) * dt
    r = np.empty((n, 3))
    for a in range(3):
        knots = np.concatenate([[0.0], np.cumsum(rng.uniform(*leg, size=int(n * dt / leg[0]) + 2))])
        vals = center[a] + rng.uniform(-amplitude[a], amplitude[a], size=knots.size)
        r[:, a] = np.interp(t, knots, vals)
    r = _smooth(r, int(round(smoothing / dt)))
    v = ff_gain * np.gradient(r, dt, axis=0)
    v = _lowpass(v, ff_tau, dt)
    lag = int(round(ff_lag / dt))
    if lag:
        v = np.vstack([np.repeat(v[:1], lag, axis=0), v[:-lag]])
    return r, v


_PER_FLIGHT = ("smoothing", "ff_tau", "ff_lag", "ff_gain")
"""Setpoint options that may be given as a ``(low, high)`` range, drawn per flight."""


def multiflight(rng, *, n_flights: int = 6, seconds: float = 20.0, room=(1.5, 1.5), altitude=(0.6, 1.6),
                noise: float = 5e-4, start_offset: float = 0.15, start_speed: float = 0.3,
                disturbance: float = 0.0, trim: float = 0.0, latency: float = LATENCY, dt: float = DT, **setpoint_options) -> MultiFlight:
    """Simulate ``n_flights`` flights of ``seconds`` each (see the module docstring).

    Parameters
    ----------
    rng : numpy.random.Generator or int seed
    room : (float, float), flights are centred uniformly within ``+- room`` in x and y [m]
    altitude : (float, float), hover altitude range above the ground [m] (z = -altitude)
    noise : float, mocap position noise std [m]
    start_offset, start_speed : float, std of the position error to the first setpoint [m]
        and of the velocity [m/s] the drone has when a flight's record starts
    disturbance : float, std of a slowly varying horizontal/vertical force per unit mass
        [m/s^2] (a random walk low-passed at 2 s); 0 = none
    trim : float, std of a constant position offset per flight and axis [m] (hover trim,
        markers moved between flights); 0 = none
    latency : float, setpoint transport delay [s]
    **setpoint_options : passed to :func:`setpoints`

    Returns
    -------
    MultiFlight
    """
    rng = np.random.default_rng(rng)
    plant = crazyflie_plant()
    truth = linear_ff_model(plant, delay=latency, inputs=("position", "velocity"))
    Ad, Bd, Cd, _ = truth.discretize(dt)
    n_plant = truth.A.shape[0]
    # the disturbance: an acceleration on the velocity states, held over each period
    M = np.zeros((n_plant + 3, n_plant + 3))
    M[:n_plant, :n_plant] = truth.A
    M[3:6, n_plant:] = np.eye(3)
    dist_in = np.zeros((Ad.shape[0], 3))
    dist_in[:n_plant] = expm(M * dt)[:n_plant, n_plant:]
    n = int(round(seconds / dt))
    flights, centers = [], []
    for f in range(n_flights):
        center = np.array([rng.uniform(-room[0], room[0]), rng.uniform(-room[1], room[1]),
                           -rng.uniform(*altitude)])
        opts = {k: (rng.uniform(*val) if k in _PER_FLIGHT and np.ndim(val) == 1 else val)
                for k, val in setpoint_options.items()}
        r, v = setpoints(rng, n, center, dt=dt, **opts)
        u = np.hstack([r, v])
        x = np.zeros(Ad.shape[0])
        x[:3] = r[0] + rng.normal(scale=start_offset, size=3)
        x[3:6] = rng.normal(scale=start_speed, size=3)
        if n_plant > 6:  # the lagged horizontal force: what the loop was commanding
            kp, kd = np.array(plant.kp[:2]), np.array(plant.kd[:2])
            x[6:8] = -kp * (x[:2] - r[0, :2]) - kd * (x[3:5] - v[0, :2])
        x[n_plant:] = np.tile(u[0], (Ad.shape[0] - n_plant) // u.shape[1])  # setpoints in flight
        w = np.zeros(3)
        if disturbance:
            a = np.exp(-dt / 2.0)
            steps = rng.normal(scale=disturbance * np.sqrt(1 - a * a), size=(n, 3))
        y = np.empty((n, 3))
        for k in range(n):
            y[k] = Cd @ x
            x = Ad @ x + Bd @ u[k]
            if disturbance:
                w = a * w + steps[k]
                x = x + dist_in @ w
        y = y + rng.normal(scale=noise, size=y.shape) + rng.normal(scale=trim, size=3)
        flights.append(IOData(name=f"flight{f}:seg0", u=u, y=y, dt=dt, axes=("x", "y", "z")))
        centers.append(center)
    return MultiFlight(flights=tuple(flights), truth=truth, centers=np.array(centers))


def joined(flights, name: str = "joined:seg0") -> IOData:
    """The flights concatenated into one record (what a user gets by gluing the logs)."""
    flights = list(flights)
    return IOData(name=name, u=np.vstack([f.u for f in flights]), y=np.vstack([f.y for f in flights]),
                  dt=flights[0].dt, axes=flights[0].axes)
