"""`sysid scenario` with geofences that change in flight: metrics and plots, on the nonlinear simulator."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "pipelines/models/paper-appendix.json"


def _bundle(root, fence):
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(MODEL), "--geofence", str(ROOT / "pipelines/geofences" / fence),
                     "--out", str(root / "certs")]) == 0
        assert main(["bundle", "--model", str(MODEL), "--certificates", str(root / "certs"),
                     "--out", str(root / "bundle.json")]) == 0
    return root / "bundle.json"


@pytest.mark.parametrize("fence, scenario, constraint", [
    ("dynamic.toml", "net-moves", "net (moved)"),
    ("l-room.toml", "l-room", "room"),
])
def test_dynamic_scenario_writes_metrics_and_plots(tmp_path, fence, scenario, constraint):
    bundle = _bundle(tmp_path, fence)
    out = tmp_path / "out"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["scenario", str(bundle), "--scenario", scenario, "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert all(v is None or v >= 0 for v in m["min_margin"].values())  # no constraint in force violated
    assert m["min_margin"][constraint] is not None
    for png in ("top_view.png", "time_series.png", "margin.png"):
        assert (out / png).stat().st_size > 10_000
    if scenario == "net-moves":
        (event,) = m["updates"]
        assert event["status"].startswith("pending")  # the net moved past the drone
        assert m["moved_net_in_force_at"] > event["t"]
    else:
        assert m["cell_switches"] == 1 and m["final_error"] < 0.05


def test_a_bundle_without_families_is_one_line_exit_2(tmp_path):
    from helpers.sysid_bundles import sysid_bundles

    bundle = tmp_path / "bundle.json"  # the appendix model certified for paper-2.toml (no [[family]])
    bundle.write_text(json.dumps(sysid_bundles()["paper"]))
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(["scenario", str(bundle), "--scenario", "pipe-appears", "--out", str(tmp_path / "o")])
    assert code == 2 and "kind = \"cylinder\"" in err.getvalue() and len(err.getvalue().strip().splitlines()) == 1
