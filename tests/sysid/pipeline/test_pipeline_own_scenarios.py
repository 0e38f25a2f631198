"""[[scenario]] tables: a lab flies its own requests (waypoints with hold times) in its own geofence."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.closedloop.stage import ScenarioOptions, fly
from sysid.errors import PipelineError
from sysid.pipeline.spec import load_pipeline
from sysid.pipeline.stages import plan

ROOM = "[[wall]]\nname = \"north\"\nc = [-1.0, 0.0, 0.0]\nd = 1.5\n"


def _pipeline(tmp_path, scenario: str):
    (tmp_path / "a.mcap").write_bytes(b"")
    (tmp_path / "room.toml").write_text(ROOM)
    p = tmp_path / "lab.toml"
    p.write_text('name = "lab"\n[inputs]\nlogs = [{ path = "a.mcap" }]\n'
                 '[[geofence]]\nname = "room"\nfile = "room.toml"\n' + scenario)
    return p


def test_a_scenario_table_becomes_a_stage_on_its_geofence_bundle(tmp_path):
    p = _pipeline(tmp_path, '[[scenario]]\nname = "corner"\ngeofence = "room"\nplant = "crazyflie"\n'
                            'requests = [[0.0, 0.0, -1.0, 5.0], [2.0, 0.0, -1.0, 8.0]]\n')
    stages = {s.name: s for s in plan(load_pipeline(p), tmp_path / "build")}
    st = stages["scenarios:corner"]
    assert st.file_dep == (tmp_path / "build" / "lab" / "bundle" / "room" / "bundle.json",)
    opts = st.options_object()
    assert opts.plant == "crazyflie" and opts.requests == ((0.0, 0.0, -1.0, 5.0), (2.0, 0.0, -1.0, 8.0))
    assert "--requests" in st.command


@pytest.mark.parametrize("table, message", [
    ('name = "c"\ngeofence = "room"\n', "needs `name`, `geofence` and `requests`"),
    ('name = "c"\ngeofence = "hall"\nrequests = [[0, 0, -1, 5]]\n', "'hall' is not the name of a [[geofence]]"),
    ('name = "c"\ngeofence = "room"\nrequests = [[0, 0, -1, 0]]\n', "requests: request #1: finite x, y, z"),
    ('name = "c"\ngeofence = "room"\nrequests = [[0, 0, 5]]\n', "requests: request #1 must be [x, y, z, hold]"),
    ('name = "c"\ngeofence = "room"\nrequests = [[0, 0, -1, 5]]\nwind = 3\n', "unknown key(s) ['wind']"),
])
def test_bad_scenario_tables_name_the_key(tmp_path, table, message):
    with pytest.raises(PipelineError, match=None) as err:
        load_pipeline(_pipeline(tmp_path, "[[scenario]]\n" + table))
    assert message in str(err.value) and "[[scenario]] #1" in str(err.value)


def _appendix():
    import json
    from pathlib import Path

    doc = json.loads((Path(__file__).resolve().parents[3] / "pipelines/models/paper-appendix.json").read_text())
    c = doc["continuous"]
    return [np.asarray(c[k], float) for k in ("A", "B", "C", "D")]


def test_the_requests_are_flown_inside_the_geofence():
    from erg.bundle import Wall

    from sysid.deploy.inprocess import certified_bundle

    bundle = certified_bundle(*_appendix(), walls=(Wall("north", np.array([-1.0, 0.0, 0.0]), 1.5),))
    # the second request lies 1 m beyond the north wall (x <= 1.5)
    result, _ = fly(bundle, "corner", ScenarioOptions(requests=((0.0, 0.0, -1.0, 6.0), (2.5, 0.0, -1.0, 10.0))))
    m = result.metrics
    assert m["min_margin"]["north"] > 0.0          # never closer than delta to the wall
    assert m["final_error"] < 0.05                 # it ends where the wall lets it: delta inside the wall


def test_robust_certificates_in_a_pipeline_wait_for_its_validation(tmp_path):
    """robust_from = "validate": synthesize reads the pipeline's own metrics.json, so it depends on
    it (stale when validation changes) and runs at a level after validate."""
    from sysid.pipeline.engine import LEVELS

    p = _pipeline(tmp_path, "")
    p.write_text(p.read_text().replace('file = "room.toml"\n', 'file = "room.toml"\nrobust_from = "validate"\n'))
    stages = {s.name: s for s in plan(load_pipeline(p), tmp_path / "build")}
    metrics = tmp_path / "build" / "lab" / "validate" / "report" / "metrics.json"
    syn = stages["synthesize:room"]
    assert metrics in syn.file_dep and metrics in stages["validate"].targets
    assert syn.options_object().robust_from == str(metrics) and "--robust-from" in syn.command
    level = {s: i for i, names in enumerate(LEVELS) for s in names}
    assert level["synthesize"] > level["validate"]
