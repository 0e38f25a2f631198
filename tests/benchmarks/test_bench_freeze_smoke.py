"""The frozen-frame benchmark runs end to end at a small size and reports consistent figures."""

from __future__ import annotations

import json

from benchmarks import bench_freeze


def test_bench_freeze_smoke(tmp_path, capsys):
    out = tmp_path / "freeze.json"
    assert bench_freeze.main(["--seeds", "2", "--duration", "40", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["freeze_lengths_frames"] == [3, 30] and report["seeds"] == 2
    assert [r["stream"] for r in report["recall"]] == [c[0] for c in bench_freeze.FLIGHT_CONFIGS]
    for r in report["recall"]:
        injected = sum(v["runs"] for v in r["by_length"].values())
        assert injected >= 20  # most lengths appear in two 40 s streams
        assert 0.99 <= r["recall_frames"] <= 1.0 and r["false_positive_frames"] == 0
        found = sum(v["runs_found"] for v in r["by_length"].values())
        assert r["recall_runs"] == found / injected
    fp = {r["stream"]: r for r in report["false_positives"]}
    assert {"noise-1mm", "rest-0.01mm", "hover-20mm-1mm"} <= set(fp)
    for r in fp.values():
        assert r["false_frames"] == 0 and r["false_runs"] == 0 and r["frames_examined"] == 2 * 4000
    printed = capsys.readouterr().out
    assert "recall on injected freezes of 3-30 frames" in printed and f"wrote {out}" in printed
