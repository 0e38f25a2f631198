"""A model below its validation's acceptance thresholds is not bundled, unless overridden (recorded)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "pipelines" / "models" / "paper-appendix.json"
FENCE = ROOT / "pipelines" / "geofences" / "paper-1.toml"


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("acceptance")
    assert main(["ingest", str(ROOT / "data" / "flight-04.mcap"), "--out", str(root / "ds"), "-q"]) == 0
    assert main(["synthesize", str(MODEL), "--geofence", str(FENCE), "--out", str(root / "certs")]) == 0
    # the appendix model never saw this flight: all of it is evaluated
    assert main(["validate", str(MODEL), "--data", str(root / "ds"), "--out", str(root / "strict"),
                 "--min-fit", "99.99", "--format", "png"]) == 0
    assert main(["validate", str(MODEL), "--data", str(root / "ds"), "--out", str(root / "lenient"),
                 "--min-fit", "50"]) == 0
    return root


def _bundle(root, validation, out, *extra):
    return main(["bundle", "--model", str(MODEL), "--certificates", str(root / "certs"),
                 "--validation", str(root / validation / "metrics.json"), "--out", str(out), *extra])


def test_below_the_thresholds_is_refused_in_one_line(graded, capsys):
    capsys.readouterr()
    out = graded / "refused.json"
    assert _bundle(graded, "strict", out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "acceptance thresholds" in err[0] and "min_fit" in err[0]
    assert "--accept-below-thresholds" in err[0] and not out.exists()


def test_the_override_is_recorded_in_the_bundle(graded):
    out = graded / "overridden.json"
    assert _bundle(graded, "strict", out, "--accept-below-thresholds") == 0
    validation = json.loads(out.read_text())["validation"]
    assert validation["acceptance"]["passed"] is False and validation["acceptance"]["overridden"] is True
    assert validation["acceptance"]["thresholds"]["min_fit"] == 99.99
    assert set(validation["verdict"]["axes"]) == {"x", "y", "z"}


def test_a_model_meeting_its_thresholds_is_bundled_without_override(graded):
    out = graded / "accepted.json"
    assert _bundle(graded, "lenient", out) == 0
    acc = json.loads(out.read_text())["validation"]["acceptance"]
    assert acc["passed"] is True and acc["overridden"] is False

    import erg

    assert erg.load_bundle(out).walls  # the flight side reads the bundle with its validation record


def test_the_python_front_door_refuses_and_records_the_same(graded):
    import sysid
    from sysid.errors import InputError

    strict = graded / "strict" / "metrics.json"
    certs = graded / "certs" / "certificates.json"
    with pytest.raises(InputError, match="acceptance thresholds"):
        sysid.bundle(MODEL, certs, validation=strict)
    doc = sysid.bundle(MODEL, certs, validation=strict, accept_below_thresholds=True)
    assert doc["validation"]["acceptance"]["overridden"] is True
