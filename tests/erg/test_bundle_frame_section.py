"""The bundle's ``frame`` section (schema 1.2): what erg.load_bundle accepts and refuses, how a
bundle from before it reads, the C header's statement of it, and erg.frames.to_bundle's check."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from erg import BundleError, frames, load_bundle
from erg.bundle import content_digest
from sysid.certification.certificates import certify, read_certificates, write_certificates
from sysid.certification.geofence import load_geofence
from sysid.certification.lyapunov import SynthesisOptions
from sysid.deploy.bundle import build_bundle
from sysid.deploy.export_c import header_text
from sysid.identification.model import load_model

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def doc(tmp_path_factory):
    model = load_model(ROOT / "pipelines/models/paper-appendix.json")
    fence = load_geofence(ROOT / "pipelines/geofences/paper-1.toml")
    A, C = model.continuous.A, model.continuous.C
    options = SynthesisOptions("trace")
    path = tmp_path_factory.mktemp("certs") / "certificates.json"
    write_certificates(path, A, C, fence, options, certify(A, C, fence, options))
    return build_bundle(model, read_certificates(path), created_at="2026-12-15T00:00:00Z")


def save(tmp_path, doc):
    doc = json.loads(json.dumps(doc))
    doc["bundle_id"] = content_digest(doc)
    path = tmp_path / "bundle.json"
    path.write_text(json.dumps(doc))
    return path


def test_a_new_bundle_states_ned_and_its_sources(tmp_path, doc):
    assert doc["schema_version"] == "1.2.0"
    fr = doc["frame"]
    assert fr["name"] == "ned" and fr["axes"] == {"x": "north", "y": "east", "z": "down"} and fr["paper_frame"]
    # the appendix model has no dataset provenance: nothing seen, nothing unrecorded
    assert fr["sources"] == [] and fr["unrecorded_datasets"] == []
    b = load_bundle(save(tmp_path, doc))
    assert b.frame["recorded"] is True
    head = header_text(b)
    assert '#define ERG_FRAME "ned"' in head and "x north, y east, z down" in head
    assert "#define ERG_N_SOURCE_FRAMES 0" in head


def test_a_bundle_from_before_the_frame_reads_as_ned_unrecorded(tmp_path, doc):
    old = {k: v for k, v in doc.items() if k != "frame"}
    old["schema_version"] = "1.1.0"
    b = load_bundle(save(tmp_path, old))
    assert b.frame["name"] == "ned" and b.frame["recorded"] is False and b.frame["sources"] == []
    assert "#define ERG_FRAME_RECORDED 0" in header_text(b)


@pytest.mark.parametrize("edit, needle", [
    (lambda d: d.pop("frame"), "missing key frame"),
    (lambda d: d["frame"].update(name="enu"), "this runtime works in 'ned'"),
    (lambda d: d["frame"]["axes"].update(z="up"), "this runtime works in 'ned'"),
    (lambda d: d["frame"]["sources"].append({"frame": "ecef", "matrix": np.eye(3).tolist(), "datasets": [],
                                             "geofence": False}), "'ecef' is not one of"),
    (lambda d: d["frame"]["sources"].append({"frame": "enu", "matrix": np.eye(3).tolist(), "datasets": [],
                                             "geofence": False}), "is not the rotation of 'enu'"),
])
def test_a_wrong_frame_is_refused(tmp_path, doc, edit, needle):
    bad = json.loads(json.dumps(doc))
    edit(bad)
    with pytest.raises(BundleError) as info:
        load_bundle(save(tmp_path, bad))
    assert needle in str(info.value) and "bundle.json" in str(info.value)


def test_to_bundle_is_one_call_and_checks_the_bundle(tmp_path, doc):
    b = load_bundle(save(tmp_path, doc))
    x = frames.to_bundle("enu", [1.0, 2.0, 3.0], [0.1, 0.2, 0.3], bundle=b)
    assert np.allclose(x, [2.0, 1.0, -3.0, 0.2, 0.1, -0.3])
    assert np.allclose(frames.to_bundle("motive-yup", [1.0, 2.0, 3.0]), [1.0, 3.0, -2.0])
    assert np.allclose(frames.to_bundle("nwu", [1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    for name in frames.frames():
        p = np.array([0.3, -1.2, 2.5])
        assert np.allclose(frames.from_bundle(name, frames.to_bundle(name, p)), p)
    import dataclasses

    other = dataclasses.replace(b, frame={"name": "enu"})
    with pytest.raises(ValueError, match="converts into 'ned' only"):
        frames.to_bundle("enu", [0.0, 0.0, 0.0], bundle=other)


def test_bundle_frame_section_lists_each_source_once():
    sec = frames.bundle_frame([("a", "enu"), ("b", "enu"), ("c", "motive-yup")], geofence="enu", unrecorded=["d"])
    assert [s["frame"] for s in sec["sources"]] == ["enu", "motive-yup"]
    assert sec["sources"][0]["datasets"] == ["a", "b"] and sec["sources"][0]["geofence"] is True
    assert sec["unrecorded_datasets"] == ["d"] and frames.check_bundle_frame(sec) == ""
