"""Hostile artifacts handed to the stages after ingest (issue 17): one line, exit 2, no traceback.

Each case is one row: a name, a function that damages a copy of a good
artifact, and the stage command that reads it.  Adding a case is one line.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "data"
PAPER_MODEL = ROOT / "pipelines/models/paper-appendix.json"
GEOFENCE = ROOT / "pipelines/geofences/paper-2.toml"


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile")
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["ingest", str(DATA / "flight-01.mcap"), "--out", str(root / "ds"), "-q"]) == 0
        assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(GEOFENCE), "--out", str(root / "certs")]) == 0
        assert main(["bundle", "--model", str(PAPER_MODEL), "--certificates", str(root / "certs"),
                     "--out", str(root / "bundle.json")]) == 0
    return root


def _edit_json(path: Path, fn) -> None:
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


def _meta(fn):
    return lambda d: _edit_json(d / "dataset.json", fn)


def _parquet(fn):
    def damage(d):
        frame = pd.read_parquet(d / "samples.parquet")
        fn(frame).to_parquet(d / "samples.parquet", index=False)
    return damage


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


def _set(key, value):
    def fn(doc):
        doc[key] = value
    return fn


def _segment(**changes):
    def fn(doc):
        doc["segments"][0].update(changes)
    return fn


DATASET_CASES = [
    ("dt missing", _meta(lambda m: m.pop("dt")), "dt"),
    ("dt a string", _meta(_set("dt", "0.01")), "dt"),
    ("dt disagrees with the time column", _meta(lambda m: m.update(dt=m["dt"] * 1.25)), "disagrees"),
    ("segments missing", _meta(lambda m: m.pop("segments")), "segments"),
    ("segment start 'abc'", _meta(_segment(start="abc")), "start"),
    ("segment start > stop", _meta(lambda m: m["segments"][0].update(start=m["segments"][0]["stop"] + 5)), "within"),
    ("negative segment start", _meta(_segment(start=-10)), "within"),
    ("segment beyond the samples", _meta(lambda m: m["segments"][0].update(stop=10**9)), "within"),
    ("parquet shorter than its segments", _parquet(lambda f: f.iloc[: len(f) // 3]), "within"),
    ("dataset.json a list", lambda d: (d / "dataset.json").write_text("[1, 2]"), "object"),
    ("dataset.json nested 100000 deep", lambda d: (d / "dataset.json").write_text(_nested(100000)), "nested"),
    ("dataset.json not UTF-8", lambda d: (d / "dataset.json").write_bytes(b"\xff\xfe{}"), "UTF-8"),
    ("a string column in the parquet", _parquet(lambda f: f.assign(px="north")), "numeric"),
    ("parquet not parquet", lambda d: (d / "samples.parquet").write_text("PAR1 nope"), "samples.parquet"),
]


@pytest.mark.parametrize("name,damage,word", DATASET_CASES, ids=[c[0] for c in DATASET_CASES])
def test_damaged_dataset_is_one_line_exit_2(good, tmp_path, capsys, name, damage, word):
    ds = tmp_path / "ds"
    shutil.copytree(good / "ds", ds)
    damage(ds)
    for argv in (["identify", str(ds), "--out", str(tmp_path / "model"), "-q"],
                 ["validate", str(PAPER_MODEL), "--data", str(ds), "--out", str(tmp_path / "val")]):
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2, f"{name}: {argv[0]} gave {rc}"
        lines = err.strip().splitlines()
        assert len(lines) == 1 and word in lines[0] and "Traceback" not in err, err
    assert not (tmp_path / "model").exists() and not (tmp_path / "val").exists()


JSON_CASES = [
    ("model nested", "model", lambda p: p.write_text(_nested(50000))),
    ("model a list", "model", lambda p: p.write_text("[]")),
    ("model not UTF-8", "model", lambda p: p.write_bytes(b"\x80\x81")),
    ("certificates nested", "certificates", lambda p: p.write_text(_nested(50000))),
    ("certificates a list", "certificates", lambda p: p.write_text("[1]")),
    ("validation nested", "validation", lambda p: p.write_text(_nested(50000))),
    ("bundle nested", "bundle", lambda p: p.write_text(_nested(50000))),
    ("bundle 40 deep", "bundle", lambda p: p.write_text(json.dumps({"a": json.loads(_nested(40))}))),
]


@pytest.mark.parametrize("name,what,damage", JSON_CASES, ids=[c[0] for c in JSON_CASES])
def test_hostile_json_is_one_line_exit_2(good, tmp_path, capsys, name, what, damage):
    model = tmp_path / "model.json"
    certs = tmp_path / "certificates.json"
    metrics = tmp_path / "metrics.json"
    bundle = tmp_path / "bundle.json"
    shutil.copy(PAPER_MODEL, model)
    shutil.copy(good / "certs/certificates.json", certs)
    metrics.write_text(json.dumps({"fit_percent": {"x": 90, "y": 90, "z": 90}}))
    shutil.copy(good / "bundle.json", bundle)
    damage({"model": model, "certificates": certs, "validation": metrics, "bundle": bundle}[what])
    if what == "bundle":
        argv = ["scenario", str(bundle), "--scenario", "paper-1", "--out", str(tmp_path / "run")]
    elif what == "model":
        argv = ["synthesize", str(model), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c2")]
    else:
        argv = ["bundle", "--model", str(model), "--certificates", str(certs), "--validation", str(metrics),
                "--out", str(tmp_path / "b2.json")]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not any((tmp_path / n).exists() for n in ("run", "c2", "b2.json"))


def test_erg_load_bundle_bounds_depth(tmp_path):
    import erg

    p = tmp_path / "deep.json"
    p.write_text(_nested(200000))
    with pytest.raises(erg.BundleError, match="nested"):
        erg.load_bundle(p)


def test_good_dataset_still_loads(good):
    from sysid.data.dataset import Dataset

    ds = Dataset.load(good / "ds")
    assert ds.t.size > 100 and np.allclose(np.diff(ds.t), ds.dt)


OPTION_CASES = [
    ("synthesize --eps inf", ["synthesize", PAPER_MODEL, "--geofence", GEOFENCE, "--eps", "inf", "--out", "{t}/c"]),
    ("synthesize --eps nan", ["synthesize", PAPER_MODEL, "--geofence", GEOFENCE, "--eps", "nan", "--out", "{t}/c"]),
    ("bundle, certificates missing", ["bundle", "--model", PAPER_MODEL, "--certificates", "{t}/none.json",
                                      "--out", "{t}/b.json"]),
    ("bundle, validation missing", ["bundle", "--model", PAPER_MODEL, "--certificates", "{g}/certs",
                                    "--validation", "{t}/none.json", "--out", "{t}/b.json"]),
    ("synthesize, geofence not UTF-8", ["synthesize", PAPER_MODEL, "--geofence", "{t}/latin1.toml", "--out", "{t}/c"]),
]


@pytest.mark.parametrize("name,argv", OPTION_CASES, ids=[c[0] for c in OPTION_CASES])
def test_bad_option_or_missing_file_is_one_line_exit_2(good, tmp_path, capsys, name, argv):
    (tmp_path / "latin1.toml").write_bytes('[[wall]]\nname = "caf\xe9"\n'.encode("latin-1"))
    argv = [str(a).format(t=tmp_path, g=good) for a in argv]
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert not (tmp_path / "c").exists() and not (tmp_path / "b.json").exists()


def test_an_internal_error_is_one_line_exit_1(monkeypatch, capsys, tmp_path):
    """A bug (here: a stage function that raises) is one line and exit 1, the traceback on request."""
    import sysid.cli.synthesize as synth

    def broken(args):
        raise ZeroDivisionError("division by zero\nsecond line")

    monkeypatch.setattr(synth, "run", broken)
    rc = main(["synthesize", str(PAPER_MODEL), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 1 and len(err.strip().splitlines()) == 1 and "internal error: ZeroDivisionError" in err
    monkeypatch.setenv("SYSID_TRACEBACK", "1")
    assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c")]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_permission_refused_by_the_system_is_one_line_exit_2(monkeypatch, capsys, tmp_path):
    import sysid.cli.synthesize as synth

    def refused(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "c" / "certificates.json"))

    monkeypatch.setattr(synth, "run", refused)
    rc = main(["synthesize", str(PAPER_MODEL), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 2 and "Permission denied" in err and "certificates.json" in err and len(err.splitlines()) == 1


def test_model_whose_continuous_block_is_three_times_the_discrete_one_is_refused(tmp_path, capsys):
    """Issue 17: validate would score one system and synthesize certify another."""
    from sysid.identification.model import load_model

    doc = json.loads(PAPER_MODEL.read_text())
    doc["dt"] = 0.01
    from sysid.identification.realization import c2d_zoh

    A, B = np.array(doc["continuous"]["A"]), np.array(doc["continuous"]["B"])
    Ad, Bd = c2d_zoh(A, B, 0.01)
    doc["discrete"] = {"A": Ad.tolist(), "B": Bd.tolist(), "C": doc["continuous"]["C"], "D": doc["continuous"]["D"]}
    good = tmp_path / "good.json"
    good.write_text(json.dumps(doc))
    load_model(good)  # consistent blocks load
    doc["continuous"]["A"] = (3 * A).tolist()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    rc = main(["synthesize", str(bad), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c")])
    err = capsys.readouterr().err
    assert rc == 2 and "zero-order hold of the continuous model" in err and len(err.splitlines()) == 1


def test_same_flight_twice_is_refused_whatever_the_path(good, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(good / "ds", copy)
    rc = main(["identify", str(good / "ds"), str(copy), "--out", str(tmp_path / "m"), "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and "same flight" in err and not (tmp_path / "m").exists()


def test_bundle_refuses_the_validation_of_another_model(good, tmp_path, capsys):
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["validate", str(PAPER_MODEL), "--data", str(good / "ds"), "--out", str(tmp_path / "v"),
                     "--on-training"]) in (0, 2)
    metrics = tmp_path / "v" / "metrics.json"
    if not metrics.is_file():  # the paper model at another rate: make a metrics file that names it
        metrics.parent.mkdir(parents=True, exist_ok=True)
        from sysid.deploy.bundle import file_sha256

        metrics.write_text(json.dumps({"fit_percent": {"x": 1, "y": 1, "z": 1},
                                       "model": {"path": str(PAPER_MODEL), "sha256": file_sha256(PAPER_MODEL)}}))
    other = tmp_path / "other.json"
    doc = json.loads(PAPER_MODEL.read_text())
    doc["continuous"]["A"][0][0] -= 0.01
    other.write_text(json.dumps(doc))
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(other), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c")]) == 0
    rc = main(["bundle", "--model", str(other), "--certificates", str(tmp_path / "c"), "--validation", str(metrics),
               "--out", str(tmp_path / "b.json")])
    err = capsys.readouterr().err
    assert rc == 2 and "grades another model" in err and not (tmp_path / "b.json").exists()


def test_a_model_that_feeds_its_input_into_the_velocity_bundles_and_rests_at_its_equilibrium(tmp_path, capsys):
    """A model with a large C B: the runtime maps the measured velocity less C B v (issue 23), so no
    cb_zero is needed (the bundle used to warn that the governor might hold); at rest at the
    equilibrium of v the Lyapunov values are 0."""
    import erg
    doc = json.loads(PAPER_MODEL.read_text())
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c")]) == 0
        assert main(["bundle", "--model", str(PAPER_MODEL), "--certificates", str(tmp_path / "c"),
                     "--out", str(tmp_path / "b.json")]) == 0
    assert "C B" not in capsys.readouterr().err  # the paper's model: C B = 0.06
    B = np.array(doc["continuous"]["B"])
    B[:3] = np.diag([2.0, 2.0, 2.0])  # an instantaneous velocity response to the reference
    doc["continuous"]["B"] = B.tolist()
    fed = tmp_path / "fed.json"
    fed.write_text(json.dumps(doc))
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(fed), "--geofence", str(GEOFENCE), "--out", str(tmp_path / "c2")]) == 0
        assert main(["bundle", "--model", str(fed), "--certificates", str(tmp_path / "c2"),
                     "--out", str(tmp_path / "b2.json")]) == 0
    assert "C B" not in capsys.readouterr().err  # (only the warning that no validation was given)
    b = erg.load_bundle(tmp_path / "b2.json")
    gov = erg.Governor(b)
    v = np.array([0.1, -0.2, -1.0])
    x_bar = b.E @ v + b.e0
    meas = np.concatenate([b.C @ x_bar, b.C @ (b.A @ x_bar + b.B @ v)]) + b.offset  # at rest: p_dot = 0
    np.testing.assert_allclose(meas[3:], 0.0, atol=1e-9)
    gov.reset(v)
    gov.step(meas, v, 1 / 120)
    assert gov.diagnostics.status == "ok" and gov.diagnostics.V.max() < 1e-15
