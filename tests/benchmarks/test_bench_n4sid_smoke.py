"""Smoke test of benchmarks/bench_n4sid.py at a tiny N (the real run is `python -m benchmarks.bench_n4sid`)."""

from __future__ import annotations

import json

from benchmarks.bench_n4sid import benchmark, table


def test_benchmark_runs_tools_in_capped_subprocesses(tmp_path):
    out = tmp_path / "n4sid.json"
    doc = benchmark(sizes=[1500], tools=["ours", "slicot-fast", "slicot"], horizon=8, mem_gb=2.0, timeout=120, out=out,
                    verbose=False)
    saved = json.loads(out.read_text())
    assert saved["results"] == doc["results"]
    rows = {r["tool"]: r for r in doc["results"]}
    ours = rows["ours"]
    assert ours["status"] == "ok", ours
    assert ours["wall_s"] > 0 and ours["peak_rss_mb"] > 0
    assert 0 <= ours["eig_error"] < 0.5 and 50 < ours["fit"] <= 100
    # a peer either ran or is reported as a failure with its reason, never silently dropped
    for peer in ("slicot-fast", "slicot"):
        assert rows[peer]["status"] == "ok" or rows[peer]["reason"]
    # SLICOT's two routes identify the same A from the same kind of R
    if rows["slicot-fast"]["status"] == rows["slicot"]["status"] == "ok":
        assert abs(rows["slicot-fast"]["eig_error"] - rows["slicot"]["eig_error"]) < 1e-6 + 0.05 * rows["slicot"]["eig_error"]
    assert ours["peak_rss_mb"] >= ours["baseline_rss_mb"] > 0
    text = table(doc)
    assert "ours" in text and "slicot-fast" in text


def test_failed_tool_is_reported_not_raised(tmp_path):
    doc = benchmark(sizes=[300, 600], tools=["ours"], horizon=8, mem_gb=0.05, timeout=60, out=None, verbose=False)
    first, second = doc["results"]
    assert first["status"] == "failed" and first["reason"]
    assert second["status"] == "failed" and "not run" in second["reason"]


def test_eigenvalue_error_over_seeds_and_ours_without_offset_is_slicots_a():
    import importlib.util

    from benchmarks.bench_n4sid import eig_error_over_seeds

    tools = ["ours", "ours-none"] + (["slicot-fast"] if importlib.util.find_spec("ctrlsys") else [])
    out = eig_error_over_seeds([1500], tools, 3, horizon=8, verbose=False)["1500"]
    for t in tools:
        errs = out[t]["eig_error"]
        assert len(errs) == 3 and out[t]["eig_error_median"] == sorted(errs)[1]
        assert abs(out[t]["eig_error_mean"] - sum(errs) / 3) <= 1e-15 * max(errs)
        assert 0 <= min(errs) and max(errs) < 0.5
    if "slicot-fast" in tools:
        # without an output offset ours is the MOESP of SLICOT's R: the same A (to rounding) on every record
        for a, b in zip(out["ours-none"]["eig_error"], out["slicot-fast"]["eig_error"]):
            assert abs(a - b) <= 1e-6 * b
