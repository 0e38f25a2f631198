"""``sysid scenario --plant model``: the governed flight on the identified model itself (issue 23 item 5).

The bundle flies on its own certified model (or another model.json), starting at the geofence's
``start``; metrics.json gives the arrival time, the held and violation counts and the closest
approach, and the summary line says them.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D

from sysid.closedloop.governed import run_scenario
from sysid.closedloop.model_plant import fly_model, plant_of_bundle, plant_of_model
from sysid.closedloop.stage import ScenarioOptions, fly, requests_program, summary_line
from sysid.deploy.inprocess import PAPER_CYLINDER, PAPER_WALL, certified_bundle
from sysid.errors import InputError, ScenarioError


@pytest.fixture(scope="module")
def bundle():
    # the appendix model with its DC gain made the identity (as --dc-gain-identity identifies it), so
    # the drone settles at the request itself: the appendix's own gain of 0.89 would settle it short
    G = -PAPER_C @ np.linalg.solve(PAPER_A, PAPER_B)
    B = PAPER_B @ np.linalg.inv(G)
    return certified_bundle(PAPER_A, B, PAPER_C, PAPER_D, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])


def test_the_bundle_flies_its_own_model_around_the_pipe(bundle):
    result, _ = fly(bundle, "paper-2", ScenarioOptions(plant="model"))
    m = result.metrics
    assert m["plant"]["plant"] == "model" and m["plant"]["model"] == "bundle"
    assert m["held_steps"] == 0 and m["violation_steps"] == 0
    assert all(d > 0.0 for d in m["closest"].values())
    assert m["arrival_time"] is not None and m["arrival_time"] < 20.0
    assert set(result.status) == {"ok"}
    line = summary_line("paper-2", result)
    assert "arrived in" in line and "held 0, violation 0" in line


def test_the_model_plant_is_the_certified_linear_model(bundle):
    # open loop: the reference held, the model settles at its own equilibrium p_bar(v) = G v + g0
    plant = plant_of_bundle(bundle)
    G = bundle.C @ bundle.E
    v = np.array([0.3, -0.2, -1.0])

    class Hold:
        end = 30.0

        @staticmethod
        def at(t):
            return np.tile(G @ v, (np.size(t), 1)) if np.ndim(t) else G @ v

    flight = fly_model(plant, Hold, lambda t, p, q, p_des: v, rate_hz=100.0, start=G @ v, noise=0.0)
    np.testing.assert_allclose(flight.truth_position, np.tile(G @ v, (flight.t.size, 1)), atol=1e-12)


def test_the_model_plant_says_its_rate_as_people_read_it(bundle):
    # a bundle's estimator rate is 1 / dt exactly (data); the scenario's metrics say the rate rounded
    class Hold:
        end = 0.1

        @staticmethod
        def at(t):
            return np.tile([0.0, 0.0, -1.0], (np.size(t), 1))

    rate = 1.0 / 0.010000000000000004  # 99.99999999999996
    flight = fly_model(plant_of_bundle(bundle), Hold, lambda t, p, q, p_des: p_des, rate_hz=rate, noise=0.0)
    assert flight.meta["rate_hz"] == 100.0 and flight.t[1] == pytest.approx(1.0 / rate, rel=1e-15)


def test_scenarios_start_at_the_geofence_start(bundle):
    # a 1 s flight to Scenario 2's first request: where a flight starts shows in its first frame
    start = np.array([0.3, -0.4, -0.8])
    b = dataclasses.replace(bundle, start=start)
    for plant in ("model", "ardrone"):
        result, _ = fly(b, "paper-2", ScenarioOptions(plant=plant, requests=((0.0, 0.0, -0.9, 1.0),)))
        np.testing.assert_allclose(result.p[0], start, atol=0.02)
        assert result.metrics["start"] == start.tolist()
        assert np.linalg.norm(result.p[-1] - start) > 0.02  # it flew from there


def test_another_model_json_can_be_the_plant(tmp_path, bundle):
    slow = {"dt": 0.01, "continuous": {"A": (1.3 * PAPER_A).tolist(), "B": (1.3 * PAPER_B).tolist(),
                                       "C": PAPER_C.tolist(), "D": PAPER_D.tolist()}}
    path = tmp_path / "other.json"
    path.write_text(json.dumps(slow))
    plant = plant_of_model(path)
    assert plant.source == str(path)
    result = run_scenario(bundle, "paper-2", plant=plant, program=requests_program(((0.0, 0.0, -0.9, 1.0),)))
    assert result.metrics["plant"]["model"] == str(path)
    unstable = dict(slow, continuous=dict(slow["continuous"], A=(-np.asarray(PAPER_A)).tolist()))
    bad = tmp_path / "unstable.json"
    bad.write_text(json.dumps(unstable))
    with pytest.raises(ScenarioError, match="not stable"):
        plant_of_model(bad)


def test_plant_model_without_plant_model_is_refused(bundle):
    with pytest.raises(InputError, match="plant_model"):
        fly(bundle, "paper-2", ScenarioOptions(plant="ardrone", plant_model="x.json"))
    with pytest.raises(InputError, match="dynamic scenario"):
        fly(bundle, "pipe-appears", ScenarioOptions(plant="model"))
