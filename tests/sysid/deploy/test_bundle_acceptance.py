"""A model below its validation's acceptance thresholds is not bundled, unless overridden (recorded)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "pipelines" / "models" / "paper-appendix.json"
FENCE = ROOT / "pipelines" / "geofences" / "paper-1.toml"


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    root = tmp_path_factory.mktemp("acceptance")
    assert main(["ingest", str(ROOT / "data" / "flight-04.mcap"), "--out", str(root / "ds"), "-q"]) == 0
    assert main(["synthesize", str(MODEL), "--geofence", str(FENCE), "--out", str(root / "certs")]) == 0
    # the appendix model never saw this flight: all of it is evaluated; the gate reads the fit, the
    # thresholds and the verdict, not w (the disturbance LPs are tested in tests/sysid/validation/)
    for name, min_fit in (("strict", "99.99"), ("lenient", "50")):
        assert main(["validate", str(MODEL), "--data", str(root / "ds"), "--out", str(root / name),
                     "--min-fit", min_fit, "--format", "none", "--no-disturbance-bound"]) == 0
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


def test_a_red_verdict_is_not_bundled_by_default_even_within_the_thresholds(graded, capsys):
    # the appendix model on this flight: thresholds met (fit >= 50 %), but the fit does not beat a
    # baseline on x (verdict red): the gate is on by default (issue 23 item 6)
    capsys.readouterr()
    out = graded / "red.json"
    assert _bundle(graded, "lenient", out) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "verdict is FAIL (red)" in err[0] and "--accept-below-thresholds" in err[0]
    assert not out.exists()


def test_a_model_meeting_its_thresholds_is_bundled_without_override(graded, capsys):
    out = graded / "accepted.json"
    assert _bundle(graded, "lenient", out, "--accept-below-thresholds") == 0
    assert "bundled because accept_below_thresholds is set" in capsys.readouterr().err
    val = json.loads(out.read_text())["validation"]
    acc = val["acceptance"]
    assert acc["passed"] is True and acc["overridden"] is False  # the thresholds were met
    assert val["verdict"]["status"] == "red" and val["verdict"]["overridden"] is True  # the verdict was not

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


def test_a_red_bundle_is_not_exported_unless_accepted(graded, tmp_path, capsys):
    from erg.bundle import content_digest

    out = graded / "red-accepted.json"
    assert _bundle(graded, "lenient", out, "--accept-below-thresholds") == 0
    capsys.readouterr()
    assert main(["export-c", str(out), "--out", str(tmp_path / "c1")]) == 0  # accepted when bundled: recorded
    assert "verdict is FAIL (red), exported anyway" in capsys.readouterr().err
    doc = json.loads(out.read_text())  # a red bundle that does not record the override (an older sysid)
    del doc["validation"]["verdict"]["overridden"]
    doc["bundle_id"] = content_digest(doc)
    old = tmp_path / "old-red.json"
    old.write_text(json.dumps(doc))
    assert main(["export-c", str(old), "--out", str(tmp_path / "c2")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "FAIL (red)" in err[0] and not (tmp_path / "c2").exists()
    assert main(["export-c", str(old), "--out", str(tmp_path / "c3"), "--accept-below-thresholds"]) == 0
