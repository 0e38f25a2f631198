"""Reference programs: the paper's waypoints, the identification steps, random steps."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.sim import (
    ReferenceProgram,
    hover,
    paper_identification_steps,
    paper_scenario_1,
    paper_scenario_2,
    random_steps,
)
from sysid.sim.programs import MIN_ALTITUDE


def _holds(program):
    return np.diff(np.r_[program.times, program.end])


def test_paper_scenario_1_waypoints():
    p = paper_scenario_1()
    assert np.array_equal(p.positions, [[0, 0, -1.2], [-0.5, 0.5, -1.2], [-1, -1, -1.2]])
    assert p.times[0] == 0.0
    assert np.all((_holds(p) >= 10.0) & (_holds(p) <= 15.0))
    # the last request violates the wall px + py + 1 >= 0, the second does not
    c, d = np.array([1.0, 1.0, 0.0]), 1.0
    assert p.positions[1] @ c + d >= 0 > p.positions[2] @ c + d


def test_paper_scenario_2_waypoints():
    p = paper_scenario_2()
    assert np.array_equal(p.positions, [[0, 0, -0.9], [-1, 1.2, -0.9]])
    assert np.all((_holds(p) >= 10.0) & (_holds(p) <= 15.0))
    # the straight path from take-off to the request passes the pipe at (-0.6, 0.6)
    a, b, o = p.positions[0, :2], p.positions[1, :2], np.array([-0.6, 0.6])
    s = np.clip((o - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    assert np.linalg.norm(a + s * (b - a) - o) < 0.2


def test_identification_steps_take_off_step_every_axis_and_land():
    p = paper_identification_steps()
    base = np.array([0.0, 0.0, -1.2])
    assert np.array_equal(p.positions[0], [0.0, 0.0, 0.0])
    assert np.array_equal(p.positions[1], base)
    assert p.positions[-1, 2] == 0.0 and np.array_equal(p.positions[-1, :2], base[:2])
    steps = np.diff(p.positions[1:-1], axis=0)
    moved = np.abs(steps) > 0
    assert np.all(moved.sum(axis=1) == 1)  # one axis at a time
    for axis in range(3):
        sizes = np.abs(steps[moved[:, axis], axis])
        assert sizes.size >= 4
        assert np.all((sizes >= 0.3 - 1e-12) & (sizes <= 0.8 + 1e-12))
    holds = _holds(p)[2:-1]
    assert np.all((holds >= 4.0) & (holds <= 8.0))
    assert np.all(p.positions[:, 2] <= 0.0)


def test_random_steps_respect_their_ranges():
    base = np.array([0.0, 0.0, -1.2])
    p = random_steps(np.random.default_rng(3), amplitude=(0.2, 0.8), hold=(2.0, 6.0), n_steps=40)
    steps = p.positions[2:-1] - base
    assert np.all((np.abs(steps) > 0).sum(axis=1) == 1)
    amp = np.abs(steps).sum(axis=1)
    assert np.all((amp >= 0.2) & (amp <= 0.8))
    holds = _holds(p)[2:-1]
    assert np.all((holds >= 2.0) & (holds <= 6.0))
    assert {int(np.flatnonzero(s)[0]) for s in steps} == {0, 1, 2}


def test_random_steps_only_on_requested_axes_and_above_the_ground():
    p = random_steps(5, axes=("z",), amplitude=(0.5, 0.9), base=(0.0, 0.0, -0.8), n_steps=30)
    body = p.positions[1:-1]
    assert np.all(body[:, :2] == 0.0)
    assert np.all(body[:, 2] <= -MIN_ALTITUDE)


def test_random_steps_are_determined_by_the_generator():
    a = random_steps(np.random.default_rng(7))
    b = random_steps(np.random.default_rng(7))
    c = random_steps(np.random.default_rng(8))
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.times, b.times)
    assert not np.array_equal(a.positions, c.positions)


def test_random_steps_refuse_unknown_axes():
    with pytest.raises(ValueError, match="axes"):
        random_steps(0, axes=("w",))


def test_program_is_piecewise_constant_and_right_continuous():
    p = ReferenceProgram([0.0, 2.0], [(0, 0, -1), (1, 0, -1)], duration=4.0)
    assert np.array_equal(p.at(1.999), [0, 0, -1])
    assert np.array_equal(p.at(2.0), [1, 0, -1])
    assert np.array_equal(p.at(100.0), [1, 0, -1])
    assert p.at(np.array([0.0, 3.0])).shape == (2, 3)
    assert p.end == 4.0
    assert hover().positions.shape == (1, 3)


@pytest.mark.parametrize(
    "times,positions,duration",
    [
        ([1.0], [(0, 0, -1)], None),
        ([0.0, 0.0], [(0, 0, -1), (0, 0, -1)], None),
        ([0.0], [(0, 0)], None),
        ([0.0, 1.0], [(0, 0, -1)], None),
        ([0.0, 5.0], [(0, 0, -1), (0, 0, -1)], 3.0),
        ([0.0], [(0, np.nan, -1)], None),
    ],
)
def test_bad_programs_are_refused(times, positions, duration):
    with pytest.raises(ValueError, match="ReferenceProgram"):
        ReferenceProgram(times, positions, duration)


def test_program_arrays_are_read_only():
    p = paper_scenario_1()
    with pytest.raises(ValueError):
        p.positions[0, 0] = 5.0
