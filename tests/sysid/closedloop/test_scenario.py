"""The paper's scenarios in closed loop on the nonlinear simulator (Kalman filter + governor)."""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D

from sysid.cli import main
from sysid.deploy.inprocess import PAPER_CYLINDER, PAPER_WALL, certified_bundle
from sysid.closedloop.governed import closest_admissible, run_scenario, scenario_metrics
from sysid.ownership import RECORD

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def bundle():
    # The seed paper's appendix model (tests/helpers/paper.py) with the paper's wall and pipe.
    return certified_bundle(PAPER_A, PAPER_B, PAPER_C, PAPER_D, walls=[PAPER_WALL], cylinders=[PAPER_CYLINDER])


@pytest.fixture(scope="module")
def scenario_1(bundle):
    return run_scenario(bundle, "paper-1", seed=1)


@pytest.fixture(scope="module")
def scenario_2(tmp_path_factory):
    """Scenario 2 flown by ``sysid scenario`` on the shipped paper appendix model.json, certified by
    ``sysid synthesize`` for the paper's Scenario 2 geofence (net and pipe) and bundled by ``sysid bundle``:
    ``(output directory, its metrics.json, what the commands printed, the temporary directory)``."""
    root = tmp_path_factory.mktemp("cli")
    model, fence = ROOT / "pipelines/models/paper-appendix.json", ROOT / "pipelines/geofences/paper-2.toml"
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["synthesize", str(model), "--geofence", str(fence), "--out", str(root / "certs")]) == 0
        assert main(["bundle", "--model", str(model), "--certificates", str(root / "certs"),
                     "--out", str(root / "bundle.json")]) == 0
        assert main(["scenario", str(root / "bundle.json"), "--scenario", "paper-2", "--out", str(root / "s2"),
                     "--seed", "2"]) == 0
    return root / "s2", json.loads((root / "s2" / "metrics.json").read_text()), printed.getvalue(), root


def test_closest_admissible_point_hand_computed(bundle):
    # (-1, -1, -1.2) is at signed distance -1/sqrt(2) from px + py + 1 = 0; moved along
    # c_hat = (1, 1)/sqrt(2) to distance delta = 0.4: + (0.4 + 1/sqrt(2)) c_hat -> -0.21716 each.
    q = closest_admissible([-1.0, -1.0, -1.2], bundle, 0.4)
    np.testing.assert_allclose(q, [-1 + (0.4 + 1 / math.sqrt(2)) / math.sqrt(2)] * 2 + [-1.2], atol=1e-12)
    # The Scenario 2 request is admissible with offset: unchanged.
    np.testing.assert_allclose(closest_admissible([-1.0, 1.2, -0.9], bundle, 0.4), [-1.0, 1.2, -0.9])


def test_scenario_1_reaches_then_stops_at_the_wall(scenario_1):
    r = scenario_1
    # Second request (-0.5, 0.5, -1.2) held from 12 s to 24 s: reached.
    k = np.searchsorted(r.t, 24.0) - 1
    assert np.linalg.norm(r.p[k] - [-0.5, 0.5, -1.2]) < 0.05
    # Third request beyond the wall: stops within 5 cm of the admissible point at offset delta.
    m = r.metrics
    assert m["final_error"] < 0.05
    assert m["settle_time"] is not None and m["settle_time"] < 12.0
    # Never crosses px + py + 1 >= 0 (true position).
    assert set(m["min_margin"]) == {"wall"}
    assert m["min_margin"]["wall"] > 0.0
    assert np.all(r.p[:, 0] + r.p[:, 1] + 1 > 0)
    assert set(r.status) == {"ok"}


def test_scenario_2_goes_around_the_pipe(scenario_2):
    _, m, _, _ = scenario_2
    assert m["min_margin"]["pipe"] > 0.0  # never inside radius + 0 m
    assert m["min_margin"]["net"] > 0.0
    assert m["final_error"] < 0.05
    np.testing.assert_allclose(m["final_position"], [-1.0, 1.2, -0.9], atol=0.05)
    # Going around: the straight line from take-off to the request passes 7.7 cm from the pipe's
    # axis (inside radius + delta), the governed path keeps farther than the pipe's influence band
    # (the pipe's margin is the true position's distance to the axis less the radius, 0.045 m).
    assert m["min_margin"]["pipe"] > 0.2


def test_scenario_metrics_settle_time_hand_computed():
    # p reaches the target at t = 3 and stays: settle = 3 - 1 (last request at 1 s)
    t = np.arange(6.0)
    p = np.array([[1, 0, 0], [1, 0, 0], [0.5, 0, 0], [0.01, 0, 0], [0, 0, 0], [0, 0, 0.02]], dtype=float)
    m = scenario_metrics(t, p, np.ones((6, 1)), ("w",), np.zeros(3), 1.0)
    assert m["settle_time"] == 2.0 and m["final_error"] == pytest.approx(0.02)
    assert m["min_margin"] == {"w": 1.0}
    # Not settled at the end: None
    m = scenario_metrics(t, p + [1, 0, 0], np.ones((6, 1)), ("w",), np.zeros(3), 1.0)
    assert m["settle_time"] is None


def test_cli_bad_bundle_is_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bundle.json"
    bad.write_text("{not json")
    out = tmp_path / "out"
    assert main(["scenario", str(bad), "--scenario", "paper-1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err
    assert not out.exists()
    assert main(["scenario", str(tmp_path / "missing.json"), "--scenario", "paper-2", "--out", str(out)]) == 2
    assert not out.exists()


def test_cli_end_to_end_on_a_pipeline_bundle(scenario_2):
    # The shipped paper appendix model.json, certified by `sysid synthesize` for the paper's
    # Scenario 2 geofence and bundled by `sysid bundle`, flown by `sysid scenario` (the fixture).
    out, metrics, printed, root = scenario_2
    assert "paper-2: min margin" in printed
    assert set(metrics["min_margin"]) == {"net", "pipe"}
    assert min(metrics["min_margin"].values()) > 0
    assert metrics["final_error"] < 0.05 and metrics["settle_time"] is not None
    assert sorted(p.name for p in out.iterdir()) == [RECORD, "margin.png", "metrics.json", "time_series.png",
                                                     "top_view.png"]
    for name in ("top_view.png", "time_series.png", "margin.png"):  # sysid.closedloop.plots.write_plots
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in root.iterdir() if p.name.startswith(".s2")]


def test_plots_off_writes_metrics_only_in_python_too(scenario_2, tmp_path):
    # (on, the default: the three PNGs of test_cli_end_to_end_on_a_pipeline_bundle)
    import sysid

    out = tmp_path / "fly"
    result = sysid.scenario(scenario_2[3] / "bundle.json", "mine", out=out, requests=[[-0.5, 0.5, -1.0, 0.5]],
                            plots=False)  # 0.5 s
    assert sorted(p.name for p in out.iterdir()) == [RECORD, "metrics.json"]
    assert json.loads((out / "metrics.json").read_text())["frames"] == result.metrics["frames"] > 0


def test_scenario_1_on_a_bundle_identified_from_simulated_step_logs(tmp_path, capsys):
    # The whole chain: the simulated identification flight (the shipped data/flight-01.mcap, what
    # `sysid simulate --scenario paper-steps --seed 1` writes: tests/sysid/data/test_sample_data.py) ->
    # ingest -> identify (N4SID) -> synthesize -> bundle -> scenario, all through the CLI.
    fence = ROOT / "pipelines/geofences/paper-1.toml"
    log, ds, model = ROOT / "data/flight-01.mcap", tmp_path / "ds", tmp_path / "model"
    assert main(["ingest", str(log), "--out", str(ds)]) == 0
    assert main(["identify", str(ds), "--out", str(model), "--structure", "decoupled", "--order", "auto",
                 "--holdout", "none"]) == 0
    assert main(["synthesize", str(model), "--geofence", str(fence), "--out", str(tmp_path / "c")]) == 0
    bundle = tmp_path / "bundle.json"
    assert main(["bundle", "--model", str(model), "--certificates", str(tmp_path / "c"), "--out", str(bundle)]) == 0
    out = tmp_path / "s1"
    assert main(["scenario", str(bundle), "--scenario", "paper-1", "--out", str(out), "--no-plots"]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == [RECORD, "metrics.json"]  # no figures asked for
    m = json.loads((out / "metrics.json").read_text())
    assert m["min_margin"]["net"] > 0.0
    assert m["final_error"] < 0.05
    np.testing.assert_allclose(m["target"], [-0.21716, -0.21716, -1.2], atol=1e-5)


def test_with_geofence_certificates_are_valid(bundle):
    from erg.bundle import Cylinder, Wall
    from sysid.deploy.inprocess import with_geofence

    walls = [Wall("a", np.array([0.0, 1.0, 0.2]), 2.0)]
    cyls = [Cylinder("b", np.array([1.0, 1.0]), 0.1)]
    b = with_geofence(bundle, walls, cyls)
    assert [c.name for c in b.certificates] == ["a", "b"] and [c.kind for c in b.certificates] == ["wall", "cylinder"]
    A, C = bundle.A, bundle.C
    c_hat = np.array([0.0, 1.0, 0.2]) / np.linalg.norm([0.0, 1.0, 0.2])
    for cert, G in zip(b.certificates, [(C.T @ c_hat)[None, :], C[:2]]):
        P = cert.P
        assert np.linalg.eigvalsh(A.T @ P + P @ A).max() <= 1e-9       # Lyapunov decrease
        assert np.linalg.eigvalsh(P - G.T @ G).min() >= -1e-9           # covers the constraint normal(s)
    assert b.kappa == bundle.kappa and b.walls == tuple(walls)
