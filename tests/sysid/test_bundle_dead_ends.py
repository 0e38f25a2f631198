"""No dead ends between a model and a bundle (issue 23 item 4): a refusal names the fix."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_a_one_state_per_axis_model_is_refused_naming_the_order_to_identify(tmp_path, capsys):
    # what order auto picked on x and y of a real Crazyflie: one state (position) per axis
    model = tmp_path / "model.json"
    model.write_text(json.dumps({"dt": 0.01, "continuous": {"A": (-2.0 * np.eye(3)).tolist(),
                                                            "B": (2.0 * np.eye(3)).tolist(),
                                                            "C": np.eye(3).tolist(), "D": np.zeros((3, 3)).tolist()}}))
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(model), "--geofence", str(ROOT / "pipelines/geofences/paper-1.toml"),
                     "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    rc = main(["bundle", "--model", str(model), "--certificates", str(tmp_path / "c"), "--out", str(tmp_path / "b.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and not (tmp_path / "b.json").exists()
    assert "at least 2 states per axis" in err[0] and "order = 6" in err[0]
