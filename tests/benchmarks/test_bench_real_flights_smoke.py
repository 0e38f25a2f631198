"""Smoke test of benchmarks/bench_real_flights.py on short (10 s) Crazyflie-class flights (the real run is
``python -m benchmarks.bench_real_flights``): simulated cf-* flights, ingested with their velocity
feed-forward and frozen frames, identified with position + velocity inputs, validated on an unseen flight."""

from __future__ import annotations

import json

from benchmarks.bench_real_flights import main


def test_quick_run_identifies_crazyflie_flights_end_to_end(tmp_path, capsys):
    out = tmp_path / "real_flights.json"
    assert main(["--quick", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["complete"] is True and len(doc["results"]) == 1
    row = doc["results"][0]
    assert row["inputs"] == ["position", "velocity"] and row["freeze_handling"] is True
    assert row["stable"] and row["states"] == 6
    for a in "xyz":
        assert row["holdout_fit"][a] > 90.0
    # the unseen flight: the model beats "position = reference" on every axis
    for a in "xyz":
        assert row["unseen_fit"][a] > row["unseen_identity"][a]
    assert "held-out fit" in capsys.readouterr().out
