"""Family certificates (sysid.certification.families): one P per family, valid for every member, carried to the bundle."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from helpers.schema import SCHEMA, conforms

from erg import BundleError, Governor, load_bundle
from erg.bundle import content_digest
from sysid.certification.certificates import read_certificates
from sysid.cli import main
from sysid.certification.families import certify_families, family_cover
from sysid.certification.geofence import Family, Geofence
from sysid.certification.lyapunov import SynthesisOptions

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "pipelines/models/paper-appendix.json"
FENCE = """start = [0.0, 0.0, -1.0]
[[wall]]
name = "net"
c = [1.0, 1.0, 0.0]
d = 1.0
[[family]]
kind = "wall"
normals = "horizontal"
[[family]]
kind = "wall"
normals = "any"
[[family]]
kind = "cylinder"
[[cell]]
name = "hall"
min = [-0.9, -0.9, -2.5]
max = [3.0, 1.0, 0.0]
[[cell]]
name = "wing"
min = [1.0, -0.9, -2.5]
max = [3.0, 4.0, 0.0]
"""


def _unit(rng, k, horizontal):
    n = rng.normal(size=(k, 3))
    if horizontal:
        n[:, 2] = 0.0
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("objective", ["trace", "lyapunov"])
def test_one_P_covers_every_member(paper_model, objective):
    A, _, C, _ = paper_model
    fence = Geofence((), (), families=(Family("wall", "horizontal"), Family("wall", "any"), Family("cylinder")))
    certs = certify_families(A, C, fence, SynthesisOptions(objective))
    assert [c.key for c in certs] == ["wall/horizontal", "wall/any", "cylinder"]
    rng = np.random.default_rng(3)
    for cert in certs:
        P = cert.P
        tol = cert.checks["tolerance"]
        assert np.max(np.linalg.eigvalsh(A.T @ P + P @ A)) <= tol
        normals = _unit(rng, 200, horizontal=cert.normals != "any")
        for n in normals:  # P >= C^T n n^T C for every member's unit normal
            g = C.T @ n
            assert np.min(np.linalg.eigvalsh(P - np.outer(g, g))) >= -tol
        G = family_cover(C, Family(cert.kind, cert.normals))
        assert np.min(np.linalg.eigvalsh(P - G.T @ G)) >= -tol
    if objective == "trace":  # the horizontal family's P need not cover a vertical normal
        g = C.T @ np.array([0.0, 0.0, 1.0])
        assert np.min(np.linalg.eigvalsh(certs[0].P - np.outer(g, g))) < 0


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tmp_path_factory.mktemp("families")
    (root / "fence.toml").write_text(FENCE)
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(MODEL), "--geofence", str(root / "fence.toml"), "--out", str(root / "certs")]) == 0
        assert main(["bundle", "--model", str(MODEL), "--certificates", str(root / "certs"),
                     "--out", str(root / "bundle.json")]) == 0
    return root


def test_families_and_cells_reach_the_bundle(built):
    cs = read_certificates(built / "certs" / "certificates.json")
    assert [f.key for f in cs.families] == ["wall/horizontal", "wall/any", "cylinder"]
    b = load_bundle(built / "bundle.json")
    assert b.schema_version == "1.2.0"
    assert [(f.kind, f.normals) for f in b.families] == [("wall", "horizontal"), ("wall", "any"), ("cylinder", None)]
    assert [c.name for c in b.cells] == ["hall", "wing"] and len(b.overlaps) == 1
    gov = Governor(b)
    assert gov.update_geofence(walls=[((1.0, 0.0, 0.0), 2.0, "moved")], cylinders=[((2.0, 2.0), 0.1)]) != "" \
        and gov.diagnostics.update == "pending"  # no state yet: decided after the first step
    for _ in range(2):  # decided after the first step, in force from the second
        gov.step(np.r_[0.0, 0.0, -1.0, 0.0, 0.0, 0.0], (0.0, 0.0, -1.0), 1 / 120)
    assert gov.diagnostics.update == "ok" and gov.diagnostics.cell == "hall"
    assert set(gov.diagnostics.names) >= {"moved", "cylinder0", "hall.xmin"}


def _tamper(src: Path, dst: Path, fn) -> Path:
    doc = json.loads(src.read_text())
    fn(doc)
    doc["bundle_id"] = content_digest(doc)  # re-hashed: only the checks can catch it
    dst.write_text(json.dumps(doc))
    return dst


@pytest.mark.parametrize("damage, needle", [
    (lambda d: d["families"][0]["P"].__setitem__(0, [0.0] * 6), "families[0]"),
    (lambda d: d["families"][2].__setitem__("P", (0.5 * np.array(d["families"][2]["P"])).tolist()),
     "min eig(P - G^T G)"),
    (lambda d: d["families"][0].__setitem__("normals", "vertical"), "unknown family"),
    (lambda d: d["families"].pop(1) and d["families"].pop(0), "in no certified family"),
    (lambda d: d["cells"]["overlaps"][0].__setitem__("portal", [9.0, 9.0, -1.0]), "portal"),
    (lambda d: d["cells"]["overlaps"][0].__setitem__("cells", [0, 0]), "two distinct"),
])
def test_loader_refuses_bad_families_and_cells(built, tmp_path, damage, needle):
    path = _tamper(built / "bundle.json", tmp_path / "bad.json", damage)
    with pytest.raises(BundleError) as info:
        load_bundle(path)
    assert needle in str(info.value)


def test_bundle_with_families_and_cells_conforms_to_the_schema(built):
    doc = json.loads((built / "bundle.json").read_text())
    assert {"families", "cells"} <= set(doc)
    assert conforms(doc, json.loads(SCHEMA.read_text())) == []
    doc["families"][0]["kind"] = "sphere"
    assert conforms(doc, json.loads(SCHEMA.read_text())) != []
