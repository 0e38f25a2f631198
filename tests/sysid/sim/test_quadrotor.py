"""The plant: eq. (3)-(5) of the seed paper, its ideal-attitude linear limit, and its nonlinearity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.spatial.transform import Rotation

from sysid.sim import (
    EPOCH_NS,
    MocapParams,
    QuadrotorParams,
    ReferenceProgram,
    attitude_command,
    linear_pd_model,
    pd_force,
    simulate,
)

HOVER = np.array([0.0, 0.0, -1.2])
TARGET = np.array([0.6, -0.4, -1.7])
T_STEP = 1.0
QUIET = MocapParams(position_noise_std=0.0, attitude_noise_std=0.0, timestamp_jitter_std_ns=0.0)


def _step_from_hover(plant, duration=8.0):
    program = ReferenceProgram([0.0, T_STEP], [HOVER, TARGET], duration=duration)
    return simulate(program, plant=plant, mocap=QUIET, x0=np.r_[HOVER, 0.0, 0.0, 0.0])


def _linear_step(plant, t):
    """Exact response of linear_pd_model to the step, by the matrix exponential."""
    A, B, C, _ = linear_pd_model(plant)
    x0 = np.r_[HOVER, np.zeros(3)]
    x_bar = -np.linalg.solve(A, B @ TARGET)
    out = np.empty((t.size, 6))
    for k, tk in enumerate(t):
        out[k] = x0 if tk < T_STEP else x_bar + expm(A * (tk - T_STEP)) @ (x0 - x_bar)
    return out


def _times(flight):
    return (flight.t_ns - EPOCH_NS) / 1e9


def test_ideal_attitude_loop_is_the_linear_pd_model():
    plant = QuadrotorParams(attitude_tau=0.0)
    flight = _step_from_hover(plant)
    x = _linear_step(plant, _times(flight))
    assert np.max(np.abs(flight.truth_position - x[:, :3])) < 1e-6
    assert np.max(np.abs(flight.truth_velocity - x[:, 3:])) < 1e-6
    # the step was not trivial: the drone really moved by the whole step
    assert np.max(np.abs(flight.truth_position - HOVER)) > 0.5


def test_ideal_attitude_with_drag_is_the_linear_model_with_drag():
    plant = QuadrotorParams(attitude_tau=0.0, drag=(0.1, 0.2, 0.05))
    flight = _step_from_hover(plant)
    x = _linear_step(plant, _times(flight))
    assert np.max(np.abs(flight.truth_position - x[:, :3])) < 1e-6


def test_default_attitude_lag_departs_from_the_linear_model():
    plant = QuadrotorParams()
    assert plant.attitude_tau == pytest.approx(0.1)
    flight = _step_from_hover(plant)
    x = _linear_step(plant, _times(flight))
    deviation = np.max(np.abs(flight.truth_position - x[:, :3]))
    assert deviation > 1e-3
    # ... but it is a perturbation of the same loop, not a different system
    assert deviation < 0.1


def test_lag_keeps_unit_dc_gain():
    flight = _step_from_hover(QuadrotorParams(attitude_tau=0.1), duration=30.0)  # settled to 1.5e-6 m by then
    assert np.allclose(flight.truth_position[-1], TARGET, atol=1e-5)
    assert np.allclose(flight.truth_velocity[-1], 0.0, atol=1e-5)


def test_attitude_command_points_thrust_along_the_required_force(rng):
    F = rng.normal(size=(200, 3)) * [1.0, 1.0, 3.0]
    F[:, 2] -= 4.6  # mostly upward, some beyond the horizontal
    q = attitude_command(F)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.allclose(q[:, 2], 0.0)  # zero yaw: eq. (5) has no z component
    e3 = Rotation.from_quat(q).apply([0.0, 0.0, 1.0])
    assert np.allclose(e3, -F / np.linalg.norm(F, axis=1, keepdims=True), atol=1e-12)


def test_attitude_command_is_identity_for_a_vertical_force():
    q = attitude_command(np.array([0.0, 0.0, -4.6]))
    assert np.array_equal(q, [0.0, 0.0, 0.0, 1.0])


def test_pd_force_compensates_gravity_at_rest_on_target():
    plant = QuadrotorParams()
    F = pd_force(plant, HOVER, np.zeros(3), HOVER)
    assert np.allclose(F, [0.0, 0.0, -plant.mass * plant.gravity])


def test_linear_pd_model_is_stable_with_unit_dc_gain():
    A, B, C, D = linear_pd_model()
    assert np.all(np.linalg.eigvals(A).real < 0)
    assert np.allclose(-C @ np.linalg.solve(A, B) + D, np.eye(3))


def test_constant_disturbance_offsets_the_hover_by_the_spring():
    w = np.array([0.05, -0.04, 0.03])
    plant = QuadrotorParams(disturbance=tuple(w))
    program = ReferenceProgram([0.0], [HOVER], duration=25.0)  # settled to 6e-7 m by then
    flight = simulate(program, plant=plant, mocap=QUIET, x0=np.r_[HOVER, 0.0, 0.0, 0.0])
    assert np.allclose(flight.truth_position[-1] - HOVER, w / np.array(plant.kp), atol=1e-5)


def test_callable_disturbance_equals_the_constant_one():
    w = (0.05, -0.04, 0.03)
    program = ReferenceProgram([0.0, 1.0], [HOVER, TARGET], duration=3.0)
    kw = dict(mocap=QUIET, x0=np.r_[HOVER, 0.0, 0.0, 0.0])
    a = simulate(program, plant=QuadrotorParams(disturbance=w), **kw)
    b = simulate(program, plant=QuadrotorParams(disturbance=lambda t: w), **kw)
    assert np.array_equal(a.truth_position, b.truth_position)
    assert b.meta["plant"]["disturbance"].startswith("callable:")


def test_thrust_below_weight_cannot_take_off():
    plant = QuadrotorParams(thrust_max=0.9 * 0.47 * 9.81)
    flight = simulate(ReferenceProgram([0.0], [HOVER], duration=3.0), plant=plant, mocap=QUIET)
    assert np.all(flight.truth_position[:, 2] == 0.0)
    assert np.all(flight.truth_velocity[:, 2] == 0.0)


def test_ground_is_never_penetrated_on_landing():
    program = ReferenceProgram([0.0, 6.0], [HOVER, (0.0, 0.0, 0.0)], duration=14.0)
    flight = simulate(program, mocap=QUIET)
    z = flight.truth_position[:, 2]
    assert np.all(z <= 0.0)
    assert z.min() < -1.0  # it did fly
    assert np.all(z[-120:] == 0.0)  # and it is back on the ground, at rest
    assert np.allclose(flight.truth_velocity[-120:, 2], 0.0)


def test_resting_on_the_ground_with_a_ground_reference_stays_put():
    flight = simulate(ReferenceProgram([0.0], [(0.0, 0.0, 0.0)], duration=2.0), mocap=QUIET)
    assert np.allclose(flight.truth_position, 0.0)
    assert np.allclose(flight.truth_velocity, 0.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mass": 0.0},
        {"attitude_tau": -0.1},
        {"kp": (0.5, 0.5)},
        {"kd": (0.5, -0.5, 0.4)},
        {"drag": (-1.0, 0.0, 0.0)},
        {"thrust_min": 2.0, "thrust_max": 1.0},
        {"disturbance": (0.0, float("nan"), 0.0)},
    ],
)
def test_bad_plant_parameters_are_refused(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs)).split("_")[0]):
        QuadrotorParams(**kwargs)


def test_attitude_loop_is_first_order_with_time_constant_tau():
    from sysid.sim.quadrotor import make_stepper

    tau, theta0, h = 0.1, 0.1, 1.0 / 1200.0
    # a heavy airframe: the PD force hardly changes while the attitude settles,
    # so the command stays level and the tilt error is the loop's own response
    step = make_stepper(QuadrotorParams(attitude_tau=tau, mass=100.0), h)
    s = [*HOVER, 0.0, 0.0, 0.0, np.sin(theta0 / 2), 0.0, 0.0, np.cos(theta0 / 2)]
    for i in range(120):  # 0.1 s = one time constant
        s = step(s, tuple(HOVER), i * h)
    tilt = 2.0 * np.arctan2(np.linalg.norm(s[6:9]), s[9])
    assert tilt == pytest.approx(theta0 * np.exp(-1.0), rel=0.01)
    assert np.linalg.norm(s[6:10]) == pytest.approx(1.0)


def test_ideal_truth_attitude_is_the_command_of_the_truth_state():
    plant = QuadrotorParams(attitude_tau=0.0)
    flight = _step_from_hover(plant, duration=4.0)
    F = pd_force(plant, flight.truth_position, flight.truth_velocity, flight.truth_reference)
    q = attitude_command(F)
    assert np.allclose(flight.truth_quaternion, q, atol=1e-12)


def test_lagged_attitude_trails_the_command_after_a_step():
    plant = QuadrotorParams(attitude_tau=0.1)
    flight = _step_from_hover(plant, duration=4.0)
    F = pd_force(plant, flight.truth_position, flight.truth_velocity, flight.truth_reference)

    def tilt(q):
        return 2.0 * np.arctan2(np.linalg.norm(q[:, :3], axis=1), q[:, 3])

    just_after = (_times(flight) > T_STEP) & (_times(flight) < T_STEP + 0.05)
    assert np.all(tilt(flight.truth_quaternion[just_after]) < tilt(attitude_command(F[just_after])))


def _plain_rk4(params: QuadrotorParams, h: float, feedforward: bool):
    """The plant's RK4 step written plainly (a derivative function called four times), in the float
    operations and order :func:`sysid.sim.quadrotor.make_stepper` writes out in line."""
    import math

    m, g, mg, ka = params.mass, params.gravity, params.mass * params.gravity, params.acceleration_feedforward * params.mass
    kp, kd, dr, tau = params.kp, params.kd, params.drag, params.attitude_tau
    tmax = math.inf if params.thrust_max is None else params.thrust_max
    dist = params.disturbance if callable(params.disturbance) else (lambda t: params.disturbance)

    def force(p, pv, v):
        if feedforward:
            f = [-kp[j] * (p[j] - v[j]) - kd[j] * (pv[j] - v[3 + j]) + ka * v[6 + j] for j in range(3)]
        else:
            f = [-kp[j] * (p[j] - v[j]) - kd[j] * pv[j] for j in range(3)]
        return f[0], f[1], f[2] - mg

    def command(fx, fy, fz):
        sxy = math.sqrt(fx * fx + fy * fy)
        half = 0.5 * math.atan2(sxy, -fz)
        if sxy > 0.0:
            k = math.sin(half) / sxy
            return fy * k, -fx * k, math.cos(half)
        return (1.0, 0.0, 0.0) if fz > 0.0 else (0.0, 0.0, 1.0)

    def deriv(s, v, t):
        px, py, pz, vx, vy, vz, qx, qy, qz, qw = s
        fx, fy, fz = force(s[:3], s[3:6], v)
        T = min(max(math.sqrt(fx * fx + fy * fy + fz * fz), params.thrust_min), tmax)
        cx, cy, cw = command(fx, fy, fz)
        dq = (0.0, 0.0, 0.0, 0.0)
        if tau == 0.0:
            qx, qy, qz, qw = cx, cy, 0.0, cw
        else:
            e = [qw * cx - qz * cy - qx * cw, qw * cy + qz * cx - qy * cw, -qx * cy + qy * cx - qz * cw,
                 qw * cw + qx * cx + qy * cy]
            if e[3] < 0.0:
                e = [-a for a in e]
            n = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            gain = (2.0 * math.atan2(n, e[3]) / n if n > 1e-12 else 2.0) * (1.0 / tau)
            wx, wy, wz = e[0] * gain, e[1] * gain, e[2] * gain
            dq = (0.5 * (qw * wx + qy * wz - qz * wy), 0.5 * (qw * wy + qz * wx - qx * wz),
                  0.5 * (qw * wz + qx * wy - qy * wx), -0.5 * (qx * wx + qy * wy + qz * wz))
        axis = (2.0 * (qx * qz + qy * qw), 2.0 * (qy * qz - qx * qw), 1.0 - 2.0 * (qx * qx + qy * qy))
        d = [float(a) for a in dist(t)]
        a = [(-T * axis[j] - dr[j] * s[3 + j] + d[j]) / m for j in range(3)]
        a[2] += g
        if pz >= 0.0 and vz >= 0.0 and a[2] > 0.0:
            a[2] = 0.0
        return (vx, vy, vz, *a, *dq)

    def step(s, v, t, dt=h):
        k1 = deriv(s, v, t)
        k2 = deriv([s[j] + 0.5 * dt * k1[j] for j in range(10)], v, t + 0.5 * dt)
        k3 = deriv([s[j] + 0.5 * dt * k2[j] for j in range(10)], v, t + 0.5 * dt)
        k4 = deriv([s[j] + dt * k3[j] for j in range(10)], v, t + dt)
        out = [s[j] + dt / 6.0 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j]) for j in range(10)]
        if out[2] > 0.0:
            out[2] = 0.0
            if out[5] > 0.0:
                out[5] = 0.0
        if tau == 0.0:
            cx, cy, cw = command(*force(out[:3], out[3:6], v))
            out[6:10] = (cx, cy, 0.0, cw)
        else:
            n = math.sqrt(out[6] ** 2 + out[7] ** 2 + out[8] ** 2 + out[9] ** 2)
            out[6:10] = [q / n for q in out[6:10]]
        return out

    return step


@pytest.mark.parametrize("attitude_tau", [0.0, 0.1])
@pytest.mark.parametrize("feedforward", [False, True])
def test_stepper_is_the_plain_rk4_to_the_bit(attitude_tau, feedforward):
    """make_stepper's written-out step equals the plain RK4 bit for bit (signed zeros included) in every
    case it writes differently: a constant, a -0.0 or a callable disturbance, drag or none, thrust limits
    or none; on random states, on the ground and at rest, for forward and backward steps."""
    import math

    from sysid.sim.quadrotor import make_stepper

    rng = np.random.default_rng(7)
    cases = [dict(), dict(disturbance=(0.1, -0.0, 0.0), drag=(0.1, 0.0, 0.2)), dict(thrust_min=3.0, thrust_max=6.0),
             dict(disturbance=lambda t: (0.05 * math.sin(t), -0.02, 0.01 * math.cos(2 * t)), drag=(0.0, 0.3, 0.0))]
    checked = 0
    for case in cases:
        plant = QuadrotorParams(attitude_tau=attitude_tau, acceleration_feedforward=0.7 * feedforward, **case)
        fast, plain = make_stepper(plant, 1 / 1200, feedforward), _plain_rk4(plant, 1 / 1200, feedforward)
        for trial in range(40):
            s = (rng.normal(size=10) * rng.choice([1e-3, 1.0, 5.0])).tolist()
            if trial % 4 == 0:
                s[2], s[5] = abs(s[2]), abs(s[5])  # on or below the ground, sinking
            if trial % 5 == 0:
                s = [0.0, -0.0, 0.0, -0.0, 0.0, -0.0, -0.0, 0.0, -0.0, 1.0]  # at rest, level, signed zeros
            q = math.sqrt(sum(a * a for a in s[6:]))
            s[6:] = [a / q for a in s[6:]]
            v = tuple((rng.normal(size=9 if feedforward else 3) * (trial % 3 != 0)).tolist())
            t, dt = float(rng.uniform(0.0, 10.0)), (1 / 1200, -1 / 2400, 3e-4)[trial % 3]
            for _ in range(3):
                a, b = fast(s, v, t, dt), plain(s, v, t, dt)
                assert np.array(a).tobytes() == np.array(b).tobytes(), (case, s, v, dt, a, b)
                s, t, checked = a, t + dt, checked + 1
    assert checked == len(cases) * 40 * 3
