"""The fleet benchmark runs end to end at its smoke size and reports consistent figures.

On the run's shared fleet (tests/helpers/fleet_data.py, ``--fleet``: the benchmark takes its first 3
vehicles x 2 flights), not one it simulates itself: the simulation is sysid.sim.fleet's, which the
fleet tests use already; what is smoke-tested here is the three measured phases and their report."""

from __future__ import annotations

import json

from benchmarks import bench_fleet
from helpers.fleet_data import shared_fleet


def test_bench_fleet_smoke(tmp_path, tmp_path_factory):
    fleet, _ = shared_fleet(tmp_path_factory)
    out = tmp_path / "fleet.json"
    assert bench_fleet.main(["--smoke", "--no-stacked-qr", "--fleet", str(fleet), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    s = doc["summary"]
    assert doc["vehicles"] == 3 and doc["flights_per_vehicle"] == 2
    assert set(doc["phases"]) == {"local", "dask", "stacked"}
    assert doc["phases"]["local"]["logs"] == doc["phases"]["dask"]["logs"] == 6
    # the cluster's merge equals the in-process merge, and both the stacked single-process fit
    assert s["dask_equals_local"]["eig_rel"] < 1e-10 and s["dask_equals_local"]["markov_rel"] < 1e-10
    assert s["merged_vs_stacked"]["eig_rel"] < 1e-10 and s["merged_vs_stacked"]["markov_rel"] < 1e-10
    assert len(s["worker_peak_mib"]) == 2 and all(m > 0 for m in s["worker_peak_mib"])
    workers = doc["phases"]["dask"]["workers"].values()
    assert sum(w["outgoing_bytes_total"] for w in workers) > 0  # the factors did travel, through dask
    # every step runs on the workers: less than a factor per log travels (the fleet's per-batch sums, a
    # vehicle split between the batches, the requests and the fitted models)
    assert 0 < s["bytes_sent"] < doc["phases"]["local"]["logs"] * doc["phases"]["local"]["contribution_bytes_per_log"]
    local = doc["phases"]["local"]
    assert local["merged_samples"] == doc["phases"]["stacked"]["samples"]
    assert local["contribution_bytes_per_log"] == sum(h * h * 8 for h in local["hankel_height"])
