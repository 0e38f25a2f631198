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
