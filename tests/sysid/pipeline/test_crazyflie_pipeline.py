"""pipelines/crazyflie.toml end to end (issue 23 item 9): flights of two planners kept apart, position
+ velocity inputs, an unseen flight, a 4 m room with a pillar, the governor flown on the identified
model itself and on the Crazyflie-class simulator."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def build():
    """The shipped pipeline as it stands, built, except that validate draws no figures (none is
    looked at here; the figures are tested in tests/sysid/validation/): a third of the build's time;
    nor refits the model set for confidence regions that nothing here reads (tests/sysid/identification);
    nor solves the disturbance bound's linear programs (w: no certificate here is robust, nothing reads
    it; tests/sysid/validation/test_error_bound.py): 3 s of CPU; nor do the scenarios draw their PNGs
    (``plots = false``: the tests read their metrics.json; the plots are tested in
    tests/sysid/closedloop/test_scenario.py): a fifth of the build's CPU.

    Built once per distinct code and input (helpers.build_cache: keyed by every file of sysid and erg,
    the pipeline, its logs and geofences, and the installed distributions): a run after the first on
    unchanged code reads the same build instead of repeating it (45-50 s alone at load 5).  The
    tests only read it."""
    from helpers.build_cache import cached_build

    text = (ROOT / "pipelines/crazyflie.toml").read_text()
    assert text.count("\n[validate]\n") == 1
    text = text.replace("\n[validate]\n", "\n[validate]\nformats = []\nuncertainty = \"none\"\ndisturbance_bound = false\n")
    assert text.count("\n[scenarios]\n") == 1
    text = text.replace("\n[scenarios]\n", "\n[scenarios]\nplots = false\n")

    def run(root):
        (root / "pipelines").mkdir()
        (root / "data").symlink_to(ROOT / "data")
        (root / "pipelines" / "geofences").symlink_to(ROOT / "pipelines" / "geofences")
        pipeline = root / "pipelines" / "crazyflie.toml"
        pipeline.write_text(text)
        with contextlib.redirect_stdout(io.StringIO()):
            assert main(["run", str(pipeline), "--build-dir", str(root / "build"), "-q"]) == 0

    inputs = [("pipelines/crazyflie.toml", text.encode())]
    inputs += [(str(p.relative_to(ROOT)), p) for d in ("data", "pipelines/geofences")
               for p in sorted((ROOT / d).iterdir()) if p.is_file()]
    return cached_build("crazyflie-pipeline", inputs, run) / "build" / "crazyflie"


def test_the_sample_flights_look_like_real_ones(build):
    """The identity baseline of the unseen flight sits where real Crazyflie flights put it (85-90 % on
    x and y), and the mocap lost the body on fast edges without cutting the flights."""
    metrics = json.loads((build / "validate/report/metrics.json").read_text())
    assert metrics["evaluated_on"] == "unseen"  # both flights train (holdout none); cf-03 validates
    ident = metrics["baselines"]["identity"]
    assert 85.0 <= ident["x"] <= 90.0 and 85.0 <= ident["y"] <= 90.0, ident
    model = json.loads((build / "identify/model/model.json").read_text())
    missing = model["decisions"]["missing_outputs"]
    assert missing["missing_fraction"] > 0.02 and len(missing["segments"]) == 2


def test_model_beats_the_identity_baseline_on_the_unseen_flight_and_passes_its_gate(build):
    model = json.loads((build / "identify/model/model.json").read_text())
    assert model["inputs"] == ["ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz"]
    assert model["decisions"]["feedforward"]["zero_feedforward_model"] == "determined"
    metrics = json.loads((build / "validate/report/metrics.json").read_text())
    fit, ident = metrics["fit_percent"], metrics["baselines"]["identity"]
    assert fit["x"] >= ident["x"] + 5 and fit["y"] >= ident["y"] + 5 and fit["z"] >= ident["z"], (fit, ident)
    bundle = json.loads((build / "bundle/room/bundle.json").read_text())
    assert bundle["validation"]["verdict"]["status"] in ("green", "amber")
    assert "overridden" not in bundle["validation"]["verdict"]
    ff = bundle["model"]["feedforward"]
    assert ff["velocity"] == "zero" and ff["zero_feedforward_model"] == "determined" and "overridden" not in ff
    assert len(ff["flights_that_give_it"]) == 2
    # what validation measured of the model's error on the unseen flight travels with the bundle
    rob = bundle["validation"]["robustness"]
    bound = metrics["error_bound"]
    for a in "xyz":
        assert rob["error_bound"][a]["max_abs_error"] == bound[a]["max_abs_error"] > 0
        assert rob["error_bound"][a]["p99_abs_error"] <= rob["error_bound"][a]["max_abs_error"]
    assert "mm of the model's simulation" in rob["claim"]
    from helpers.schema import SCHEMA, conforms

    assert conforms(bundle, json.loads(SCHEMA.read_text())) == []


@pytest.mark.parametrize("scenario", ["across", "across-sim"])
def test_the_governor_flies_the_room_on_the_model_and_on_the_simulator(build, scenario):
    import erg

    bundle = erg.load_bundle(build / "bundle/room/bundle.json")
    assert bundle.B.shape[1] == 3 and len(bundle.raw["certificates"]) == 7
    run = json.loads((build / f"scenarios/{scenario}/run/metrics.json").read_text())
    assert run["plant"]["plant"] == ("model" if scenario == "across" else "simulator")
    assert run["start"] == [-1.0, -1.0, -1.0]
    assert run["violation_steps"] == 0
    # on its own model the governor never holds; on the simulator (latency, a mocap that freezes and
    # drops out) it may hold a few frames, never at rest for long
    assert run["held_steps"] == 0 if scenario == "across" else run["held_steps"] <= 0.01 * run["frames"]
    assert min(run["min_margin"].values()) >= 0.0
    for r in run["requests"]:  # every requested point reached, the first one around the pillar
        assert r["error_at_end"] < 0.05, r
