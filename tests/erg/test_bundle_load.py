"""Tests of erg.load_bundle: verification of schema version, hash, numbers, certificates."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from erg import BundleError, load_bundle
from erg.bundle import content_digest
from sysid.deploy.bundle import build_bundle, write_bundle
from sysid.certification.certificates import certify, read_certificates, write_certificates
from sysid.certification.geofence import load_geofence
from sysid.certification.lyapunov import SynthesisOptions
from sysid.identification.model import load_model

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def paper_doc(tmp_path_factory):
    model = load_model(ROOT / "pipelines/models/paper-appendix.json")
    fence = load_geofence(ROOT / "pipelines/geofences/paper-2.toml")
    A, C = model.continuous.A, model.continuous.C
    options = SynthesisOptions("trace")
    path = tmp_path_factory.mktemp("certs") / "certificates.json"
    write_certificates(path, A, C, fence, options, certify(A, C, fence, options))
    return build_bundle(model, read_certificates(path), created_at="2026-12-13T00:00:00Z")


def save(tmp_path, doc, rehash=True, name="bundle.json"):
    doc = json.loads(json.dumps(doc))
    if rehash:
        doc["bundle_id"] = content_digest(doc)
    path = tmp_path / name
    path.write_text(json.dumps(doc, indent=1))
    return path


def refused(path, *needles):
    with pytest.raises(BundleError) as info:
        load_bundle(path)
    text = str(info.value)
    assert str(path) in text
    for needle in needles:
        assert needle in text, text
    return text


def test_valid_bundle_is_immutable(tmp_path, paper_doc):
    bundle = load_bundle(write_bundle(tmp_path / "b.json", paper_doc))
    for arr in (bundle.A, bundle.S, bundle.E, bundle.certificates[0].P, bundle.walls[0].c):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    with pytest.raises(AttributeError):
        bundle.kappa = 5.0
    assert bundle.n_states == 6
    assert bundle.certificates[1].kind == "cylinder"


def test_one_changed_digit_is_refused_naming_the_mismatch(tmp_path, paper_doc):
    path = write_bundle(tmp_path / "b.json", paper_doc)
    text = path.read_text()
    target = '"kappa": 2.0'
    assert target in text
    path.write_text(text.replace(target, '"kappa": 3.0'))
    msg = refused(path, "bundle_id mismatch", paper_doc["bundle_id"])
    actual = content_digest(json.loads(path.read_text()))
    assert actual in msg and actual != paper_doc["bundle_id"]
    # a digit inside a matrix entry
    entry = repr(paper_doc["certificates"][0]["P"][0][0])
    changed = entry[:-1] + ("1" if entry[-1] != "1" else "2")
    path.write_text(text.replace(entry, changed, 1))
    refused(path, "bundle_id mismatch")


def test_created_at_is_not_hashed(tmp_path, paper_doc):
    doc = dict(paper_doc, created_at="2030-01-01T00:00:00Z")
    assert load_bundle(save(tmp_path, doc, rehash=False)).bundle_id == paper_doc["bundle_id"]


def test_unknown_major_refused_newer_minor_accepted(tmp_path, paper_doc):
    refused(save(tmp_path, dict(paper_doc, schema_version="2.0.0")), "unknown schema major version 2")
    refused(save(tmp_path, dict(paper_doc, schema_version="0.9.0")), "unknown schema major version 0")
    refused(save(tmp_path, dict(paper_doc, schema_version="one")), "not MAJOR.MINOR.PATCH")
    assert load_bundle(save(tmp_path, dict(paper_doc, schema_version="1.7.3"))).schema_version == "1.7.3"


def numeric_leaves(value, where=""):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from numeric_leaves(v, f"{where}.{k}" if where else k)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from numeric_leaves(v, f"{where}[{i}]")
    elif isinstance(value, float):
        yield where


def set_leaf(doc, where, value):
    parts = [p for p in where.replace("[", ".[").split(".") if p]
    node = doc
    for p in parts[:-1]:
        node = node[int(p[1:-1])] if p.startswith("[") else node[p]
    last = parts[-1]
    if last.startswith("["):
        node[int(last[1:-1])] = value
    else:
        node[last] = value


def test_nan_anywhere_is_refused_naming_the_key(tmp_path, paper_doc, rng):
    leaves = list(numeric_leaves(paper_doc))
    assert len(leaves) > 150
    picks = [leaves[i] for i in rng.choice(len(leaves), size=12, replace=False)]
    for where in picks + ["erg.kappa", "model.continuous.A[3][0]", "certificates[1].P[5][5]"]:
        doc = json.loads(json.dumps(paper_doc))
        set_leaf(doc, where, float("nan"))
        path = tmp_path / "nan.json"
        path.write_text(json.dumps(doc))  # json writes NaN; the hash can't be recomputed
        refused(path, "non-finite", where)
    doc = json.loads(json.dumps(paper_doc))
    set_leaf(doc, "constraints.walls[0].d", float("inf"))
    path = tmp_path / "inf.json"
    path.write_text(json.dumps(doc))
    refused(path, "non-finite", "constraints.walls[0].d")


def test_invalid_certificates_are_refused_even_with_a_valid_hash(tmp_path, paper_doc):
    doc = json.loads(json.dumps(paper_doc))
    doc["certificates"][0]["P"][0][1] += 1e-3
    refused(save(tmp_path, doc), "not symmetric")
    doc = json.loads(json.dumps(paper_doc))
    doc["certificates"][0]["P"] = (-np.eye(6)).tolist()
    refused(save(tmp_path, doc), "not positive definite")
    doc = json.loads(json.dumps(paper_doc))
    A = np.array(doc["model"]["continuous"]["A"])
    small = 1e-3 * solve_continuous_lyapunov(A.T, -np.eye(6))  # a Lyapunov P that does not cover the wall
    doc["certificates"][0]["P"] = (0.5 * (small + small.T)).tolist()
    refused(save(tmp_path, doc), "min eig(P - G^T G)")
    doc = json.loads(json.dumps(paper_doc))
    doc["model"]["continuous"]["A"] = (np.array(doc["model"]["continuous"]["A"]) + 3 * np.eye(6)).tolist()
    refused(save(tmp_path, doc), "max eig(A^T P + P A)")
    doc = json.loads(json.dumps(paper_doc))
    doc["certificates"][0]["checks"]["tolerance"] = 1.0
    refused(save(tmp_path, doc), "tolerance")


def test_structural_problems_are_refused(tmp_path, paper_doc):
    doc = json.loads(json.dumps(paper_doc))
    doc["model"]["state_map"]["S"][0][0] = 2.0
    refused(save(tmp_path, doc), "C @ S = [I3 0]")
    doc = json.loads(json.dumps(paper_doc))
    doc["model"]["discrete"]["B"] = doc["model"]["discrete"]["B"][:5]
    refused(save(tmp_path, doc), "model.discrete.B has shape (5, 3)")
    doc = json.loads(json.dumps(paper_doc))
    del doc["estimator"]["Q"]
    refused(save(tmp_path, doc), "missing key estimator.Q")
    doc = json.loads(json.dumps(paper_doc))
    doc["estimator"]["kind"] = "ekf"
    refused(save(tmp_path, doc), "unknown estimator.kind")
    doc = json.loads(json.dumps(paper_doc))
    doc["erg"]["zeta"] = 0.3
    refused(save(tmp_path, doc), "erg.zeta")
    doc = json.loads(json.dumps(paper_doc))
    doc["certificates"] = doc["certificates"][::-1]
    refused(save(tmp_path, doc), "expected 'net' (wall)")
    path = tmp_path / "dup.json"
    path.write_text('{"schema_version": "1.0.0", "schema_version": "1.0.0"}')
    refused(path, "duplicate key")
    path.write_text("{not json")
    refused(path, "not a valid bundle JSON")
    refused(tmp_path / "absent.json", "cannot read")


def _scaled(doc, key, factor, row=None):
    section, name = key.rsplit(".", 1)
    node = doc
    for part in section.split("."):
        node = node[part]
    M = np.array(node[name], dtype=float)
    if row is None:
        M = M * factor
    else:
        M[row] = M[row] * factor
    node[name] = M.tolist()


@pytest.mark.parametrize("key,factor,needle", [
    ("model.discrete.A", 1.0 + 1e-4, "model.discrete.A"),
    ("model.discrete.B", 1.01, "model.discrete.B"),
    ("model.equilibrium.E", 1.1, "model.equilibrium.E"),
    ("model.dc_gain", 0.9, "model.dc_gain"),
    ("model.equilibrium.e0", 0.0, "e0"),
])
def test_rehashed_bundle_whose_blocks_disagree_is_refused(tmp_path, paper_doc, key, factor, needle):
    """Issue 17: a re-hashed bundle with a changed Ad, Bd, E or DC gain no longer loads."""
    doc = json.loads(json.dumps(paper_doc))
    if key == "model.equilibrium.e0":
        doc["model"]["y0"] = [0.1, 0.0, 0.0]  # offsets that the stored e0 no longer matches
    else:
        _scaled(doc, key, factor)
    refused(save(tmp_path, doc), needle)


def test_continuous_model_three_times_the_discrete_one_is_refused(tmp_path, paper_doc):
    doc = json.loads(json.dumps(paper_doc))
    for k in ("A", "B"):
        doc["model"]["continuous"][k] = (3 * np.array(doc["model"]["continuous"][k])).tolist()
    refused(save(tmp_path, doc))


def test_expm_matches_scipy(rng):
    from scipy.linalg import expm as scipy_expm

    from erg.bundle import expm

    for scale in (1e-3, 0.1, 1.0, 30.0):
        M = scale * rng.normal(size=(9, 9))
        ref = scipy_expm(M)
        assert np.max(np.abs(expm(M) - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref))) * max(1.0, scale)
