"""Smoke test of benchmarks/bench_search.py on a short record (the real run is
`python -m benchmarks.bench_search`: 1,000,000 samples and the delay search on four flights)."""

from __future__ import annotations

import json

from benchmarks.bench_search import benchmark


def test_order_auto_and_the_order_it_chose_are_timed_in_their_own_processes(tmp_path):
    out = tmp_path / "search.json"
    doc = benchmark("order", out, samples=20_000, repeat=2)
    assert json.loads(out.read_text()) == doc
    auto, given = doc["results"]
    assert auto["option"] == "auto" and json.loads(given["option"]) == auto["order"] == given["order"]
    assert set(auto["order"]) == {"x", "y", "z"}
    for row in (auto, given):
        assert row["wall_s"] > 0 and row["cpu_s"] > 0 and row["peak_rss_mb"] > 0
    assert doc["ratios"]["order"]["auto_over_given_wall"] == auto["wall_s"] / given["wall_s"]
    assert doc["order_samples"] == 20_000 and doc["code"]["revision"]
    for row in (auto, given):  # the least CPU time of the two runs is the one kept
        assert len(row["runs"]) == 2 and row["cpu_s"] == min(r["cpu_s"] for r in row["runs"])
    assert isinstance(doc["code"]["modified"], list)
