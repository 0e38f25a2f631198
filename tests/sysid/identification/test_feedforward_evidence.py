"""Can the training flights give the zero-feed-forward model the governor flies? (issue 23 item 3)

A model with inputs (position reference, velocity reference) predicts the governor's regime (zero
feed-forward) by its position columns alone; those are determined only when the velocity
reference is not one fixed filter of the position reference over the training flights."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sysid.data.dataset import IOData
from sysid.identification.feedforward import UNEXPLAINED_MIN, evidence, problem
from sysid.sim.trajectories import random_waypoints

DT = 0.01


def _flight(seed, gain=1.0, lag=0.0, name=None):
    prog = dataclasses.replace(random_waypoints(np.random.default_rng(seed)), feedforward_gain=gain,
                               feedforward_lag=lag)
    t = np.arange(0.0, prog.end, DT)
    p, v, _ = prog.sample(t)
    return IOData(name=name or f"f{seed}", u=np.hstack([p, v]), y=p.copy(), dt=DT)


def test_one_planner_with_exact_derivatives_leaves_the_zero_feedforward_model_undetermined():
    ev = evidence([_flight(s) for s in range(3)], has_velocity_input=True)
    assert ev["zero_feedforward_model"] == "undetermined"
    assert set(ev["undetermined_axes"]) == {"x", "y", "z"}
    assert all(v < 0.02 for v in ev["per_axis"].values())
    why = problem(ev)
    assert "not determined" in why and "--no-feedforward" in why


def test_one_lagged_planner_is_still_one_filter():
    ev = evidence([_flight(s, 0.8, 0.06) for s in range(3)], has_velocity_input=True)
    assert ev["zero_feedforward_model"] == "undetermined"


def test_flights_of_different_planners_determine_it_and_each_flight_alone_does_not():
    segs = [_flight(0, 1.0, 0.08), _flight(1, 0.7, 0.0), _flight(2, 0.9, 0.03)]
    ev = evidence(segs, has_velocity_input=True)
    assert ev["zero_feedforward_model"] == "determined", ev["per_axis"]
    assert all(v >= UNEXPLAINED_MIN for v in ev["per_axis"].values())
    assert problem(ev) is None
    for s in segs:  # alone, each flight's velocity is a filter of its own position
        assert max(ev["segments"][s.name]["unexplained_own"]) < 0.02


def test_a_flight_without_feedforward_determines_it_directly():
    steps = _flight(5)
    steps = dataclasses.replace(steps, name="steps", u=np.hstack([steps.u[:, :3], np.zeros((steps.u.shape[0], 3))]))
    ev = evidence([_flight(0), steps], has_velocity_input=True)
    assert ev["zero_feedforward_model"] == "determined" and ev["flights_that_give_it"][0] == "steps"
    assert evidence([steps], has_velocity_input=False)["zero_feedforward_model"] == "direct"
    assert evidence([], has_velocity_input=False)["zero_feedforward_model"] == "direct"


def test_feedforward_flights_and_a_position_only_model_are_not_the_governors_regime():
    ev = evidence([_flight(0, 1.0, 0.08), _flight(1, 0.7)], has_velocity_input=False)
    assert ev["zero_feedforward_model"] == "not identified"
    assert "inputs position,velocity" in problem(ev)
    assert problem(None) is None and problem({}) is None


def test_a_planner_that_feeds_forward_where_it_is_heading_determines_it():
    """A lead (the velocity 0.2 s ahead) is no causal filter of the position: a low-order model
    cannot absorb it, so the flights tell the two responses apart (as N4SID does on them)."""
    from helpers.n4sid_data import ff_segments

    segs = ff_segments(np.random.default_rng(61), n_segments=2, seconds=20.0, lead=20)
    assert evidence(segs, has_velocity_input=True)["zero_feedforward_model"] == "determined"
    lagged = [_flight(0, 1.0, 0.2)]
    assert evidence(lagged, has_velocity_input=True)["zero_feedforward_model"] == "undetermined"


def _bundle_cli(tmp_path, lead, *extra):
    """identify (Python) -> synthesize -> bundle (CLI) on flights of one planner with ``lead``."""
    import contextlib
    import io
    import json
    from pathlib import Path

    from helpers.n4sid_data import ff_dataset, ff_segments
    from sysid.cli import main
    from sysid.identification.identify import identify

    segs = ff_segments(np.random.default_rng(3), n_segments=3, seconds=20.0, lead=lead)
    model = identify([ff_dataset(s, sha) for s, sha in zip(segs, "abc")], order=6, inputs=("position", "velocity"))
    model.save(tmp_path / "model.json")
    fence = Path(__file__).resolve().parents[3] / "pipelines/geofences/paper-1.toml"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(tmp_path / "model.json"), "--geofence", str(fence),
                     "--out", str(tmp_path / "c")]) == 0
    out = tmp_path / "b.json"
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(["bundle", "--model", str(tmp_path / "model.json"), "--certificates", str(tmp_path / "c"),
                   "--out", str(out), *extra])
    return rc, (json.loads(out.read_text()) if out.exists() else None), model


def test_bundle_refuses_an_undetermined_zero_feedforward_model_in_one_line(tmp_path, capsys):
    rc, doc, model = _bundle_cli(tmp_path, lead=0)  # r_v = dr/dt on every flight
    err = capsys.readouterr().err.strip().splitlines()
    assert model.decisions["feedforward"]["zero_feedforward_model"] == "undetermined"
    assert rc == 2 and doc is None and len(err) == 1
    assert "model.json" in err[0] and "--no-feedforward" in err[0] and "--accept-below-thresholds" in err[0]
    rc, doc, _ = _bundle_cli(tmp_path, 0, "--accept-below-thresholds")
    assert rc == 0 and doc["model"]["feedforward"]["overridden"] is True
    assert doc["model"]["feedforward"]["zero_feedforward_model"] == "undetermined"


def test_bundle_of_flights_that_determine_it_says_so(tmp_path):
    rc, doc, _ = _bundle_cli(tmp_path, lead=20)
    ff = doc["model"]["feedforward"]
    assert rc == 0 and ff["zero_feedforward_model"] == "determined" and "overridden" not in ff


def test_identify_says_what_the_flights_give_the_governor(tmp_path):
    from sysid.identification.identify import identify
    from sysid.identification.stage import summary_lines
    from helpers.n4sid_data import ff_dataset, ff_segments

    one_planner = ff_segments(np.random.default_rng(3), n_segments=3, seconds=20.0, lead=0)
    model = identify([ff_dataset(s, sha) for s, sha in zip(one_planner, "abc")], order=6,
                     inputs=("position", "velocity"))
    lines = summary_lines(model, tmp_path)
    assert any("offsets auto" in line for line in lines)
    assert any("not determined" in line and "--no-feedforward" in line for line in lines)
