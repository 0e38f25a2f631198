"""simulate(): determinism, the Flight contract, the reference topic and the governor hook."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sysid.sim import (
    EPOCH_NS,
    Flight,
    MocapParams,
    ReferenceProgram,
    paper_scenario_1,
    simulate,
)

SHORT = ReferenceProgram([0.0, 2.0, 4.0], [(0, 0, -1.2), (0.4, 0.0, -1.2), (0.4, -0.3, -1.0)], 6.0)
ARRAYS = (
    "t_ns",
    "position",
    "quaternion",
    "ref_t_ns",
    "ref_position",
    "truth_position",
    "truth_velocity",
    "truth_quaternion",
    "truth_reference",
)


def _times(flight):
    return (flight.t_ns - EPOCH_NS) / 1e9


def test_same_seed_gives_identical_flights():
    mocap = MocapParams(dropout_probability=0.03)
    a = simulate(SHORT, mocap=mocap, seed=11)
    b = simulate(SHORT, mocap=mocap, seed=11)
    for name in ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert a.meta == b.meta


def test_different_seeds_give_different_flights():
    a = simulate(SHORT, seed=1)
    b = simulate(SHORT, seed=2)
    assert not np.array_equal(a.position, b.position)
    assert not np.array_equal(a.t_ns, b.t_ns)
    # ... of the same physical flight
    assert np.max(np.abs(a.truth_position - b.truth_position)) < 0.01


def test_flight_shapes_dtypes_and_meta():
    f = simulate(SHORT, seed=3)
    n = f.n_samples
    assert n == 6 * 120 + 1
    assert f.t_ns.dtype == np.int64 and f.ref_t_ns.dtype == np.int64
    for name, width in [("position", 3), ("quaternion", 4), ("truth_position", 3),
                        ("truth_velocity", 3), ("truth_quaternion", 4), ("truth_reference", 3)]:
        assert getattr(f, name).shape == (n, width), name
    assert f.ref_position.shape == (f.ref_t_ns.size, 3)
    assert f.requested is None
    meta = json.loads(json.dumps(f.meta))
    assert meta["seed"] == 3
    assert meta["plant"]["kp"] == [0.5, 0.5, 0.8]
    assert meta["mocap"]["rate_hz"] == 120.0
    assert meta["program"]["positions"] == SHORT.positions.tolist()
    assert meta["integrator"]["substeps"] * meta["mocap"]["rate_hz"] >= 1000
    assert "scenario" in meta


def test_starts_at_rest_on_the_ground_and_flies_in_the_paper_frame():
    f = simulate(SHORT)
    assert np.allclose(f.truth_position[0], 0.0, atol=1e-6)
    assert np.all(f.truth_position[:, 2] <= 0.0)
    assert f.truth_position[:, 2].min() < -1.0  # z down: flying means negative z


def test_truth_is_taken_at_the_stamped_instants():
    # Trapezoidal consistency of truth position and velocity over the ACTUAL
    # (jittered) stamps; truth taken at nominal instants would be off by ~v * jitter.
    f = simulate(SHORT, mocap=MocapParams(timestamp_jitter_std_ns=1e6), seed=4)
    dp = np.diff(f.truth_position, axis=0)
    v_mid = 0.5 * (f.truth_velocity[1:] + f.truth_velocity[:-1])

    def mismatch(t):
        return np.max(np.abs(dp - v_mid * np.diff(t)[:, None]))

    stamped = mismatch(_times(f))
    nominal = mismatch(np.arange(f.n_samples) / 120.0)
    assert stamped < 1e-5
    assert nominal > 10 * stamped


def test_truth_quaternion_is_unit_with_nonnegative_w():
    f = simulate(SHORT)
    assert np.allclose(np.linalg.norm(f.truth_quaternion, axis=1), 1.0)
    assert np.all(f.truth_quaternion[:, 3] >= 0)


def test_reference_topic_publishes_every_switch_and_periodically():
    f = simulate(SHORT, ref_rate_hz=10.0)
    t_ref = (f.ref_t_ns - EPOCH_NS) / 1e9
    for ts in SHORT.times:
        assert np.any(np.abs(t_ref - ts) < 1e-9)
    assert np.all(np.diff(f.ref_t_ns) > 0)
    assert np.median(np.diff(t_ref)) == pytest.approx(0.1)
    assert np.array_equal(f.ref_position, SHORT.at(t_ref))
    only_changes = simulate(SHORT, ref_rate_hz=None)
    assert only_changes.ref_t_ns.size == SHORT.times.size


def test_applied_reference_follows_the_program():
    f = simulate(SHORT, mocap=MocapParams(timestamp_jitter_std_ns=0.0))
    assert np.array_equal(f.truth_reference, SHORT.at(_times(f)))


def test_identity_governor_reproduces_the_ungoverned_flight():
    quiet = MocapParams(timestamp_jitter_std_ns=0.0)
    program = paper_scenario_1(hold=4.0)
    free = simulate(program, mocap=quiet)
    governed = simulate(program, mocap=quiet, governor=lambda t, p, q, p_des: p_des)
    assert np.array_equal(free.truth_position, governed.truth_position)
    assert np.array_equal(governed.requested, program.at(_times(governed)))
    assert governed.meta["governed"] is True


def test_governor_output_is_what_the_loop_tracks_and_what_is_recorded():
    hold = np.array([0.3, -0.2, -0.8])
    calls = []

    def governor(t, p_meas, q_meas, p_des):
        calls.append((t, p_meas.copy(), q_meas.copy(), p_des.copy()))
        return hold

    mocap = MocapParams(dropout_probability=0.05)
    f = simulate(SHORT, mocap=mocap, governor=governor, duration=20.0, seed=9)
    assert len(calls) == f.n_samples
    assert np.allclose([c[0] for c in calls], _times(f), atol=1e-9)
    seen = np.array([c[1] for c in calls])
    assert np.array_equal(seen, f.position, equal_nan=True)  # it saw exactly what was logged
    assert np.array_equal(np.array([c[2] for c in calls]), f.quaternion, equal_nan=True)
    assert np.isnan(seen[:, 0]).sum() == np.isnan(f.position[:, 0]).sum() > 0
    assert np.array_equal(f.truth_reference, np.tile(hold, (f.n_samples, 1)))
    assert np.array_equal(f.ref_t_ns, f.t_ns) and np.array_equal(f.ref_position, f.truth_reference)
    assert np.array_equal(f.requested, SHORT.at(_times(f)))
    assert np.allclose(f.truth_position[-1], hold, atol=1e-3)


def test_governor_returning_garbage_is_refused():
    with pytest.raises(ValueError, match="governor"):
        simulate(SHORT, governor=lambda t, p, q, p_des: np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="governor"):
        simulate(SHORT, governor=lambda t, p, q, p_des: p_des[:2])


def test_x0_starts_the_flight_there():
    x0 = [0.2, -0.1, -1.0, 0.0, 0.0, 0.0]
    f = simulate(ReferenceProgram([0.0], [x0[:3]], 2.0), x0=x0,
                 mocap=MocapParams(timestamp_jitter_std_ns=0.0))
    assert np.allclose(f.truth_position, x0[:3], atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"x0": [0.0, 0.0, 0.5, 0.0, 0.0, 0.0]},
        {"x0": [0.0, 0.0]},
        {"substeps": 2},
        {"duration": -1.0},
    ],
)
def test_bad_simulate_arguments_are_refused(kwargs):
    with pytest.raises(ValueError):
        simulate(SHORT, **kwargs)


def test_returns_a_frozen_flight():
    f = simulate(SHORT)
    assert isinstance(f, Flight)
    with pytest.raises(AttributeError):
        f.position = None


@pytest.mark.parametrize("kwargs", [{"plant": {"mass": 1.0}}, {"mocap": None}, {"governor": 3}])
def test_wrong_argument_types_are_refused(kwargs):
    with pytest.raises(TypeError, match=next(iter(kwargs))):
        simulate(SHORT, **kwargs)


def test_published_reference_carries_the_new_setpoint_at_every_switch():
    # switch times that are not whole nanoseconds used to be rounded down and read the old setpoint
    from sysid.sim import programs
    from sysid.sim.flight import EPOCH_NS
    from sysid.sim.simulate import simulate as _simulate

    program = programs.random_steps(np.random.default_rng(3), n_steps=11, hold=(0.3, 1.2), takeoff_hold=1.0,
                                    landing_hold=1.0)  # 11 steps at times that are not whole ns, in 11 s
    flight = _simulate(program, seed=3)
    published_s = (flight.ref_t_ns - EPOCH_NS) / 1e9
    for t_switch, value in zip(program.times, program.positions):
        if t_switch > published_s[-1]:
            break
        k = np.searchsorted(published_s, t_switch - 1e-9)  # the message stamped at the switch
        assert abs(published_s[k] - t_switch) < 1e-9
        np.testing.assert_array_equal(flight.ref_position[k], value)


def test_step_flights_carry_no_feedforward_and_no_latency():
    f = simulate(SHORT, seed=1)
    assert f.ref_velocity is None and f.ref_acceleration is None
    assert f.meta["latency_s"] == 0.0 and f.meta["feedforward"] == {"velocity": False, "acceleration": False}
    assert f.meta["mocap"]["freezes"] == [] and f.has_orientation


def test_latency_delays_the_steps_of_a_step_program():
    quiet = MocapParams(position_noise_std=0.0, timestamp_jitter_std_ns=0.0)
    now = simulate(SHORT, mocap=quiet, seed=1)
    later = simulate(SHORT, mocap=quiet, seed=1, latency=0.025)  # 3 frames at 120 Hz
    assert np.array_equal(now.ref_t_ns, later.ref_t_ns) and np.array_equal(now.ref_position, later.ref_position)
    t = _times(now)
    first_now = t[np.flatnonzero(np.any(now.truth_reference != now.truth_reference[0], axis=1))[0]]
    first_later = t[np.flatnonzero(np.any(later.truth_reference != later.truth_reference[0], axis=1))[0]]
    assert first_now == pytest.approx(2.0, abs=1 / 120) and first_later - first_now == pytest.approx(0.025, abs=1 / 120)
    with pytest.raises(ValueError, match="latency"):
        simulate(SHORT, latency=-0.01)


def test_a_trajectory_needs_a_setpoint_rate():
    from sysid.sim import smoothed_square

    with pytest.raises(ValueError, match="ref_rate_hz"):
        simulate(smoothed_square(), ref_rate_hz=None)
