"""Trajectory setpoints: consistent position, velocity and acceleration; the three programs."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.sim import Multisine, TrajectoryProgram, multisine, random_waypoints, smoothed_square

BUILDERS = {
    "square": lambda seed: smoothed_square(),
    "random": lambda seed: random_waypoints(seed),
    "multisine": lambda seed: multisine(seed),
}


def _grid(program, step=1e-3):
    return np.arange(0.0, program.end, step)


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_velocity_and_acceleration_are_the_derivatives(name):
    program = BUILDERS[name](3)
    t = _grid(program)
    p, v, a = program.sample(t)
    # integrating the velocity (trapezoid) gives back the position, and likewise the acceleration
    p_int = p[0] + np.vstack([np.zeros(3), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t)[:, None], axis=0)])
    v_int = v[0] + np.vstack([np.zeros(3), np.cumsum(0.5 * (a[1:] + a[:-1]) * np.diff(t)[:, None], axis=0)])
    assert np.max(np.abs(p_int - p)) < 1e-5
    assert np.max(np.abs(v_int - v)) < 1e-5
    # and the derivative really is not trivial
    assert np.abs(v).max() > 0.5 and np.abs(a).max() > 0.5


def test_spline_takes_the_knot_values_exactly(rng):
    knots = np.array([0.0, 0.7, 1.9, 3.0])
    P, V, A = rng.normal(size=(4, 3)), rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    V[-1] = A[-1] = 0.0
    program = TrajectoryProgram(knots, P, V, A)
    p, v, a = program.sample(knots)
    assert np.allclose(p, P, atol=1e-12) and np.allclose(v, V, atol=1e-12) and np.allclose(a, A, atol=1e-11)
    # before the start and after the end it holds, at rest
    p, v, a = program.sample([-1.0, 10.0])
    assert np.allclose(p, [P[0], P[-1]]) and not v.any() and not a.any()


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_programs_start_and_end_on_the_ground_and_fly_above_it(name):
    program = BUILDERS[name](4)
    t = _grid(program, 5e-3)
    p, v, a = program.sample(t)
    assert np.allclose(p[0], 0.0) and np.allclose(p[-1], 0.0, atol=1e-12)
    assert np.allclose(v[[0, -1]], 0.0) and np.allclose(a[[0, -1]], 0.0)
    flying = (t > 4.0) & (t < program.knots[-1] - 3.0)
    assert np.all(p[flying, 2] < -0.2)  # z down: at least 0.2 m up
    assert np.all(np.abs(p[:, :2]) < 1.5)  # inside a 3 m x 3 m volume


def test_square_legs_stop_at_the_corners_and_peak_at_the_minimum_jerk_speed():
    program = smoothed_square(side=1.0, leg_time=2.0, laps=2, altitudes=(0.0,))
    p, v, _ = program.sample(_grid(program, 1e-3))
    corners = np.abs(np.abs(program.positions[:, :2]) - 0.5).max(axis=1) < 1e-12
    assert corners.sum() >= 8
    assert np.all(program.velocities[corners] == 0)
    assert np.isclose(np.abs(v[:, 0]).max(), 1.875 * 1.0 / 2.0, rtol=1e-4)


def test_random_waypoints_respect_the_limits_and_follow_the_seed():
    a, b, c = random_waypoints(1, max_speed=1.2, max_acceleration=2.0), random_waypoints(2), random_waypoints(1, max_speed=1.2, max_acceleration=2.0)
    assert np.array_equal(a.positions, c.positions) and not np.array_equal(a.positions[3:], b.positions[3:])
    _, v, acc = a.sample(_grid(a))
    # the limits are enforced on a 50 ms probe grid: allow 2 % between its points
    assert 0.5 < np.linalg.norm(v, axis=1).max() <= 1.2 * 1.02
    assert 0.5 < np.linalg.norm(acc, axis=1).max() <= 2.0 * 1.02
    # it passes its waypoints without stopping
    assert np.count_nonzero(np.linalg.norm(a.velocities, axis=1) > 0.1) >= 10


def test_multisine_axes_share_no_frequency_and_stay_within_limits():
    program = multisine(5, excitation_time=40.0, period=20.0, max_frequency=1.0, amplitude=(0.4, 0.3, 0.2),
                        max_speed=1.0, max_acceleration=2.0)
    ms = program.overlay
    assert isinstance(ms, Multisine)
    excited = ms.amplitudes != 0
    assert np.all(excited.sum(axis=1) == 1)  # each frequency drives exactly one axis
    assert np.all(excited.sum(axis=0) >= 6)
    t = np.arange(ms.start, ms.stop, 1e-2)
    dp, dv, da = ms.sample(t)
    assert np.all(np.abs(dp).max(axis=0) <= np.array([0.4, 0.3, 0.2]) * (1 + 1e-3))
    assert np.abs(dv).max() <= 1.0 * (1 + 1e-3) and np.abs(da).max() <= 2.0 * (1 + 1e-3)
    # over whole periods the axes are uncorrelated
    full = (t > ms.start + ms.ramp) & (t < ms.start + ms.ramp + 20.0)
    corr = np.corrcoef(dp[full].T)
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 0.05)


@pytest.mark.parametrize(
    "build",
    [
        lambda: TrajectoryProgram([0.0, 1.0], np.zeros((2, 3)), np.ones((2, 3)), np.zeros((2, 3))),
        lambda: TrajectoryProgram([0.0, 0.0], np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3))),
        lambda: TrajectoryProgram([0.0, 1.0], np.zeros((3, 3)), np.zeros((2, 3)), np.zeros((2, 3))),
        lambda: smoothed_square(altitudes=(1.0,)),
        lambda: random_waypoints(0, box=((0, 1), (0, 1), (-1, 0.5))),
        lambda: multisine(0, max_frequency=0.1),
        lambda: multisine(0, base=(0, 0, 1.0)),
    ],
)
def test_bad_trajectories_are_refused(build):
    with pytest.raises(ValueError):
        build()
