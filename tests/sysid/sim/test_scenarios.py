"""Named scenarios."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.sim import SCENARIOS, simulate_scenario

REQUIRED = ("paper-steps", "random-steps", "hover", "paper-1", "paper-2")


def test_required_scenarios_exist():
    assert set(REQUIRED) <= set(SCENARIOS)


@pytest.mark.parametrize("name", REQUIRED)
def test_every_scenario_flies_and_is_labelled(name):
    f = simulate_scenario(name, seed=1, duration=3.0)
    assert f.meta["scenario"] == name
    assert f.n_samples == 3 * 120 + 1
    assert np.all(f.truth_position[:, 2] <= 0.0)


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(ValueError) as err:
        simulate_scenario("paper-9")
    for name in REQUIRED:
        assert name in str(err.value)


def test_unknown_override_is_refused():
    with pytest.raises(TypeError, match="colour"):
        simulate_scenario("hover", colour="red")


def test_overrides_reach_plant_mocap_and_program():
    f = simulate_scenario("paper-1", attitude_tau=0.0, position_noise_std=0.0, hold=2.0)
    assert f.meta["plant"]["attitude_tau"] == 0.0
    assert f.meta["mocap"]["position_noise_std"] == 0.0
    assert f.meta["program"]["times"] == [0.0, 2.0, 4.0]
    assert np.array_equal(f.position, f.truth_position)


def test_random_steps_program_follows_the_seed():
    a = simulate_scenario("random-steps", seed=1, duration=2.0)
    b = simulate_scenario("random-steps", seed=2, duration=2.0)
    c = simulate_scenario("random-steps", seed=1, duration=2.0)
    assert a.meta["program"] != b.meta["program"]
    assert a.meta["program"] == c.meta["program"]


def test_identification_flight_stays_in_the_papers_capture_volume():
    # Optitrack volume of the paper: 3.8 m x 3.8 m x 3 m
    f = simulate_scenario("paper-steps", seed=0)
    p = f.truth_position
    assert np.all(np.abs(p[:, :2]) < 1.9)
    assert np.all((p[:, 2] <= 0.0) & (p[:, 2] > -3.0))
    assert np.allclose(p[-1], [0.0, 0.0, 0.0], atol=0.01)  # landed where it took off


CRAZYFLIE = ("cf-square", "cf-random", "cf-multisine")


@pytest.mark.parametrize("name", CRAZYFLIE)
def test_crazyflie_scenarios_fly_trajectory_setpoints_on_a_position_only_freezing_mocap(name):
    f = simulate_scenario(name, seed=3)
    assert f.meta["scenario"] == name
    # the profile: 30 g plant, 20-40 ms latency, 100 Hz position-only mocap with freezes
    assert 0.025 <= f.meta["plant"]["mass"] <= 0.035
    assert 0.02 <= f.meta["latency_s"] <= 0.04
    assert f.meta["mocap"]["rate_hz"] == 100.0 and not f.has_orientation
    assert f.meta["mocap"]["freezes"] and f.meta["feedforward"]["velocity"]
    # setpoints with velocity feed-forward, streamed at a steady 50-100 Hz
    rate = 1e9 / np.median(np.diff(f.ref_t_ns))
    assert 50.0 <= rate <= 100.0 and np.isclose(rate, f.meta["ref_rate_hz"])
    assert f.ref_velocity.shape == f.ref_acceleration.shape == f.ref_position.shape
    assert np.abs(f.ref_velocity[:, :2]).max() > 0.4
    # a real flight: it moves on every axis, stays in a 3 m x 3 m x 2 m volume, lands where it took off
    p = f.truth_position
    assert np.all(np.ptp(p, axis=0) > 0.3)
    assert np.all(np.abs(p[:, :2]) < 1.5) and np.all((p[:, 2] <= 0.0) & (p[:, 2] > -2.0))
    assert np.allclose(p[-1], 0.0, atol=0.02)


def test_crazyflie_programs_follow_the_seed_but_the_square_does_not():
    a, b = simulate_scenario("cf-random", seed=1, duration=2.0), simulate_scenario("cf-random", seed=2, duration=2.0)
    assert a.meta["program"] != b.meta["program"]
    c, d = simulate_scenario("cf-multisine", seed=1, duration=2.0), simulate_scenario("cf-multisine", seed=2, duration=2.0)
    assert c.meta["program"]["overlay"]["phases"] != d.meta["program"]["overlay"]["phases"]
    e, g = simulate_scenario("cf-square", seed=1, duration=2.0), simulate_scenario("cf-square", seed=2, duration=2.0)
    assert e.meta["program"] == g.meta["program"] and not np.array_equal(e.t_ns, g.t_ns)


def test_crazyflie_overrides_reach_the_profile():
    f = simulate_scenario("cf-square", seed=1, duration=3.0, latency=0.02, freeze_probability=0.0,
                          orientation=True, attitude_tau=0.0, leg_time=3.0)
    assert f.meta["latency_s"] == 0.02 and not f.meta["mocap"]["freezes"] and f.has_orientation
    assert f.meta["plant"]["attitude_tau"] == 0.0 and f.meta["plant"]["mass"] == 0.03  # rest of the profile kept
    assert f.meta["mocap"]["rate_hz"] == 100.0


def test_the_command_line_flies_the_crazyflie_scenarios(tmp_path):
    from sysid.cli import main

    # 2 s of each: the command flies the Crazyflie profile (the flights themselves: the test above)
    from sysid.data.logs import registry

    for name in CRAZYFLIE:
        out = tmp_path / f"{name}.csv"
        assert main(["simulate", "--scenario", name, "--seed", "2", "--duration", "2", "--out", str(out)]) == 0
        raw = registry.module("csv").read(out)
        assert raw.pose.position.shape == (201, 3) and np.isnan(raw.pose.quaternion).all()  # 100 Hz, position only
