"""The fleet benchmark runs end to end at its smoke size and reports consistent figures.

On the run's shared fleet (tests/helpers/fleet_data.py, ``--fleet``: the benchmark takes its first 3
vehicles x 2 flights), not one it simulates itself: the simulation is sysid.sim.fleet's, which the
fleet tests use already; what is smoke-tested here is the three measured phases and their report.
The phases run in this process (``--in-process``) and the dask phase on the session's cluster
(``--scheduler``, tests/conftest.py): a subprocess and a cluster per phase cost six interpreters'
imports, several times the smoke fits themselves; one phase goes through its own process as
``make bench`` runs every phase (:func:`test_a_phase_runs_in_its_own_process`)."""

from __future__ import annotations

import json

import pytest

from benchmarks import bench_fleet
from helpers.fleet_data import shared_fleet

SMOKE = ["--smoke", "--no-stacked-qr"]


async def _stealing(dask_scheduler, on: bool):
    stealing = dask_scheduler.extensions["stealing"]
    await (stealing.start() if on else stealing.stop())


@pytest.fixture(scope="module")
def in_process(tmp_path_factory, dask_cluster):
    """The smoke run's document, every phase in this process, the dask phase on the session's cluster
    (its 2 workers up) without work stealing (as the fleet stage's own cluster runs: a stolen task takes
    its inputs along)."""
    from distributed import Client

    fleet, _ = shared_fleet(tmp_path_factory)
    out = tmp_path_factory.mktemp("bench-fleet") / "fleet.json"
    with Client(dask_cluster) as client:
        client.wait_for_workers(2, timeout=60)
        client.run_on_scheduler(_stealing, on=False)
        try:
            rc = bench_fleet.main([*SMOKE, "--fleet", str(fleet), "--in-process", "--scheduler",
                                   dask_cluster.scheduler_address, "--out", str(out)])
        finally:
            client.run_on_scheduler(_stealing, on=True)
    assert rc == 0
    return json.loads(out.read_text())


def test_bench_fleet_smoke(in_process):
    doc = in_process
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
    # vehicle split between the batches, the requests and the fitted models); counted over this fit only
    # (the session's cluster carried other tests' traffic before)
    assert 0 < s["bytes_sent"] < doc["phases"]["local"]["logs"] * doc["phases"]["local"]["contribution_bytes_per_log"]
    assert s["bytes_sent"] <= sum(w["outgoing_bytes_total"] for w in workers)
    local = doc["phases"]["local"]
    assert local["merged_samples"] == doc["phases"]["stacked"]["samples"]
    assert local["contribution_bytes_per_log"] == sum(h * h * 8 for h in local["hankel_height"])


def test_a_phase_runs_in_its_own_process(in_process, tmp_path, tmp_path_factory):
    """``make bench``'s way: the phase in a child process, its result handed back as JSON (the
    stacked phase, the cheapest); the same fit as in this process."""
    fleet, _ = shared_fleet(tmp_path_factory)
    out = tmp_path / "fleet.json"
    assert bench_fleet.main([*SMOKE, "--fleet", str(fleet), "--phases", "stacked", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert set(doc["phases"]) == {"stacked"} and doc["summary"] == {}
    child, here = doc["phases"]["stacked"], in_process["phases"]["stacked"]
    assert child["samples"] == here["samples"] and child["factorization"] == here["factorization"]
    assert child["peak_mib"] > 0 and child["vehicles"] == 3 and child["logs"] == 6
