"""A Crazyflie-class profile: a 30 g quadrotor under the Crazyflie PID position controller.

Where the numbers come from (Bitcraze crazyflie-firmware, ``platform_defaults_cf2.h``,
the PID position controller ``position_controller_pid.c``; Crazyflie 2.1 data sheet):

- mass 30 g: the Crazyflie 2.1 weighs 27 g, plus mocap markers and their deck.
- Position loop: a velocity setpoint ``Kx (r - p) + r_v`` with ``Kx = 2 1/s``
  (``PID_POS_{X,Y,Z}_KP = 2``): the reference velocity is fed forward.
- Velocity loop, horizontal: an attitude setpoint ``Kv (v_sp - p_dot)`` with
  ``PID_VEL_{X,Y}_KP = 25 deg per m/s``, i.e. ``g tan`` of it, ``Kv = 25 pi / 180
  g = 4.28 1/s`` of acceleration per m/s of velocity error.
- Velocity loop, vertical: a thrust ``thrustScale Kvz (v_sp - p_dot)`` with
  ``PID_VEL_Z_KP = 25`` and ``thrustScale = 1000`` PWM per unit, about 0.6 N at
  full PWM (65535) for the four motors, i.e. ``Kvz = 25000 * 0.6 / 65535 / m
  ~ 7.5 1/s``.
- Together ``m p_ddot = -Kp (p - r) - Kd (p_dot - r_v)`` with
  ``Kp = m Kx Kv`` and ``Kd = m Kv``: the feed-forward of ``r_v`` enters
  through ``Kd``, as in the firmware.  The PID controller ignores the
  acceleration setpoint (``acceleration_feedforward = 0``).
- Attitude loop: ``PID_ROLL_KP = PID_PITCH_KP = 6`` (deg/s of rate setpoint
  per deg of error) over a much faster rate loop, a first-order lag of 1/6 s.
- Thrust limit 0.6 N, a thrust-to-weight ratio of 2.

Simplifications: the small integral terms (``PID_VEL_X_KI = 1``,
``PID_POS_Z_KI = 0.5``, ``PID_VEL_Z_KI = 15``), the 20 deg tilt limit, the
velocity-setpoint limit of the position loop, drag and motor dynamics are left
out; the trajectories stay well inside the tilt and thrust limits.

The link and the mocap: setpoints streamed at 100 Hz and applied 30 ms later
(radio and ground station; the brief of issue 11 gives 20 to 40 ms), a 100 Hz
mocap reporting position only, with 0.5 mm noise, that freezes on the last
position for 3 to 20 frames (up to 0.2 s) about ten times a minute, and loses the body
for 0.1 to 0.3 s now and then when it moves faster than 0.4 m/s (blurred markers on
a fast edge).
"""

from __future__ import annotations

import math

from sysid.sim.mocap import MocapParams
from sysid.sim.quadrotor import QuadrotorParams

MASS = 0.030
"""Crazyflie 2.1 (27 g) with mocap markers [kg]."""
POSITION_GAIN = 2.0
"""``PID_POS_{X,Y,Z}_KP`` [1/s]."""
VELOCITY_GAIN = (25.0 * math.pi / 180.0 * 9.81, 25.0 * math.pi / 180.0 * 9.81, 7.5)
"""Acceleration per velocity error of the velocity loop, x, y, z [1/s]."""
ATTITUDE_TAU = 1.0 / 6.0
"""First-order lag of the attitude loop, ``1 / PID_ROLL_KP`` [s]."""
THRUST_MAX = 0.6
"""Total thrust at full PWM [N]."""
LATENCY = 0.030
"""Transport delay of the setpoints into the onboard loop [s]."""
SETPOINT_RATE_HZ = 100.0
"""Rate at which the ground station streams the setpoints [Hz]."""
EDGE_DROPOUT_SPEED = 0.4
"""Speed above which the mocap can lose the body on a fast edge [m/s]."""
EDGE_DROPOUT_PROBABILITY = 0.004
"""Chance per fast frame that the mocap loses the body for 0.1 to 0.3 s (10 to 30 frames): a few
dropouts per fast flight, as on real Crazyflie flights (issue 23)."""


def crazyflie_plant(**overrides) -> QuadrotorParams:
    """The Crazyflie-class plant; ``overrides`` replace any :class:`QuadrotorParams` field."""
    kv = VELOCITY_GAIN
    values = dict(
        mass=MASS,
        kp=tuple(MASS * POSITION_GAIN * k for k in kv),
        kd=tuple(MASS * k for k in kv),
        attitude_tau=ATTITUDE_TAU,
        thrust_max=THRUST_MAX,
        acceleration_feedforward=0.0,
    )
    values.update(overrides)
    return QuadrotorParams(**values)


def crazyflie_mocap(**overrides) -> MocapParams:
    """The Crazyflie lab's mocap: 100 Hz, position only, freezing; ``overrides`` replace any field."""
    values = dict(
        rate_hz=100.0,
        position_noise_std=5e-4,
        orientation=False,
        freeze_probability=1.0 / 600.0,
        freeze_frames=(3, 20),
        edge_dropout_probability=EDGE_DROPOUT_PROBABILITY,
        edge_dropout_speed=EDGE_DROPOUT_SPEED,
        edge_dropout_frames=(10, 30),
    )
    values.update(overrides)
    return MocapParams(**values)
