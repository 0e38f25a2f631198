"""Fleet identification on a real dask LocalCluster (2 worker processes, shared by the session), issue 16.

A small simulated fleet (4 vehicles x 3 short flights, veh-03 with the degraded motor,
sysid.sim.fleet; the run's shared one, tests/helpers/fleet_data.py): merged identification over
the cluster equals the in-process merge, the degraded vehicle is the outlier, a worker killed
mid-run is recovered by Dask, and a bad log is reported by its name.  The in-process references
(the fleet fit, the merged fit of all 12 logs) are computed once for the module, and each process
(this one, each worker) ingests a log once for the merges (:func:`helpers.fleet_data.read_once`)."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

from helpers.fleet_data import logs_by_vehicle, read_once, shared_fleet
from sysid.errors import InputError
from sysid.identification import merged as M
from sysid.validation import fleet as F

OPTS = {"order": 6, "horizon": 20}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    out, manifest = shared_fleet(tmp_path_factory)
    return out, manifest, logs_by_vehicle(out)


@pytest.fixture(scope="module")
def local_fleet(fleet):
    """The in-process fleet fit (per-vehicle models, fleet model), merged 3 at a time."""
    _, _, by = fleet
    return M.fit_fleet_local(by, OPTS, split_every=3, load=_load)


@pytest.fixture(scope="module")
def local_merged(fleet):
    """The in-process merged fit of all 12 logs (one model), with its log order."""
    _, _, by = fleet
    paths = [p for v in sorted(by) for p in by[v]]
    return paths, M.fit_merged(paths, OPTS, load=_load)


_load = read_once
"""The merges' ``load`` in this process and on the workers: each log ingested once per process for the
module's tests (what they claim is about the merges, not the reading); test_worker_killed_mid_run_is_recovered
and test_bad_log_is_reported_by_name read on the workers with the library's own."""


@pytest.fixture(scope="module")
def client(dask_cluster):
    """A client of the session's LocalCluster (2 worker processes, tests/conftest.py)."""
    from distributed import Client

    c = Client(dask_cluster)
    c.wait_for_workers(2, timeout=60)
    yield c
    c.close()


def _markov(est, k=30):
    A, B, C = est.A_, est.B_, est.C_
    out, X = [], B
    for _ in range(k):
        out.append(C @ X)
        X = A @ X
    return np.array(out)


def _same(a, b, tol=1e-10):
    ea, eb = np.sort_complex(np.linalg.eigvals(a.A_)), np.sort_complex(np.linalg.eigvals(b.A_))
    ma, mb = _markov(a), _markov(b)
    return (np.max(np.abs(ea - eb) / np.abs(ea)) < tol and np.max(np.abs(ma - mb)) < tol * np.max(np.abs(ma))
            and np.allclose(a.model_.y0, b.model_.y0, rtol=tol, atol=tol))


def test_fleet_layout_and_metadata(fleet):
    out, manifest, by = fleet
    assert sorted(by) == ["veh-00", "veh-01", "veh-02", "veh-03"]
    assert all(len(p) == 3 for p in by.values())
    assert manifest["degraded"] == "veh-03" and manifest["vehicles"]["veh-03"]["degraded"]
    for vid, paths in by.items():
        assert all(os.path.basename(os.path.dirname(p)) == vid for p in paths)  # id in the path and the log
    on_disk = json.loads((out / "fleet-manifest.json").read_text())
    assert on_disk["vehicles"]["veh-01"]["logs"] == ["veh-01/flight-01.mcap", "veh-01/flight-02.mcap",
                                                     "veh-01/flight-03.mcap"]
    nominal, tired = manifest["vehicles"]["veh-00"]["plant"], manifest["vehicles"]["veh-03"]["plant"]
    assert tired["kp"][0] < nominal["kp"][0] and tired["attitude_tau"] > nominal["attitude_tau"]


def test_cluster_equals_local_and_finds_the_degraded_vehicle(fleet, local_fleet, client, tmp_path):
    _, _, by = fleet
    models_d, fleet_d = M.fit_fleet_dask(client, by, OPTS, split_every=2, load=_load)
    models_l, fleet_l = local_fleet
    assert _same(fleet_d, fleet_l)
    for v in by:
        assert _same(models_d[v], models_l[v]), v
    fits = {v: F.fit_on(models_d[v].model_, _load(by[v][-1])) for v in by}
    doc = F.fleet_statistics({v: m.model_ for v, m in models_d.items()}, fleet_d.model_, fits,
                             flights={v: len(p) for v, p in by.items()})
    assert doc["outliers"] == ["veh-03"]
    tired, others = doc["vehicles"]["veh-03"], [doc["vehicles"][v] for v in ("veh-00", "veh-01", "veh-02")]
    # the tired motor shows as a slower dominant pole on every axis
    for a in ("x", "y", "z"):
        assert tired["dominant_pole"][a][0] > max(o["dominant_pole"][a][0] for o in others)
    assert all(o["distance"] <= doc["statistic"]["threshold"] for o in others)
    F.write_fleet_json(tmp_path / "fleet.json", doc)
    F.write_fleet_report(tmp_path / "report.html", doc)
    assert json.loads((tmp_path / "fleet.json").read_text())["outliers"] == ["veh-03"]
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 4 and "veh-03" in page
    assert sorted(os.listdir(tmp_path)) == ["fleet.json", "report.html"]  # no temporaries left


def test_worker_killed_mid_run_is_recovered(local_merged, client):
    paths, local = local_merged
    pids = client.run(os.getpid)
    victim = sorted(pids)[0]
    killed = {}

    def kill_when_busy():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            busy = client.processing()
            if busy.get(victim):
                os.kill(pids[victim], signal.SIGKILL)
                killed["pending"] = sum(len(v) for v in busy.values())
                return
            time.sleep(0.01)

    t = threading.Thread(target=kill_when_busy)
    t.start()
    result = M.fit_dask(client, paths, OPTS, split_every=2)
    t.join()
    assert killed.get("pending", 0) >= 1  # the worker died while it held work
    assert _same(result, local)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it


def test_bad_log_is_reported_by_name(fleet, client, tmp_path):
    _, _, by = fleet
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n this is not a log")
    with pytest.raises(InputError, match="broken.mcap"):
        M.fit_dask(client, [by["veh-00"][0], str(bad)], OPTS)


def test_batches_are_contiguous_ordered_and_never_empty():
    items = list(range(7))
    assert M.batches(items, 3) == [[0, 1, 2], [3, 4], [5, 6]]
    assert M.batches(items, 20) == [[k] for k in items]
    assert M.batches(items, 1) == [items]


def test_a_batch_merged_on_its_worker_equals_the_logs_merged_one_by_one(fleet):
    _, _, by = fleet
    pairs = [(v, p) for v in sorted(by) for p in by[v]]
    one_by_one = [M.log_contribution(p, OPTS, load=_load) for _, p in pairs]
    reference = M.merge(one_by_one)
    for n in (1, 2, 5):
        pieces = [c for g in M.batches(pairs, n)
                  for c in M.hankel_batch(g, OPTS, split_every=2, load=_load).values()]
        batched = M.merge(pieces)
        assert batched.segments == reference.segments and batched.windows == reference.windows
        assert batched.samples == reference.samples and batched.logs == len(pairs)
        for Rb, Rr in zip(batched.factors, reference.factors):  # R is unique up to its rows' signs
            G = Rr.T @ Rr
            assert np.max(np.abs(Rb.T @ Rb - G)) < 1e-10 * np.max(np.abs(G))


def test_batched_cluster_fit_equals_one_by_one_and_sends_a_factor_per_batch(fleet, local_fleet, local_merged,
                                                                             client):
    _, _, by = fleet
    models_l, fleet_l = local_fleet
    for n in (1, 3, 12):
        models_d, fleet_d = M.fit_fleet_dask(client, by, OPTS, n_batches=n, load=_load)
        assert _same(fleet_d, fleet_l), n
        assert all(_same(models_d[v], models_l[v]) for v in by), n
        assert fleet_d.model_.decisions["merged"]["logs"] == 12
    pairs = [(v, p) for v in sorted(by) for p in by[v]]
    futs = [client.submit(M.hankel_batch, g, OPTS, load=_load, pure=False) for g in M.batches(pairs, 2)]
    sent = client.gather(futs)
    # one merged factor per vehicle of each batch travels, not one per log
    assert [sorted(r) for r in sent] == [["veh-00", "veh-01"], ["veh-02", "veh-03"]]
    assert [r[v].logs for r in sent for v in sorted(r)] == [3, 3, 3, 3]
    paths, merged = local_merged
    assert paths == [p for _, p in pairs]
    single = M.fit_dask(client, paths, OPTS, n_batches=2, load=_load)
    assert _same(single, merged)


def test_round_two_uses_the_segments_round_one_kept(fleet):
    _, _, by = fleet
    pairs = [(v, p) for v in ("veh-00", "veh-01") for p in by[v]]
    reads = []

    def counting(src, inputs):
        reads.append(src)
        return _load(src, inputs)

    opts = M.estimator(OPTS).get_params()
    res = M.hankel_batch(pairs, opts, load=counting, keep="probe")
    stage = {v: M.subspace_step(res[v], opts).request for v in res}
    kept = M.bdx0_batch(pairs, stage, load=counting, keep="probe")
    assert reads == [p for _, p in pairs]  # each log read once, in round 1
    again = M.bdx0_batch(pairs, stage, load=counting, keep="probe")  # the batch was dropped after use
    assert len(reads) == 2 * len(pairs)
    for v in stage:
        for a, b in zip(kept[0][v].parts, again[0][v].parts):
            assert np.array_equal(a.H, b.H) and np.array_equal(a.R, b.R)
    for k in range(M.KEPT_BATCHES + 1):  # a bounded number of batches is kept
        M.hankel_batch(pairs[:1], opts, keep=f"bound-{k}", load=_load)
    assert "bound-0" not in M._kept and len(M._kept) == M.KEPT_BATCHES
    M._kept.clear()


def _sent(client) -> int:
    """Bytes the workers have sent so far (to each other and to the client), by dask's own counter."""
    return sum(client.run(lambda dask_worker: int(dask_worker.transfer_outgoing_bytes_total)).values())


async def _stealing(dask_scheduler, on: bool):
    stealing = dask_scheduler.extensions["stealing"]
    await (stealing.start() if on else stealing.stop())


def test_traffic_grows_with_batches_not_with_logs_or_vehicles(fleet, client):
    """Every step runs on the workers: a vehicle whose logs are all in one batch is solved where it
    was read, so only the fleet's per-batch sums (one contribution per batch), the small (A, C)
    requests and the fitted models travel, with 2 or 3 logs a vehicle alike.  Measured without
    work stealing, as the fleet stage's own cluster runs (a stolen task takes its inputs along)."""
    _, _, by = fleet
    one = M.log_contribution(by["veh-00"][0], OPTS, load=_load).nbytes
    sent = {}
    client.run_on_scheduler(_stealing, on=False)
    try:
        for flights in (2, 3):
            sub = {v: p[:flights] for v, p in by.items()}
            before = _sent(client)
            models, fleet_model = M.fit_fleet_dask(client, sub, OPTS, n_batches=2, load=_load)
            sent[flights] = _sent(client) - before
            assert fleet_model.model_.decisions["merged"]["logs"] == 4 * flights
    finally:
        client.run_on_scheduler(_stealing, on=True)
    # fewer than the 4 vehicle factors that crossed to the driver when it solved them (and far fewer than 12 logs')
    assert all(s < 2 * one for s in sent.values()), (sent, one)
    assert abs(sent[3] - sent[2]) < 0.25 * one, (sent, one)


def test_a_stage_carries_no_factor(fleet):
    """Round 1's result per model is small: the merged factors are dropped after the subspace step
    (the final solve reads the singular values only), so a stage that moves between workers, or
    that waits in memory for round 2, costs a few kB, not a Hankel factor."""
    import pickle

    _, _, by = fleet
    opts = M.estimator(OPTS).get_params()
    merged = M.merge([M.log_contribution(p, opts, load=_load) for p in by["veh-00"]])
    stage = M.subspace_step(merged, opts)
    assert stage.merged.factors == [] and merged.factors  # the caller's contribution is left whole
    assert len(pickle.dumps(stage)) < 0.1 * merged.nbytes
    assert _same(M.finish(stage, M.merge_bdx0([M.bdx0_contribution(p, stage.request, load=_load)
                                                for p in by["veh-00"]])),
                 M.fit_merged(by["veh-00"], OPTS, load=_load))


def _quiet_logs(vehicles=2, flights=2):
    """In-memory logs (lists of IOData) of an exact second-order loop with 0.1 um of noise: their Gram
    sums are not safely positive definite."""
    from sysid.data.dataset import IOData
    from sysid.identification.realization import c2d_zoh

    dt = 0.01
    A = np.zeros((6, 6))
    A[:3, 3:], A[3:, :3], A[3:, 3:] = np.eye(3), -np.diag([1.8, 1.6, 1.3]), -np.diag([1.1, 1.0, 1.05])
    B = np.zeros((6, 3))
    B[3:] = np.diag([1.8, 1.6, 1.3])
    Ad, Bd = c2d_zoh(A, B, dt)
    out = {}
    for v in range(vehicles):
        out[f"q{v}"] = []
        for f in range(flights):
            rng = np.random.default_rng(10 * v + f)
            u = np.repeat(rng.uniform(-0.5, 0.5, (7, 3)), 100, axis=0)
            x, y = np.zeros(6), np.empty((u.shape[0], 3))
            for k in range(u.shape[0]):
                y[k] = x[:3]
                x = Ad @ x + Bd @ u[k]
            out[f"q{v}"].append([IOData(f"q{v}-{f}:seg0", u, y + 1e-7 * rng.standard_normal(y.shape), dt)])
    return out


def test_the_cluster_falls_back_to_the_qr_merge_as_the_local_fit_does(client):
    quiet = _quiet_logs()
    opts = {"order": 6, "horizon": 10}
    models_l, fleet_l = M.fit_fleet_local(quiet, opts)
    models_d, fleet_d = M.fit_fleet_dask(client, quiet, opts, n_batches=3)
    for est in (fleet_l, fleet_d, *models_d.values()):
        axes = est.model_.decisions["per_axis"].values()
        assert [a["factorization"] for a in axes] == ["qr"] * 3
        assert all("not safely positive definite" in a["factorization_fallback"] for a in axes)
    assert _same(fleet_d, fleet_l, tol=1e-9)
    assert all(_same(models_d[v], models_l[v], tol=1e-9) for v in quiet)
