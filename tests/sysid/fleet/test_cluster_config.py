"""The Dask configuration of the LocalClusters sysid starts (sysid.fleet.stage.local_cluster: the fleet
stage's, the pipeline's dask executor's, and the session's in tests/conftest.py, made the same way).

Their servers monitor themselves at MONITOR_CONFIG's pace (an idle cluster of dask's defaults spends about
5x the CPU), in the scheduler, the nannies and the worker processes, and a worker its nanny restarts after
a crash gets the same configuration: the nanny keeps its own copy (dask's default, a shallow copy of the
global configuration, reverts to dask's defaults when ``dask.config.set`` ends)."""

from __future__ import annotations

import dask
import distributed  # noqa: F401  (its defaults into dask.config)
import pytest

from sysid.fleet.stage import MONITOR_CONFIG

INTERVALS_MS = {"monitor": 5000, "tick": 1000, "memory_monitor": 1000}
"""The periodic callbacks MONITOR_CONFIG paces [ms] (dask's defaults: 500, 20, 100)."""


@pytest.fixture(scope="module")
def client(dask_cluster):
    from distributed import Client

    with Client(dask_cluster) as c:
        c.wait_for_workers(2, timeout=60)
        yield c


def test_the_configuration_differs_from_dasks_defaults():
    """Outside the cluster's making, the process keeps dask's defaults (so the checks below can fail)."""
    for key, value in MONITOR_CONFIG.items():
        assert dask.config.get(key) != value, key


def test_the_worker_processes_run_with_it(client):
    def seen(dask_worker):
        return ({k: dask.config.get(k) for k in [*MONITOR_CONFIG, "distributed.worker.profile.enabled"]},
                {n: pc.callback_time for n, pc in dask_worker.periodic_callbacks.items()})

    for worker, (config, callbacks) in client.run(seen).items():
        assert config == {**MONITOR_CONFIG, "distributed.worker.profile.enabled": False}, worker
        assert {n: callbacks[n] for n in INTERVALS_MS} == INTERVALS_MS, worker
        assert "profile" not in callbacks, worker


def test_the_scheduler_and_the_nannies_run_with_it(dask_cluster):
    assert dask_cluster.scheduler.periodic_callbacks["monitor"].callback_time == INTERVALS_MS["monitor"]
    assert dask_cluster.scheduler.periodic_callbacks["tick"].callback_time == INTERVALS_MS["tick"]
    for nanny in dask_cluster.workers.values():
        assert nanny.periodic_callbacks["memory_monitor"].callback_time == INTERVALS_MS["memory_monitor"]


def test_a_restarted_worker_gets_it_too(dask_cluster):
    """What a nanny hands the worker processes it (re)starts is its own copy, unchanged after the
    cluster was made (a worker killed in another test comes back with it)."""
    assert dask_cluster.workers
    for nanny in dask_cluster.workers.values():
        for key, value in MONITOR_CONFIG.items():
            assert dask.config.get(key, config=nanny.config) == value, key
        assert dask.config.get("distributed.worker.profile.enabled", config=nanny.config) is False
