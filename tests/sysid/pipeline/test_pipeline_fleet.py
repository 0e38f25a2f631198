"""The [fleet] pipeline: per-vehicle models, a fleet model, fleet.json with the drifted vehicle, a report."""

from __future__ import annotations

import json

import pytest

from sysid.cli import main
from sysid.errors import PipelineError
from sysid.pipeline.spec import load_pipeline
from sysid.pipeline.stages import plan


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory):
    from sysid.sim.fleet import write_fleet

    root = tmp_path_factory.mktemp("fleet")
    manifest = write_fleet(root / "fleet", vehicles=4, flights=2, steps=3, quiet=True)
    return root, manifest["degraded"]


def _pipeline(root, fleet: str):
    p = root / "fleet.toml"
    p.write_text('name = "fleet"\n[fleet]\n' + fleet)
    return p


def test_the_fleet_table_is_one_stage_over_every_matched_log(fleet_dir):
    root, _ = fleet_dir
    spec = load_pipeline(_pipeline(root, 'logs = "fleet/*/flight-*.mcap"\norder = 6\n'))
    (stage,) = plan(spec, root / "build")
    assert stage.name == "fleet" and len(stage.file_dep) == 8 and stage.options_object().order == 6
    assert stage.options_object().factorization == "auto"  # the Gram merge


def test_the_factorization_key_reaches_the_merged_fit(fleet_dir, tmp_path):
    """[fleet] factorization (the N4SID option, declared once): 'qr' makes every log ship its QR
    factor; the default ('auto') its Gram matrix, merged by summation."""
    from sysid.fleet.stage import FleetOptions, fleet_logs, run

    root, _ = fleet_dir
    logs = fleet_logs("fleet/*/flight-*.mcap", root)
    for factorization, used in (("qr", "qr"), ("auto", "correlation")):
        options = FleetOptions(logs="fleet/*/flight-*.mcap", factorization=factorization)
        assert options.n4sid_options()["factorization"] == factorization
        out = tmp_path / factorization
        run(logs, out, options)
        for v in ("veh-00", "fleet"):
            model = json.loads((out / "models" / v / "model.json").read_text())
            assert {a["factorization"] for a in model["decisions"]["per_axis"].values()} == {used}


@pytest.mark.parametrize("table, message", [
    ('order = 6\n', "[fleet] must be a table with `logs`"),
    ('logs = "nowhere/*.mcap"\n', "no log matches"),
    ('logs = "fleet/*/flight-*.mcap"\norder = "auto"\n', "[fleet] order: must be given"),
    ('logs = "fleet/*/flight-*.mcap"\nvehicle = "serial"\n', "[fleet] vehicle: must be one of directory, metadata"),
    ('logs = "fleet/*/flight-*.mcap"\nfactorization = "svd"\n', "[fleet] factorization: must be one of auto"),
])
def test_bad_fleet_tables_name_the_key(fleet_dir, table, message):
    root, _ = fleet_dir
    with pytest.raises(PipelineError) as err:
        load_pipeline(_pipeline(root, table))
    assert message in str(err.value)


def test_the_fleet_run_finds_the_degraded_vehicle_and_a_second_run_does_nothing(fleet_dir, capsys):
    root, degraded = fleet_dir
    (root / "room.toml").write_text("[[wall]]\nname = \"net\"\nc = [1.0, 1.0, 0.0]\nd = 1.0\n")
    p = _pipeline(root, 'logs = "fleet/*/flight-*.mcap"\norder = 6\ngeofence = "room.toml"\n')
    build = root / "build"
    assert main(["run", str(p), "--build-dir", str(build), "-q"]) == 0
    out = build / "fleet" / "fleet" / "fleet"
    doc = json.loads((out / "fleet.json").read_text())
    assert doc["outliers"] == [degraded]
    assert set(doc["vehicles"]) == {"veh-00", "veh-01", "veh-02", "veh-03"}
    assert all(doc["vehicles"][v]["fit_percent"]["mean"] > 80 for v in doc["vehicles"])  # held-out flight
    for v in [*doc["vehicles"], "fleet"]:
        assert (out / "models" / v / "model.json").is_file()
    assert "<img" in (out / "report.html").read_text()
    import erg

    for v in doc["vehicles"]:  # each vehicle: its held-out validation and its own certified bundle
        metrics = json.loads((out / "validation" / v / "metrics.json").read_text())
        assert metrics["evaluated_on"].startswith("unseen") and doc["vehicles"][v]["verdict"] in ("green", "amber", "red")
        assert erg.load_bundle(out / "bundles" / v / "bundle.json").walls
    assert (out / "bundles" / "fleet" / "bundle.json").is_file()
    capsys.readouterr()
    assert main(["run", str(p), "--build-dir", str(build)]) == 0
    assert "0 of 1 stage(s) to run" in capsys.readouterr().out


def test_the_fleet_stage_on_its_own_cluster_gives_the_local_result(fleet_dir, tmp_path):
    """[fleet] workers = N: the stage starts a LocalCluster of its own (no worker profiler,
    no work stealing: CLUSTER_CONFIG), fits there and closes it; the models are the in-process ones."""
    import numpy as np

    from sysid.fleet.stage import CLUSTER_CONFIG, FleetOptions, fleet_logs, run

    assert CLUSTER_CONFIG == {"distributed.worker.profile.enabled": False,
                              "distributed.scheduler.work-stealing": False}
    root, degraded = fleet_dir
    logs = fleet_logs("fleet/*/flight-*.mcap", root)
    docs = {n: run(logs, tmp_path / str(n), FleetOptions(logs="fleet/*/flight-*.mcap", workers=n)) for n in (0, 1)}
    assert docs[1]["outliers"] == docs[0]["outliers"] == [degraded]
    for v, local in docs[0]["vehicles"].items():
        np.testing.assert_allclose(docs[1]["vehicles"][v]["dc_gain"]["x"], local["dc_gain"]["x"], rtol=1e-9)


def test_on_a_dask_cluster_the_fleet_stage_gives_the_local_result(fleet_dir, dask_scheduler):
    """`sysid run --executor dask`: the stage runs on a worker and its merges become tasks of the same
    cluster (the session's LocalCluster of 2 worker processes, tests/conftest.py)."""
    import numpy as np

    root, degraded = fleet_dir
    p = _pipeline(root, 'logs = "fleet/*/flight-*.mcap"\norder = 6\n')
    docs = {}
    for executor in ("local", "dask"):
        build = root / f"build-{executor}"
        extra = ["--executor", "dask", "--scheduler", dask_scheduler] if executor == "dask" else []
        assert main(["run", str(p), "--build-dir", str(build), "-q", *extra]) == 0
        docs[executor] = json.loads((build / "fleet" / "fleet" / "fleet" / "fleet.json").read_text())
    assert docs["dask"]["outliers"] == docs["local"]["outliers"] == [degraded]
    for v, local in docs["local"]["vehicles"].items():
        remote = docs["dask"]["vehicles"][v]
        for key in ("dc_gain", "fit_percent"):
            assert remote[key].keys() == local[key].keys()
            np.testing.assert_allclose([remote[key][k] for k in local[key]], list(local[key].values()),
                                       rtol=1e-9, atol=1e-12)
