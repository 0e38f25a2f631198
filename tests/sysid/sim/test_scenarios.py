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
