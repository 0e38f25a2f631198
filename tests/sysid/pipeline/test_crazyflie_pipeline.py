"""pipelines/crazyflie.toml end to end: position + velocity inputs, an unseen flight, certificates, a flown scenario."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    root = tmp_path_factory.mktemp("cf")
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["run", str(ROOT / "pipelines/crazyflie.toml"), "--build-dir", str(root), "-q"]) == 0
    return root / "crazyflie"


def test_model_has_velocity_inputs_and_beats_the_identity_baseline_on_unseen_flights(build):
    model = json.loads((build / "identify/model/model.json").read_text())
    assert model["inputs"] == ["ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz"]
    metrics = json.loads((build / "validate/report/metrics.json").read_text())
    for role in ("held-out", "unseen"):
        fit = metrics["by_role"][role]["fit_percent"]
        ident = metrics["by_role"][role]["baselines"]["identity"]
        assert fit["x"] >= ident["x"] + 5 and fit["y"] >= ident["y"] + 5 and fit["z"] >= ident["z"], (role, fit, ident)


def test_bundle_sends_zero_feedforward_and_the_scenario_keeps_every_margin(build):
    import erg

    bundle = erg.load_bundle(build / "bundle/paper-2/bundle.json")
    model = bundle.raw["model"]
    assert bundle.B.shape[1] == 3 and model["inputs"] == ["ref_x", "ref_y", "ref_z"]
    assert model["identified_inputs"][3:] == ["ref_vx", "ref_vy", "ref_vz"] and model["feedforward"]["velocity"] == "zero"
    run = json.loads((build / "scenarios/paper-2/run/metrics.json").read_text())
    assert min(run["min_margin"].values()) >= 0.0
    assert run["settle_time"] is not None and run["final_error"] < 0.05
