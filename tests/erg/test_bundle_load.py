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
    refused(save(tmp_path, dict(paper_doc, schema_version="3.0.0")), "unknown schema major version 3")
    # major 2 is an input-delay bundle: one without model.input_delay is refused, and so is a
    # major-1 bundle that has one (a major-1 runtime would fly it as if undelayed)
    refused(save(tmp_path, dict(paper_doc, schema_version="2.0.0")), "must give model.input_delay")
    delayed = dict(paper_doc, model={**paper_doc["model"], "input_delay": {"samples": [1, 0, 2],
                                                                         "seconds": [0.01, 0.0, 0.02]}})
    refused(save(tmp_path, delayed), "model.input_delay needs schema 2.0")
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


# ---------------------------------------------------------------- issue 31 item 2: maps derived from the model


def _edit(doc, edit):
    doc = json.loads(json.dumps(doc))
    edit(doc)
    return doc


def _scale_velocity_rows(doc):
    S = np.array(doc["model"]["state_map"]["S"])
    S[:, 3:] *= 0.01  # the map's velocity part (the columns that read p_dot)
    doc["model"]["state_map"]["S"] = S.tolist()


def _offset_positions(doc):
    doc["model"]["state_map"]["offset"][:3] = [0.5, 0.5, 0.0]


def _offset_velocities(doc):
    doc["model"]["state_map"]["offset"][3:] = [-1.0, -1.0, 0.0]


def _shift_e0_drop_offsets(doc):
    C = np.array(doc["model"]["continuous"]["C"])
    shift = np.linalg.pinv(C) @ np.array([0.11, 0.11, 0.0])  # every equilibrium 0.11 m further along x and y
    doc["model"]["equilibrium"]["e0"] = (np.array(doc["model"]["equilibrium"]["e0"]) + shift).tolist()
    del doc["model"]["u0"], doc["model"]["y0"]  # the e0 check used to run only with both present


ISSUE_31_CASES = {
    "velocity rows of S x 0.01": (_scale_velocity_rows, "model.state_map.S: C A S is not [0 I3] (relative error 0.99)"),
    "offset[:3] = [0.5, 0.5, 0]": (_offset_positions, "model.state_map.offset[:3] must be 0"),
    "offset[3:] = [-1, -1, 0]": (_offset_velocities, "model.state_map.offset[3:] is not -C A C^+ y0 of the model "
                                                     "(relative error 1;"),
    "e0 shifted, u0/y0 deleted": (_shift_e0_drop_offsets, "model.equilibrium.e0 is not C^+ y0 - E u0"),
}


@pytest.mark.parametrize("case", ISSUE_31_CASES)
def test_rehashed_bundle_with_a_map_not_derived_from_its_model_is_refused(tmp_path, paper_doc, case):
    """Issue 31 item 2: each of these loaded (re-hashed: only the physics check can catch them)."""
    edit, needle = ISSUE_31_CASES[case]
    doc = _edit(paper_doc, edit)
    assert doc["bundle_id"] == paper_doc["bundle_id"] and content_digest(doc) != doc["bundle_id"]
    refused(save(tmp_path, doc), needle)  # save re-hashes: the hash is right, the physics is not
    assert load_bundle(save(tmp_path, paper_doc, name="pristine.json")).bundle_id == paper_doc["bundle_id"]


def test_hand_written_bundle_without_offsets_means_zero_offsets(tmp_path, paper_doc):
    # the paper model has no offsets: dropping u0/y0 changes nothing, the zero offsets' maps load
    doc = _edit(paper_doc, lambda d: (d["model"].pop("u0"), d["model"].pop("y0")))
    bundle = load_bundle(save(tmp_path, doc))
    assert not bundle.u0.any() and not bundle.y0.any() and not bundle.e0.any()
    # ... and one offset given alone is used, the other one zero
    y0 = [0.1, -0.2, 0.05]
    doc["model"]["y0"] = y0
    refused(save(tmp_path, doc), "model.equilibrium.e0", "y0 = [0.1, -0.2, 0.05]")
    doc["model"]["equilibrium"]["e0"] = y0 + [0.0, 0.0, 0.0]  # C^+ y0 with C = [I 0]
    A = np.array(doc["model"]["continuous"]["A"])
    refused(save(tmp_path, doc), "model.state_map.offset[3:] is not -C A C^+ y0")
    doc["model"]["state_map"]["offset"][3:] = (-(A[:3, :3] @ np.array(y0))).tolist()
    assert load_bundle(save(tmp_path, doc)).y0.tolist() == y0


def _pv(doc):
    """The paper bundle re-labelled as a position-velocity basis (S = I6, offset 0: that basis's map)."""
    doc["model"]["state_basis"] = "position-velocity"
    doc["model"]["state_map"] = {"S": np.eye(6).tolist(), "offset": [0.0] * 6}


def test_position_velocity_basis_map_is_the_identity(tmp_path, paper_doc):
    assert load_bundle(save(tmp_path, _edit(paper_doc, _pv))).S.tolist() == np.eye(6).tolist()
    refused(save(tmp_path, _edit(paper_doc, lambda d: (_pv(d), _scale_velocity_rows(d)))),
            "model.state_map.S is not the state map of the model (state_basis 'position-velocity': I6")
    refused(save(tmp_path, _edit(paper_doc, lambda d: (_pv(d), _offset_velocities(d)))),
            "model.state_map.offset is not the state map of the model")
    # and the paper's own basis does not take the identity
    refused(save(tmp_path, _edit(paper_doc, lambda d: d["model"].__setitem__(
        "state_map", {"S": np.eye(6).tolist(), "offset": [0.0] * 6}))), "C A S is not [0 I3]")


def test_sysid_bundles_load_and_their_tampered_maps_do_not(tmp_path):
    """Every bundle sysid writes (the appendix model; identified models with offsets y0 != 0, of
    every state-map branch) loads; its maps, tampered and re-hashed, do not."""
    from helpers.sysid_bundles import sysid_bundles

    docs = sysid_bundles()
    for name, doc in docs.items():
        bundle = load_bundle(save(tmp_path, doc, rehash=False, name=f"{name}.json"))
        assert bundle.bundle_id == doc["bundle_id"]
        if name != "paper":
            assert np.abs(bundle.y0).max() > 1e-5, name  # identify estimates an output offset
        for case, (edit, _) in ISSUE_31_CASES.items():
            refused(save(tmp_path, _edit(doc, edit), name=f"{name}-t.json"))
    assert load_bundle(save(tmp_path, docs["identified-cb0"])).S.tolist() == np.eye(6).tolist()
    # deleting the offsets of a model that has them leaves an e0 (= C^+ y0) that zero offsets do not give
    refused(save(tmp_path, _edit(docs["identified-6"], lambda d: (d["model"].pop("u0"), d["model"].pop("y0")))),
            "model.equilibrium.e0 is not C^+ y0 - E u0")


def test_state_map_with_a_component_the_measurement_does_not_see_is_refused(tmp_path):
    """8 states: C S = [I3 0] and C A S = [0 I3] still hold after adding a null-space component of
    [C; C A] to S, but the map then moves states the measurement does not determine."""
    from helpers.sysid_bundles import sysid_bundles

    doc = sysid_bundles()["identified-8"]
    A, C = (np.array(doc["model"]["continuous"][k]) for k in "AC")
    O = np.vstack([C, C @ A])
    null = np.linalg.svd(O)[2][-1]  # O @ null = 0
    S = np.array(doc["model"]["state_map"]["S"])
    S_bad = S + 0.05 * np.outer(null, np.ones(6))
    assert np.abs(O @ S_bad - np.eye(6)).max() < 1e-9
    doc["model"]["state_map"]["S"] = S_bad.tolist()
    refused(save(tmp_path, doc), "model.state_map.S is not in the range of [C; C A]^T")


def test_writer_and_loader_share_one_state_map(paper_doc):
    from erg.bundle import equilibrium_of, state_map_of
    from sysid.deploy import bundle as writer

    assert writer.state_map_of is state_map_of and writer.equilibrium_of is equilibrium_of
    model = paper_doc["model"]
    A, B, C = (np.array(model["continuous"][k]) for k in "ABC")
    S, offset = state_map_of(A, C, None, model["state_basis"])
    assert S.tolist() == model["state_map"]["S"] and offset.tolist() == model["state_map"]["offset"]  # bit for bit
    E, e0 = equilibrium_of(A, B, C)
    assert E.tolist() == model["equilibrium"]["E"] and e0.tolist() == model["equilibrium"]["e0"]


# ---------------------------------------------------------------- issue 31 item 8: bundle numbers


@pytest.mark.parametrize("where", ["model.dt", "certificates[0].P[0][0]", "erg.kappa", "validation"])
def test_integer_beyond_the_double_range_is_a_bundle_error(tmp_path, paper_doc, where):
    doc = json.loads(json.dumps(paper_doc))
    set_leaf(doc, where, 10**400)  # what json.loads gives for the JSON integer 1000...0 (401 digits)
    path = save(tmp_path, doc)
    assert "1" + "0" * 400 in path.read_text()
    refused(path, "non-finite number", where, "beyond the range of a double")


@pytest.mark.parametrize("where, value, needle", [
    ("model.continuous.A[0][0]", "-0.0703", "model.continuous.A[0][0] must be a number, got str"),
    ("constraints.walls[0].c", [True, True, False], "constraints.walls[0].c[0] must be a number, got bool"),
    ("certificates[1].P[2][2]", True, "certificates[1].P[2][2] must be a number, got bool"),
    ("model.y0", ["0", "0", "0"], "model.y0[0] must be a number, got str"),
    ("model.state_map.offset[4]", None, "model.state_map.offset[4] must be a number, got NoneType"),
    ("erg.kappa", True, "erg.kappa must be a number, got bool"),
    ("model.dt", "0.008333333333333333", "model.dt must be a number, got str"),
    ("estimator.rate_hz", "120", "estimator.rate_hz must be a number, got str"),
    ("constraints.cylinders[0].radius", False, "constraints.cylinders[0].radius must be a number, got bool"),
])
def test_booleans_and_strings_where_numbers_belong_are_refused(tmp_path, paper_doc, where, value, needle):
    # numpy would take them: np.array(["1.0"], dtype=float) and np.array([True], dtype=float) convert
    assert np.array(["1.0"], dtype=float)[0] == 1.0 and np.array([True], dtype=float)[0] == 1.0
    doc = json.loads(json.dumps(paper_doc))
    set_leaf(doc, where, value)
    refused(save(tmp_path, doc), needle)


def test_frame_matrix_of_booleans_is_refused(tmp_path, paper_doc):
    ned = {"frame": "ned", "matrix": np.eye(3).tolist(), "datasets": [], "geofence": False}
    doc = json.loads(json.dumps(paper_doc))
    doc["frame"]["sources"] = [ned]
    assert load_bundle(save(tmp_path, doc)).frame["sources"] == [ned]
    doc["frame"]["sources"] = [dict(ned, matrix=(np.eye(3) == 1).tolist())]  # equal to the rotation as numbers
    refused(save(tmp_path, doc), "frame.sources[0].matrix[0][0] must be a number, got bool")


@pytest.mark.parametrize("rate, ok", [(1e-9, False), (1.0, False), (11.9, False), (12.5, True), (100.0, True),
                                      (120.0, True), (1000.0, True), (120e3, True), (1.3e5, False), (1e300, False)])
def test_estimator_rate_must_fit_the_model_sample_period(tmp_path, paper_doc, rate, ok):
    # the paper model: dt = 1/120 s; rate_hz * dt must lie in [0.1, 1000]
    doc = json.loads(json.dumps(paper_doc))
    assert doc["estimator"]["rate_hz"] * doc["model"]["dt"] == pytest.approx(1.0)  # what sysid writes
    doc["estimator"]["rate_hz"] = rate
    path = save(tmp_path, doc)
    if ok:
        assert load_bundle(path).estimator["rate_hz"] == rate
    else:
        refused(path, "estimator.rate_hz", "inconsistent with model.dt")


def _closest_to_the_net(bundle, steps=480, dt=1.0 / 120.0):
    """Fly the appendix model (the bundle's own A, B, C: the true plant) governed by ``bundle``, from
    0.85 m before the net at 1.7 m/s straight towards it, requested beyond it; the smallest signed
    distance to the net [m] (negative: crossed)."""
    from scipy.linalg import expm

    from erg import Governor

    A, B, C = (np.asarray(M, dtype=float) for M in (bundle.A, bundle.B, bundle.C))
    M = expm(np.block([[A, B], [np.zeros((3, 9))]]) * dt)
    Ad, Bd = M[:6, :6], M[:6, 6:]
    p0, v = np.array([0.1, 0.1, -1.0]), np.array([0.1, 0.1, -1.0])
    p_dot = 1.7 * np.array([-1.0, -1.0, 0.0]) / np.sqrt(2.0)
    x = np.concatenate([p0, np.linalg.solve(A[:3, 3:], p_dot - A[:3, :3] @ p0 - B[:3] @ v)])
    gov = Governor(bundle)
    gov.reset(v)
    closest = np.inf
    for _ in range(steps):
        v = gov.step(np.concatenate([C @ x, C @ (A @ x + B @ v)]), np.array([-1.0, -1.0, -1.0]), dt)
        x = Ad @ x + Bd @ v
        closest = min(closest, float(x[0] + x[1] + 1.0) / np.sqrt(2.0))
    return closest


def test_why_it_matters_the_tampered_maps_fly_through_the_net(tmp_path, paper_doc):
    """The two velocity-map cases, had they loaded: the governor misjudges the velocity and crosses."""
    import dataclasses

    pristine = load_bundle(save(tmp_path, paper_doc))
    assert _closest_to_the_net(pristine) > 0.03  # about 7 cm inside
    for edit in (_scale_velocity_rows, _offset_velocities):
        doc = _edit(paper_doc, edit)
        refused(save(tmp_path, doc, name="t.json"))
        m = doc["model"]["state_map"]
        tampered = dataclasses.replace(pristine, S=np.array(m["S"]), offset=np.array(m["offset"]))
        assert _closest_to_the_net(tampered) < -0.03, edit.__name__  # about 7 cm through it
