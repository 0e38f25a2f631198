"""The Crazyflie-class profile: feed-forward law, input latency, and its linear truth model."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.sim import (
    EPOCH_NS,
    MocapParams,
    TrajectoryProgram,
    crazyflie_plant,
    linear_ff_model,
    simulate,
    simulate_scenario,
)
from sysid.sim import crazyflie

BASE = np.array([0.0, 0.0, -1.0])
QUIET = MocapParams(rate_hz=100.0, position_noise_std=0.0, attitude_noise_std=0.0, timestamp_jitter_std_ns=0.0)


def _program(scale=0.5, axes=(0, 1, 2)):
    """A smooth excursion from hover at BASE, with non-zero velocity at its inner knots."""
    g = np.random.default_rng(11)
    knots = np.array([0.0, 1.0, 2.5, 3.5, 5.0, 6.0, 8.0])
    offsets, velocities = g.uniform(-1, 1, (7, 3)), g.uniform(-1, 1, (7, 3))
    offsets[[0, -1]] = velocities[[0, -1]] = 0.0
    mask = np.isin(np.arange(3), axes)
    return TrajectoryProgram(knots, BASE + scale * offsets * mask, scale * velocities * mask, np.zeros((7, 3)), 10.0)


def _same_spectrum(a, b, tol=1e-8):
    """True when the multisets of complex numbers ``a`` and ``b`` agree to ``tol``."""
    rest = list(np.asarray(b, dtype=complex))
    for z in np.asarray(a, dtype=complex):
        if not rest:
            return False
        j = int(np.argmin(np.abs(np.array(rest) - z)))
        if abs(rest[j] - z) > tol:
            return False
        rest.pop(j)
    return not rest


def _linear_response(model, flight, dt=0.01):
    """Response of the exact discretisation of ``model`` to the published setpoints (offsets from BASE)."""
    Ad, Bd, Cd, Dd = model.discretize(dt)
    u = np.hstack([flight.ref_position - BASE, flight.ref_velocity])
    x, y = np.zeros(Ad.shape[0]), np.empty((u.shape[0], 3))
    for k, uk in enumerate(u):
        y[k] = Cd @ x + Dd @ uk
        x = Ad @ x + Bd @ uk
    n = min(flight.n_samples, u.shape[0])
    return flight.truth_position[:n] - BASE, y[:n]


def test_crazyflie_gains_are_the_firmware_cascade():
    plant = crazyflie_plant()
    m = plant.mass
    assert 0.025 <= m <= 0.035
    # Kd / m is the velocity-loop gain (25 deg of tilt per m/s), Kp / Kd the position gain (2 1/s)
    assert np.isclose(plant.kd[0] / m, np.radians(25.0) * 9.81)
    assert np.allclose(np.array(plant.kp) / np.array(plant.kd), 2.0)
    assert plant.thrust_max / (m * plant.gravity) > 1.8


@pytest.mark.parametrize("latency", [0.03, 0.025, 0.0])
def test_ideal_attitude_loop_is_exactly_the_linear_feedforward_model(latency):
    plant = crazyflie_plant(attitude_tau=0.0)
    flight = simulate(_program(), plant=plant, mocap=QUIET, x0=np.r_[BASE, 0, 0, 0],
                      ref_rate_hz=100.0, latency=latency)
    truth, linear = _linear_response(linear_ff_model(plant, delay=latency), flight)
    assert np.max(np.abs(truth - linear)) < 1e-9
    assert np.max(np.abs(truth)) > 0.3  # it really flew
    # the feed-forward matters: without the velocity input the model is off by far more
    flight_novel = linear_ff_model(plant, delay=latency, inputs=("position",))
    Ad, Bd, Cd, _ = flight_novel.discretize(0.01)
    x, worst = np.zeros(Ad.shape[0]), 0.0
    for k, uk in enumerate(flight.ref_position[: truth.shape[0]] - BASE):
        worst = max(worst, np.abs(Cd @ x - truth[k]).max())
        x = Ad @ x + Bd @ uk
    assert worst > 0.05


def test_attitude_lag_linearisation_is_exact_to_first_order():
    plant = crazyflie_plant(thrust_max=None)
    model = linear_ff_model(plant, delay=0.03)
    assert model.A.shape == (8, 8)
    ratios = []
    for scale in (0.05, 0.005):
        flight = simulate(_program(scale), plant=plant, mocap=QUIET, x0=np.r_[BASE, 0, 0, 0],
                          ref_rate_hz=100.0, latency=0.03)
        truth, linear = _linear_response(model, flight)
        ratios.append(np.max(np.abs(truth - linear)) / np.max(np.abs(truth)))
    # the mismatch is second order: ten times smaller excursions, ten times smaller relative error
    assert ratios[0] < 0.03
    assert ratios[1] < ratios[0] / 7.0
    # and the lag is real: the model without it misses the small-amplitude flight by far more
    truth, no_lag = _linear_response(linear_ff_model(plant, delay=0.03, attitude_lag=False), flight)
    assert np.max(np.abs(truth - no_lag)) / np.max(np.abs(truth)) > 20 * ratios[1]


def test_truth_model_invariants():
    plant = crazyflie_plant()
    m, kp, kd = plant.mass, np.array(plant.kp), np.array(plant.kd)
    full = linear_ff_model(plant, delay=0.03)
    assert full.inputs == ("ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz")
    assert full.outputs == ("x", "y", "z") and full.delay == 0.03
    # steady state of m p'' = -Kp (p - r) - Kd (p' - r_v): p = r + Kd / Kp r_v
    assert np.allclose(full.dc_gain(), np.hstack([np.eye(3), np.diag(kd / kp)]))
    # poles: tau s^3 + s^2 + (Kd/m) s + Kp/m on x and y, m s^2 + Kd s + Kp on z
    tau = plant.attitude_tau
    expected = np.r_[np.roots([tau, 1.0, kd[0] / m, kp[0] / m]), np.roots([tau, 1.0, kd[1] / m, kp[1] / m]),
                     np.roots([m, kd[2], kp[2]])]
    assert _same_spectrum(full.poles(), expected)
    assert np.all(full.poles().real < 0)
    ideal = linear_ff_model(crazyflie_plant(attitude_tau=0.0))
    assert ideal.A.shape == (6, 6)
    assert _same_spectrum(ideal.poles(), np.concatenate([np.roots([m, kd[i], kp[i]]) for i in range(3)]))


@pytest.mark.parametrize("delay", [0.0, 0.02, 0.025, 0.04])
def test_discretisation_keeps_dc_gain_and_puts_the_delay_in_the_markov_parameters(delay):
    dt = 0.01
    model = linear_ff_model(crazyflie_plant(), delay=delay)
    Ad, Bd, Cd, Dd = model.discretize(dt)
    d = int(np.ceil(delay / dt - 1e-9))
    assert Ad.shape[0] == model.A.shape[0] + d * Bd.shape[1]
    dc = Cd @ np.linalg.solve(np.eye(Ad.shape[0]) - Ad, Bd) + Dd
    assert np.allclose(dc, model.dc_gain(), atol=1e-10)
    markov = [Cd @ np.linalg.matrix_power(Ad, j - 1) @ Bd for j in range(1, d + 3)]
    # u[k] first shows in y[k + j] with j = floor(delay / dt) + 1 (one step through the state)
    first = int(np.floor(delay / dt + 1e-9)) + 1
    assert all(np.allclose(h, 0.0, atol=1e-15) for h in markov[: first - 1])
    assert np.abs(markov[first - 1]).max() > 1e-6
    # the continuous poles map to exp(s dt); the delay adds poles at 0
    eig = np.linalg.eigvals(Ad)
    assert _same_spectrum(eig[np.abs(eig) > 1e-9], np.exp(model.poles() * dt))
    assert np.sum(np.abs(eig) <= 1e-9) == d * Bd.shape[1]


def test_applied_reference_lags_the_published_one_by_the_latency():
    latency = 0.03
    flight = simulate_scenario("cf-random", seed=2, latency=latency, duration=15.0)  # 1,501 frames
    assert flight.meta["latency_s"] == latency
    t = (flight.t_ns - EPOCH_NS) / 1e9
    ts = (flight.ref_t_ns - EPOCH_NS) / 1e9
    # the exact delay: the applied setpoint at t is the one published last before t - delay
    def held(delay):
        idx = np.searchsorted(ts, t - delay + 1e-9, side="right") - 1
        return flight.ref_position[np.clip(idx, 0, None)]
    candidates = np.arange(0, 61) * 1e-3
    matches = [np.mean(np.all(held(d) == flight.truth_reference, axis=1)) for d in candidates]
    best = candidates[int(np.argmax(matches))]
    assert abs(best - latency) <= 1e-3 and max(matches) > 0.95
    # least-squares shift of the smooth (interpolated) published curve: the latency plus the
    # half period the 100 Hz zero-order hold adds on average
    def misfit(delay):
        shifted = np.column_stack([np.interp(t - delay, ts, flight.ref_position[:, j]) for j in range(3)])
        return np.mean((shifted - flight.truth_reference) ** 2)
    fine = np.arange(0, 121) * 5e-4
    lag = fine[int(np.argmin([misfit(d) for d in fine]))]
    assert abs(lag - (latency + 0.5 / flight.meta["ref_rate_hz"])) <= 1.5e-3


def test_governed_flight_with_latency_is_the_same_flight_later():
    program = _program(0.3)
    plant = crazyflie_plant(attitude_tau=0.0)

    def governor(t, p, q, p_des):
        return p_des

    kw = dict(plant=plant, mocap=QUIET, x0=np.r_[BASE, 0, 0, 0], duration=6.0, governor=governor)
    now, later = simulate(program, **kw), simulate(program, latency=0.05, **kw)
    assert later.meta["latency_s"] == 0.05
    assert np.max(np.abs(later.truth_position[5:] - now.truth_position[:-5])) < 1e-12
    assert np.max(np.abs(later.truth_position[5:] - later.truth_position[:-5])) > 0.01


def test_profile_constants_are_in_the_documented_ranges():
    assert 0.02 <= crazyflie.LATENCY <= 0.04
    assert 50.0 <= crazyflie.SETPOINT_RATE_HZ <= 100.0
    mocap = crazyflie.crazyflie_mocap()
    assert mocap.rate_hz == 100.0 and not mocap.orientation and mocap.freeze_probability > 0
    assert mocap.freeze_frames[1] / mocap.rate_hz <= 0.2


@pytest.mark.parametrize("kwargs", [{"delay": -0.01}, {"inputs": ("velocity", "velocity")}, {"inputs": ("yaw",)}])
def test_bad_truth_model_arguments_are_refused(kwargs):
    with pytest.raises(ValueError):
        linear_ff_model(crazyflie_plant(), **kwargs)


def test_full_feedforward_with_acceleration_input_is_exact_too():
    plant = crazyflie_plant(attitude_tau=0.0, acceleration_feedforward=1.0)
    program = _program()
    flight = simulate(program, plant=plant, mocap=QUIET, x0=np.r_[BASE, 0, 0, 0], ref_rate_hz=100.0, latency=0.03)
    assert flight.meta["feedforward"] == {"velocity": True, "acceleration": True}
    model = linear_ff_model(plant, delay=0.03, inputs=("position", "velocity", "acceleration"))
    assert model.inputs[6:] == ("ref_ax", "ref_ay", "ref_az")
    Ad, Bd, Cd, _ = model.discretize(0.01)
    u = np.hstack([flight.ref_position - BASE, flight.ref_velocity, flight.ref_acceleration])
    x, worst = np.zeros(Ad.shape[0]), 0.0
    for k in range(min(flight.n_samples, u.shape[0])):
        worst = max(worst, np.abs(Cd @ x - (flight.truth_position[k] - BASE)).max())
        x = Ad @ x + Bd @ u[k]
    assert worst < 1e-9
    # with full feed-forward the tracking error is much smaller than with the PID's velocity-only one
    pid = simulate(program, plant=crazyflie_plant(attitude_tau=0.0), mocap=QUIET, x0=np.r_[BASE, 0, 0, 0],
                   ref_rate_hz=100.0)
    full = simulate(program, plant=plant, mocap=QUIET, x0=np.r_[BASE, 0, 0, 0], ref_rate_hz=100.0)
    err = [np.abs(f.truth_position - f.truth_reference).max() for f in (pid, full)]
    assert err[1] < 0.2 * err[0]
