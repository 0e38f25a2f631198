"""Tests of sysid.deploy.bundle and the `synthesize` / `bundle` commands."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers.n4sid_data import ff_dataset, ff_segments
from helpers.schema import SCHEMA, conforms

from erg.bundle import content_digest, load_bundle
from sysid.deploy.bundle import (
    ErgParameters,
    build_bundle,
    state_map,
    validation_summary,
    write_bundle,
)
from sysid.certification.certificates import CertificatesFormatError, certify, read_certificates, write_certificates
from sysid.cli import main
from sysid.errors import InputError
from sysid.certification.geofence import load_geofence
from sysid.certification.lyapunov import SynthesisOptions
from sysid.identification.model import Matrices, StateSpaceModel, load_model

ROOT = Path(__file__).resolve().parents[3]
PAPER_MODEL = ROOT / "pipelines/models/paper-appendix.json"
PAPER_1 = ROOT / "pipelines/geofences/paper-1.toml"
PAPER_2 = ROOT / "pipelines/geofences/paper-2.toml"

METRICS = {  # the keys of a `sysid validate` metrics.json that the bundle summarises
    "fit_percent": {"x": 91.5, "y": 90.25, "z": 95.0},
    "fit_percent_mean": 92.25,
    "baselines": {"identity": {"x": 60.0, "y": 61.0, "z": 70.0}},
    "split": {"training": ["d:seg0"], "validation": ["d:seg1"]},
    "on_training": False,
    "model": {"path": "model.json", "sha256": "0" * 64},  # the model graded (bundle checks it against --model)
}


@pytest.fixture(scope="module")
def paper_certs(tmp_path_factory):
    model = load_model(PAPER_MODEL)
    fence = load_geofence(PAPER_2)
    options = SynthesisOptions("trace")
    certs = certify(model.continuous.A, model.continuous.C, fence, options)
    path = tmp_path_factory.mktemp("certs") / "certificates.json"
    write_certificates(path, model.continuous.A, model.continuous.C, fence, options, certs)
    return model, read_certificates(path)


def test_bundle_conforms_to_schema_and_loads(tmp_path, paper_certs):
    model, certs = paper_certs
    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps(METRICS))
    doc = build_bundle(model, certs, validation=validation_summary(metrics))
    schema = json.loads(SCHEMA.read_text())
    assert conforms(doc, schema) == []
    bad = json.loads(json.dumps(doc))
    del bad["erg"]["kappa"]
    bad["certificates"][0]["kind"] = "sphere"
    assert len(conforms(bad, schema)) == 2  # the checker can fail
    path = write_bundle(tmp_path / "bundle.json", doc)
    bundle = load_bundle(path)
    assert bundle.bundle_id == doc["bundle_id"] == content_digest(doc)
    np.testing.assert_array_equal(bundle.A, model.continuous.A)
    np.testing.assert_array_equal(bundle.certificates[0].P, certs.certificates[0].P)
    assert [w.name for w in bundle.walls] == ["net"] and [c.name for c in bundle.cylinders] == ["pipe"]
    assert (bundle.kappa, bundle.eta, bundle.zeta, bundle.delta) == (2.0, 0.05, 0.5, 0.4)
    assert bundle.estimator["rate_hz"] == pytest.approx(120.0)
    assert doc["validation"]["fit_percent"] == METRICS["fit_percent"]
    np.testing.assert_allclose(bundle.C @ bundle.S, np.hstack([np.eye(3), np.zeros((3, 3))]), atol=1e-12)
    # equilibrium map: the model-consistent x_bar(v) = -A^-1 B v (PAPER_NOTES: DC gain != I)
    v = np.array([0.3, -0.2, -1.0])
    np.testing.assert_allclose(bundle.E @ v + bundle.e0, -np.linalg.solve(bundle.A, bundle.B @ v), atol=1e-12)


def test_same_inputs_same_id_created_at_not_hashed(paper_certs):
    model, certs = paper_certs
    one = build_bundle(model, certs, created_at="2026-01-01T00:00:00Z")
    two = build_bundle(model, certs, created_at="2027-06-30T12:00:00Z")
    assert one["bundle_id"] == two["bundle_id"]
    assert one["created_at"] != two["created_at"]
    other = build_bundle(model, certs, erg=ErgParameters(kappa=3.0))
    assert other["bundle_id"] != one["bundle_id"]


def test_certificates_of_another_model_or_geofence_refused(paper_certs):
    model, certs = paper_certs
    c = model.continuous
    slower = StateSpaceModel(dt=model.dt, discrete=None, continuous=Matrices(0.9 * c.A, c.B, c.C, c.D))
    with pytest.raises(CertificatesFormatError, match="different model"):
        build_bundle(slower, certs)
    with pytest.raises(CertificatesFormatError, match="different geofence"):
        build_bundle(model, certs, geofence=load_geofence(PAPER_1))


def test_bad_erg_parameters_and_metrics(tmp_path, paper_certs):
    model, certs = paper_certs
    with pytest.raises(InputError, match="zeta: must exceed delta"):
        build_bundle(model, certs, erg=ErgParameters(zeta=0.3, delta=0.4))
    with pytest.raises(InputError, match="eta"):
        build_bundle(model, certs, erg=ErgParameters(eta=0.0))
    bad = tmp_path / "metrics.json"
    bad.write_text(json.dumps({"split": {}}))
    with pytest.raises(InputError, match="fit_percent"):
        validation_summary(bad)


def test_state_map_of_a_general_basis(paper_model, rng):
    A, B, C, D = paper_model
    T = rng.normal(size=(6, 6)) + 3 * np.eye(6)
    Ti = np.linalg.inv(T)
    model = StateSpaceModel(dt=None, discrete=None, continuous=Matrices(T @ A @ Ti, T @ B, C @ Ti, D))
    S, offset = state_map(model)
    Ct, At = model.continuous.C, model.continuous.A
    np.testing.assert_allclose(Ct @ S, np.hstack([np.eye(3), np.zeros((3, 3))]), atol=1e-9)
    x = rng.normal(size=6)
    np.testing.assert_allclose(S @ (np.concatenate([Ct @ x, Ct @ At @ x]) - offset), x, atol=1e-9)
    pv = StateSpaceModel(dt=None, discrete=None, continuous=Matrices(A, B, C, D), state_basis="position-velocity")
    S, offset = state_map(pv)
    np.testing.assert_array_equal(S, np.eye(6))


def run_cli(capsys, *argv):
    """``sysid ARGV`` through the command line's own entry in this process: (exit code, stderr)."""
    capsys.readouterr()
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def test_cli_synthesize_bundle_same_id(tmp_path):
    out = tmp_path / "synth"
    assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(PAPER_2), "--out", str(out)]) == 0
    certs = json.loads((out / "certificates.json").read_text())
    assert [c["name"] for c in certs["certificates"]] == ["net", "pipe"]
    ids = []
    for name in ("a.json", "b.json"):
        assert main(["bundle", "--model", str(PAPER_MODEL), "--certificates", str(out),
                     "--out", str(tmp_path / name), "--geofence", str(PAPER_2)]) == 0
        ids.append(load_bundle(tmp_path / name).bundle_id)
    assert ids[0] == ids[1]


def test_cli_errors_are_one_line_and_leave_nothing(tmp_path, capsys):
    out = tmp_path / "synth"
    assert main(["synthesize", str(PAPER_MODEL), "--geofence", str(PAPER_1), "--out", str(out)]) == 0
    code, err = run_cli(capsys, "bundle", "--model", PAPER_MODEL, "--certificates", out, "--out", tmp_path / "b.json",
                        "--geofence", PAPER_2)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "different geofence" in err
    assert not (tmp_path / "b.json").exists()
    unstable = json.loads(PAPER_MODEL.read_text())
    unstable["continuous"]["A"][0][0] = 5.0
    bad_model = tmp_path / "unstable.json"
    bad_model.write_text(json.dumps(unstable))
    code, err = run_cli(capsys, "synthesize", bad_model, "--geofence", PAPER_1, "--out", tmp_path / "u")
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "not Hurwitz" in err
    assert not (tmp_path / "u").exists()
    bad_fence = tmp_path / "fence.toml"
    bad_fence.write_text('[[wall]]\nname = "w"\nc = [0, 0, 0]\nd = 1.0\n')
    code, err = run_cli(capsys, "synthesize", PAPER_MODEL, "--geofence", bad_fence, "--out", tmp_path / "g")
    assert code == 2 and str(bad_fence) in err and "normalised" in err


def test_continuous_only_model_without_dt(tmp_path, capsys):
    doc = json.loads(PAPER_MODEL.read_text())
    del doc["dt"]
    model = tmp_path / "no-dt.json"
    model.write_text(json.dumps(doc))
    out = tmp_path / "synth"
    assert main(["synthesize", str(model), "--geofence", str(PAPER_1), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["bundle", "--model", str(model), "--certificates", str(out), "--out", str(tmp_path / "b.json")]) == 2
    err = capsys.readouterr().err
    assert str(model) in err and "dt is needed" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "b.json").exists()


# -- a model identified with velocity feed-forward and an input delay ----------------------


@pytest.fixture(scope="module")
def ff_delay_model():
    from sysid.identification.identify import identify

    segs = ff_segments(np.random.default_rng(61), n_segments=3, seconds=20.0, delay=2)
    return identify([ff_dataset(s, sha) for s, sha in zip(segs, "klm")], order=6,
                    inputs=("position", "velocity"), delay=2)


def test_bundle_of_a_feedforward_model_is_the_zero_feedforward_system(ff_delay_model, tmp_path):
    from erg.governor import Governor
    from sysid.identification.realization import c2d_zoh

    from sysid.identification.delay import undelay

    model = ff_delay_model
    assert model.n_inputs == 6 and model.order == 6 + 2 * 2 * 3
    fence = load_geofence(PAPER_1)
    # certificates of the model with its 12 delay states: refused, naming the fix
    A, C = model.continuous.A, model.continuous.C
    path = write_certificates(tmp_path / "full.json", A, C, fence, SynthesisOptions(),
                              certify(A, C, fence, SynthesisOptions(objective="lyapunov")))
    with pytest.raises(CertificatesFormatError, match="input-delay states.*re-run sysid synthesize"):
        build_bundle(model, read_certificates(path), geofence=fence)
    plant, delays = undelay(model)
    assert plant.order == 6 and delays == (2,) * 6
    A, C = plant.continuous.A, plant.continuous.C
    path = write_certificates(tmp_path / "certificates.json", A, C, fence, SynthesisOptions(),
                              certify(A, C, fence, SynthesisOptions()))
    doc = build_bundle(model, read_certificates(path), geofence=fence, created_at="2026-01-01T00:00:00Z")
    out = write_bundle(tmp_path / "bundle.json", doc)
    b = load_bundle(out)  # the flight-side loader: the 6-state plant, 3 inputs, and the delay
    assert doc["schema_version"].startswith("2.") and b.n_states == 6
    np.testing.assert_allclose(b.input_delay, 2 * model.dt, rtol=1e-12)
    pos = [0, 1, 2]
    np.testing.assert_array_equal(b.B, plant.continuous.B[:, pos])
    np.testing.assert_array_equal(b.A, A)
    np.testing.assert_allclose(b.E, -np.linalg.solve(A, plant.continuous.B[:, pos]), atol=1e-12)
    dc = np.asarray(doc["model"]["dc_gain"])
    np.testing.assert_allclose(dc, model.dc_gain()[:, pos], atol=1e-12)
    np.testing.assert_allclose(np.diag(dc), 1.0, atol=0.02)
    # both blocks describe one system: the discrete block is the ZOH of the continuous one
    Ad, Bd = c2d_zoh(b.A, b.B, b.dt)
    np.testing.assert_allclose(b.Ad, Ad, atol=1e-12)
    np.testing.assert_allclose(b.Bd, Bd, atol=1e-12)
    m = doc["model"]
    assert m["inputs"] == ["ref_x", "ref_y", "ref_z"] and m["identified_inputs"][3:] == ["ref_vx", "ref_vy", "ref_vz"]
    assert m["feedforward"]["velocity"] == "zero" and "ZERO velocity" in m["feedforward"]["requirement"]
    assert m["delay"]["x"]["samples"] == 2
    assert conforms(doc, json.loads(SCHEMA.read_text())) == []
    # the governor runs on it: a state at the equilibrium of the current reference is admissible
    gov = Governor(b)
    v0 = np.array([0.0, 0.0, -1.0])
    gov.reset(v0)
    v = gov.step(np.concatenate([v0, np.zeros(3)]), np.array([0.2, 0.1, -1.0]), b.dt)
    assert gov.diagnostics.status == "ok" and np.all(np.isfinite(v))
