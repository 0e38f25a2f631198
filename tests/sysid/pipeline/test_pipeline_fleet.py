"""The [fleet] pipeline: per-vehicle models, a fleet model, fleet.json with the drifted vehicle, a report.

The fleet is the run's shared one (tests/helpers/fleet_data.py: 4 vehicles, veh-03 degraded), of
which the pipelines take two flights a vehicle (one to train on, the last held out); one local run of
the stage (:func:`local_build`, made once per test run) is the reference the cluster runs are held to.
Block rows: 20 (the cluster tests' too; the default, 60 at 120 Hz, costs 2.5 times as much and
claims nothing more here).  The report's figures are drawn by the local build only (its page is
checked for them); the other runs of the stage say ``plots = false``."""

from __future__ import annotations

import json

import pytest

from helpers.fleet_data import once, shared_fleet
from sysid.cli import main
from sysid.errors import PipelineError
from sysid.pipeline.spec import load_pipeline
from sysid.pipeline.stages import plan

LOGS = "fleet/*/flight-0[12].mcap"
"""The pipelines' glob: flights 1 and 2 of each vehicle of the shared fleet (8 logs)."""
TABLE = f'logs = "{LOGS}"\norder = 6\nhorizon = 20\n'
ROOM = "[[wall]]\nname = \"net\"\nc = [1.0, 1.0, 0.0]\nd = 1.0\n"


def _project(root, fleet, table: str):
    """``root``: the fleet (a link to the shared one) and ``fleet.toml`` with the [fleet] ``table``."""
    root.mkdir(parents=True, exist_ok=True)
    if not (root / "fleet").exists():
        (root / "fleet").symlink_to(fleet, target_is_directory=True)
    return _pipeline(root, table)


def _pipeline(root, fleet: str):
    p = root / "fleet.toml"
    p.write_text('name = "fleet"\n[fleet]\n' + fleet)
    return p


@pytest.fixture(scope="module")
def fleet_dir(tmp_path_factory):
    fleet, manifest = shared_fleet(tmp_path_factory)
    root = tmp_path_factory.mktemp("fleet")
    (root / "fleet").symlink_to(fleet, target_is_directory=True)
    return root, manifest["degraded"]


@pytest.fixture(scope="module")
def local_build(tmp_path_factory):
    """``sysid run`` of the fleet pipeline with a geofence, locally, once per test run (every xdist
    worker reads the same build): (project root, the stage's output directory, fleet.json)."""
    fleet, _ = shared_fleet(tmp_path_factory)

    def build(root):
        (root / "room.toml").write_text(ROOM)
        p = _project(root, fleet, TABLE + 'geofence = "room.toml"\n')
        if main(["run", str(p), "--build-dir", str(root / "build"), "-q"]) != 0:
            raise RuntimeError(f"the local fleet run in {root} failed")

    root = once(tmp_path_factory, "fleet-pipeline-local", build)
    out = root / "build" / "fleet" / "fleet" / "fleet"
    return root, out, json.loads((out / "fleet.json").read_text())


def test_the_fleet_table_is_one_stage_over_every_matched_log(fleet_dir):
    root, _ = fleet_dir
    spec = load_pipeline(_pipeline(root, f'logs = "{LOGS}"\norder = 6\n'))
    (stage,) = plan(spec, root / "build")
    assert stage.name == "fleet" and len(stage.file_dep) == 8 and stage.options_object().order == 6
    assert stage.options_object().factorization == "auto"  # the Gram merge


def test_the_factorization_key_reaches_the_merged_fit(fleet_dir, local_build, tmp_path):
    """[fleet] factorization (the N4SID option, declared once): 'qr' makes every log ship its QR
    factor; the default ('auto') its Gram matrix, merged by summation.  The default: the local
    build's models (its table has no factorization key); 'qr': the stage on one flight of each of two
    vehicles, none held out (the streaming QR costs more than the Gram matrix; what is checked is
    what the fits were given, as each model's decisions record it)."""
    from sysid.fleet.stage import FleetOptions, fleet_logs, run

    root, _ = fleet_dir
    _, reference, _ = local_build
    logs = fleet_logs("fleet/veh-0[01]/flight-01.mcap", root)
    assert len(logs) == 2
    for factorization, used in (("qr", "qr"), ("auto", "correlation")):
        options = FleetOptions(logs=LOGS, factorization=factorization, horizon=20, holdout="none", plots=False)
        assert options.n4sid_options()["factorization"] == factorization
        if factorization == "qr":
            out = tmp_path / factorization
            run(logs, out, options)
        else:
            out = reference
        for v in ("veh-00", "fleet"):
            model = json.loads((out / "models" / v / "model.json").read_text())
            assert {a["factorization"] for a in model["decisions"]["per_axis"].values()} == {used}


def test_the_in_process_fit_reads_a_log_once_within_its_budget():
    """The stage's ``load`` for the in-process merges keeps what it read for round 2 while the kept
    samples fit its budget; a log beyond it is read again (memory stays bounded)."""
    import numpy as np

    from sysid.data.dataset import IOData
    from sysid.fleet.stage import _ReadOnce

    reads = []

    def read(source, inputs):
        reads.append(source)
        return [IOData(f"{source}:seg0", np.zeros((100, 3)), np.ones((100, 3)), 0.01)]

    load = _ReadOnce(budget=2 * 100 * 3 * 8 * 2, read=read)  # room for two logs' u and y
    for _ in range(2):  # the two rounds
        segs = [load(s, ("position",)) for s in ("a", "b", "c")]
    assert reads == ["a", "b", "c", "c"] and load.nbytes == 2 * 4800
    assert load("a", ("position",)) is load.kept[("a", ("position",))] and segs[2][0].name == "c:seg0"
    load("a", ("position", "velocity"))  # other inputs: another read
    assert reads[-1] == "a" and len(reads) == 5


@pytest.mark.parametrize("table, message", [
    ('order = 6\n', "[fleet] must be a table with `logs`"),
    ('logs = "nowhere/*.mcap"\n', "no log matches"),
    (f'logs = "{LOGS}"\norder = "auto"\n', "[fleet] order: must be given"),
    (f'logs = "{LOGS}"\nvehicle = "serial"\n', "[fleet] vehicle: must be one of directory, metadata"),
    (f'logs = "{LOGS}"\nfactorization = "svd"\n', "[fleet] factorization: must be one of auto"),
])
def test_bad_fleet_tables_name_the_key(fleet_dir, table, message):
    root, _ = fleet_dir
    with pytest.raises(PipelineError) as err:
        load_pipeline(_pipeline(root, table))
    assert message in str(err.value)


def test_the_fleet_run_finds_the_degraded_vehicle_and_a_second_run_does_nothing(fleet_dir, local_build, capsys):
    _, degraded = fleet_dir
    root, out, doc = local_build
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
        fit = doc["vehicles"][v]["fit_percent"]  # one grading of the held-out flight: its validation's
        assert {a: fit[a] for a in metrics["fit_percent"]} == metrics["fit_percent"]
        assert erg.load_bundle(out / "bundles" / v / "bundle.json").walls
    assert (out / "bundles" / "fleet" / "bundle.json").is_file()
    capsys.readouterr()
    assert main(["run", str(root / "fleet.toml"), "--build-dir", str(root / "build")]) == 0
    assert "0 of 1 stage(s) to run" in capsys.readouterr().out


def test_the_fleet_stage_on_its_own_cluster_gives_the_local_result(fleet_dir, local_build, tmp_path):
    """[fleet] workers = N: the stage starts a LocalCluster of its own (no worker profiler,
    no work stealing: CLUSTER_CONFIG), fits there and closes it; the models are the in-process ones
    (the local build's)."""
    import numpy as np

    from sysid.fleet.stage import CLUSTER_CONFIG, FleetOptions, fleet_logs, run

    assert CLUSTER_CONFIG == {"distributed.worker.profile.enabled": False,
                              "distributed.scheduler.work-stealing": False}
    root, degraded = fleet_dir
    _, _, local = local_build
    logs = fleet_logs(LOGS, root)
    remote = run(logs, tmp_path / "own", FleetOptions(logs=LOGS, horizon=20, workers=1, plots=False))
    assert remote["outliers"] == local["outliers"] == [degraded]
    assert remote["vehicles"].keys() == local["vehicles"].keys()
    for v, ref in local["vehicles"].items():
        np.testing.assert_allclose(remote["vehicles"][v]["dc_gain"]["x"], ref["dc_gain"]["x"], rtol=1e-9)


def test_on_a_dask_cluster_the_fleet_stage_gives_the_local_result(fleet_dir, local_build, dask_scheduler):
    """`sysid run --executor dask`: the stage runs on a worker and its merges become tasks of the same
    cluster (the session's LocalCluster of 2 worker processes, tests/conftest.py); fleet.json is the
    local build's.  With ``plots = false`` (the figures are the local build's to check), as the other
    runs of the stage here."""
    import numpy as np

    root, degraded = fleet_dir
    _, _, local = local_build
    p = _pipeline(root, TABLE + "plots = false\n")
    build = root / "build-dask"
    assert main(["run", str(p), "--build-dir", str(build), "-q", "--executor", "dask",
                 "--scheduler", dask_scheduler]) == 0
    out = build / "fleet" / "fleet" / "fleet"
    remote_doc = json.loads((out / "fleet.json").read_text())
    page = (out / "report.html").read_text()  # plots = false: the table, no figure drawn
    assert "<img" not in page and "No plots" in page and all(v in page for v in local["vehicles"])
    assert remote_doc["outliers"] == local["outliers"] == [degraded]
    assert remote_doc["vehicles"].keys() == local["vehicles"].keys()
    for v, ref in local["vehicles"].items():
        remote = remote_doc["vehicles"][v]
        for key in ("dc_gain", "fit_percent"):
            assert remote[key].keys() == ref[key].keys()
            np.testing.assert_allclose([remote[key][k] for k in ref[key]], list(ref[key].values()),
                                       rtol=1e-9, atol=1e-12)
