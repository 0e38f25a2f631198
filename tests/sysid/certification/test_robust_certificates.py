"""Robust certificates (sysid.certification.robust): a common P over a model set, the geofence
tightened for the set's mismatch and a reference disturbance w, the bundle's robust section.

Truth: the seed paper's appendix model flown on simulated step flights at 40 Hz
(tests/helpers/validation_data.py), identified (decoupled, 6 states) on four of five, and its
leave-one-flight-out set.  Checks are eigenvalues and closed-loop distances, never solver status.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from helpers.robust_flights import PAPER_2, appendix_set, distances, fly_member

import erg
from sysid.certification.certificates import CertificateSet, certify, cover_for, read_certificates, \
    write_certificates
from sysid.certification.lyapunov import SynthesisOptions
from sysid.certification.robust import in_nominal_basis, scenario_epsilon, scenario_samples, section_problem
from sysid.certification.stage import SynthesizeOptions, certify_robust
from sysid.cli import main
from sysid.deploy.bundle import ErgParameters, build_bundle, write_bundle
from sysid.errors import InfeasibleSynthesis
from sysid.identification.model import Matrices
from sysid.identification.uncertainty import ModelSet

W = 0.02  # certified reference disturbance per axis [m]


@pytest.fixture(scope="module")
def case():
    """The set and its robust certificates (helpers.robust_flights.appendix_set: built once per process,
    tests/erg/test_c_robust.py flies the same)."""
    return appendix_set(W)


def _bundle(model, fence, certs, robust=None, erg_params=ErgParameters(), geofence=None):
    c = model.continuous
    cset = CertificateSet(c.A, c.C, fence, SynthesisOptions(), tuple(certs), robust=robust)
    return build_bundle(model, cset, geofence=geofence, erg=erg_params, created_at="2026-01-01T00:00:00Z")


def test_the_common_P_satisfies_every_models_lmi_with_the_decay_it_states(case):
    sib = in_nominal_basis(case["mset"])
    assert sib.n_models == case["mset"].n_models + 1  # the nominal model is a member
    for A_own, A in zip([case["model"].continuous.A] + [m.continuous.A for m in case["mset"].models], sib.A):
        assert np.allclose(np.sort_complex(np.linalg.eigvals(A)), np.sort_complex(np.linalg.eigvals(A_own)),
                           atol=1e-8)  # the change of basis keeps every model's poles
    C = case["model"].continuous.C
    for cert, con, entry in zip(case["certs"], case["tight"].constraints, case["section"]["constraints"]):
        P = cert.P
        alpha = entry["alpha"]
        assert alpha > 0
        for A in sib.A:  # A_i^T P + P A_i <= -alpha P, by eigenvalues
            L = A.T @ P + P @ A + alpha * P
            assert np.max(np.linalg.eigvalsh(0.5 * (L + L.T))) <= 1e-7 * np.max(np.linalg.eigvalsh(P))
        G = cover_for(C, con)
        assert np.min(np.linalg.eigvalsh(P - G.T @ G)) >= -1e-9
        assert np.min(np.linalg.eigvalsh(P)) > 0


def test_the_tightened_constraints_lie_inside_the_nominal_ones(case):
    sec, tight = case["section"], case["tight"]
    by_name = {e["name"]: e for e in sec["constraints"]}
    net, pipe = by_name["net"], by_name["pipe"]
    assert net["original_d"] == 1.0 and net["d"] < 1.0 and pipe["radius"] > 0.045
    assert [w.name for w in tight.walls][0] == "net" and tight.cylinders[0].radius == pipe["radius"]
    assert net["d"] == pytest.approx(1.0 - np.sqrt(2.0) * net["tightening"], abs=1e-12)
    for e in sec["constraints"]:
        assert 0.0 < e["tightening"] < 0.2  # a margin, of the size of w and the set's spread, not a room
        assert e["gamma_w"] == pytest.approx((2 * e["sigma"] / e["alpha"]) ** 2)
    # the reference box the claim covers is enforced: the paper's single wall bounds nothing, so six walls
    assert sec["reference_box"]["added_walls"] == ["reach-x-min", "reach-x-max", "reach-y-min", "reach-y-max",
                                                   "reach-z-min", "reach-z-max"]
    assert section_problem(sec, tight) == ""
    assert "for every model in this set" in sec["claim"] and "20.0" in sec["claim"]
    assert "admissible side of each wall" in sec["claim"] and len(sec["set"]["sha256"]) == 64
    # robustness costs margin: no disturbance and one model gives a smaller tightening than the set
    alone = ModelSet(nominal=case["model"], models=(case["model"],), method="leave-one-flight-out")
    _, _, sec0 = certify_robust(alone, case["fence"], [0.0, 0.0, 0.0])
    assert all(e0["tightening"] < 1e-6 < e["tightening"] for e0, e in zip(sec0["constraints"], sec["constraints"]))


def test_the_disturbance_ellipsoid_holds_and_is_not_loose(case):
    """Held v, plant = each model of the set from the NOMINAL equilibrium, w at a corner: the error to the
    nominal equilibrium stays within sqrt(gamma_w) in the P norm (the invariance the tightening rests on),
    and reaches a fair part of it (the bound is not vacuous)."""
    sib = in_nominal_basis(case["mset"])
    cert, entry = case["certs"][0], case["section"]["constraints"][0]
    P, gamma = cert.P, entry["gamma_w"]
    h, worst = 0.01, 0.0
    lo, hi = np.array(case["section"]["reference_box"]["lo"]), np.array(case["section"]["reference_box"]["hi"])
    vs = np.array([lo * 0.9, hi * 0.9, [-0.5, 0.5, -1.2]])
    corners = W * np.array([[1, 1, 1], [-1, 1, -1], [1, -1, 1]], float)
    for A, B, R, r0 in zip(sib.A, sib.B, sib.R, sib.r0):
        # every (v, corner) pair of this model at once: columns of F and E
        F = np.array([R @ v + r0 + B @ c for v in vs for c in corners]).T  # (n, 9)
        E = np.zeros_like(F)
        Ad = np.eye(A.shape[0]) + h * A  # e' = A e + f, forward Euler at 10 ms, 30 s
        for _ in range(3000):
            E = Ad @ E + h * F
            worst = max(worst, float(np.sqrt(np.max(np.einsum("ij,ik,kj->j", E, P, E)))))
    assert worst <= np.sqrt(gamma)
    assert worst >= 0.05 * np.sqrt(gamma), (worst, np.sqrt(gamma))


@pytest.mark.parametrize("requests, direction", [([(-1.0, -1.0, -1.2)], (-1.0, -1.0, 0.0)),
                                                 ([(0.0, 0.0, -0.9), (-1.0, 1.2, -0.9)], None)])
def test_a_robust_bundle_loads_and_flies_every_model_of_the_set_without_violation(case, tmp_path, requests,
                                                                                  direction):
    doc = _bundle(case["model"], case["tight"], case["certs"], case["section"], geofence=case["fence"],
                  erg_params=ErgParameters(delta=0.01, zeta=0.3))
    path = write_bundle(tmp_path / "bundle.json", doc)
    b = erg.load_bundle(path)
    assert b.schema_version == "1.3.0" and b.robust["set"]["n_models"] == 5
    walls = [(w["c"], w["d"]) for w in PAPER_2["walls"]]
    cyls = [(c["center"], c["radius"]) for c in PAPER_2["cylinders"]]
    for i, m in enumerate((case["model"],) + case["mset"].models):
        p, _ = fly_member(erg.Governor(b), m, requests, w=[W] * 3, direction=direction, seconds_each=8.0, seed=i)
        d = distances(p, walls, cyls)
        assert d.min() > 0.0, (i, d.min(axis=0))
        # the tightened constraints the governor enforces are kept too, up to the disturbance's worst effect
        tight = distances(p, [(w.c, w.d) for w in b.walls[:1]], [(c.center, c.radius) for c in b.cylinders])
        assert tight.min() > -max(e["tightening"] for e in b.robust["constraints"])


def test_a_bundle_without_robust_section_keeps_schema_1_2_and_a_tampered_section_is_refused(case, tmp_path):
    nominal = certify(case["model"].continuous.A, case["model"].continuous.C, case["fence"])
    plain = _bundle(case["model"], case["fence"], nominal)
    assert plain["schema_version"] == "1.2.0" and "robust" not in plain
    doc = _bundle(case["model"], case["tight"], case["certs"], case["section"])
    bad = json.loads(json.dumps(doc))
    bad["robust"]["constraints"][0]["tightening"] *= 0.5  # claims less tightening than the wall has
    bad["bundle_id"] = erg.bundle.content_digest(bad)
    with pytest.raises(erg.bundle.BundleError, match="robust: constraints\\[0\\] \\(net\\)"):
        erg.load_bundle(write_bundle(tmp_path / "bad.json", bad))
    old = json.loads(json.dumps(doc))
    old["schema_version"] = "1.2.0"
    old["bundle_id"] = erg.bundle.content_digest(old)
    with pytest.raises(erg.bundle.BundleError, match="needs schema 1.3"):
        erg.load_bundle(write_bundle(tmp_path / "old.json", old))


def test_certificates_json_round_trip_and_the_original_geofence_for_bundle(case, tmp_path):
    c = case["model"].continuous
    path = write_certificates(tmp_path / "certificates.json", c.A, c.C, case["tight"], SynthesisOptions(),
                              case["certs"], (), case["section"])
    cs = read_certificates(path)
    assert cs.robust["claim"] == case["section"]["claim"]
    assert [w.d for w in cs.geofence.walls] == [w.d for w in case["tight"].walls]
    doc = build_bundle(case["model"], cs, geofence=case["fence"])  # --geofence names the ORIGINAL geofence
    assert doc["robust"]["original_geofence"]["walls"][0]["d"] == 1.0
    edited = json.loads(path.read_text())
    edited["geofence"]["walls"][0]["d"] = 1.0  # the wall put back, the section unchanged
    path.write_text(json.dumps(edited))
    with pytest.raises(Exception, match="robust: constraints\\[0\\]"):
        read_certificates(path)


def _pd_model(model, kx):
    """A 6-state model on [p; p_dot] (C = [I 0]): x axis ``p'' = kx (v - p) - 0.05 p'``, y and z the paper's."""
    K, Dm = np.diag([kx, 0.5, 0.8]), np.diag([0.05, 0.5, 0.4])
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [-K, -Dm]])
    B = np.vstack([np.zeros((3, 3)), K])
    C = np.hstack([np.eye(3), np.zeros((3, 3))])
    return dataclasses.replace(model, continuous=Matrices(A, B, C, np.zeros((3, 3))), discrete=None,
                               u0=np.zeros(3), y0=np.zeros(3))


def test_a_set_without_common_lyapunov_matrix_is_refused_naming_what_helps(case):
    """Two lightly damped x axes an octave and a half apart (stiffness 1 and 30): each is Hurwitz, no
    quadratic Lyapunov function decays for both at once; the refusal says so in one line."""
    bad = ModelSet(nominal=_pd_model(case["model"], 1.0), models=(_pd_model(case["model"], 30.0),),
                   method="leave-one-flight-out")
    with pytest.raises(InfeasibleSynthesis) as err:
        certify_robust(bad, case["fence"], [W] * 3)
    msg = str(err.value)
    assert "\n" not in msg and "no common Lyapunov matrix" in msg, msg
    assert "fewer states" in msg and "more flights" in msg


def test_the_scenario_bound_matches_its_closed_form():
    # d = 1: P(violation > eps) <= (1 - eps)^N, so eps = 1 - beta^(1/N)
    for N in (10, 50, 200):
        assert scenario_epsilon(N, 1, 1e-3) == pytest.approx(1 - 1e-3 ** (1 / N), rel=1e-9)
    assert scenario_epsilon(10, 22, 1e-3) == 1.0  # fewer samples than decision variables: no confidence
    n = scenario_samples(0.05, 22, 1e-3)
    assert scenario_epsilon(n, 22, 1e-3) <= 0.05 < scenario_epsilon(n - 1, 22, 1e-3)


def test_options_are_declared_once_for_flag_and_pipeline_key():
    keys = SynthesizeOptions.keys()
    assert {"robust_from", "robust_reach", "robust_clearance"} <= keys
    from sysid.errors import ParameterError

    with pytest.raises(ParameterError, match="robust_reach"):
        SynthesizeOptions(robust_reach=0.0).validated()


def test_cli_synthesize_robust_from_metrics_and_its_one_line_refusal(case, tmp_path, capsys):
    """``sysid synthesize MODEL --geofence G --robust-from METRICS``: the set recomputed from the datasets
    validate read, the tightening printed; a w the geofence cannot absorb: one line, exit 2."""
    from sysid.digest import file_sha256

    data = []
    for i, ds in enumerate(case["flights"]):
        d = tmp_path / f"f{i}"
        ds.save(d)
        data.append(str(d))
    model_path = tmp_path / "model.json"
    case["model"].save(model_path)
    summary = case["mset"].summary()
    fence = tmp_path / "fence.toml"
    fence.write_text('start = [0.0, 0.0, 0.0]\n[[wall]]\nname = "net"\nc = [1.0, 1.0, 0.0]\nd = 1.0\n'
                     '[[cylinder]]\nname = "pipe"\ncenter = [-0.6, 0.6]\nradius = 0.045\n')

    def metrics(w):
        m = tmp_path / f"metrics-{w}.json"
        m.write_text(json.dumps({
            "model": {"sha256": file_sha256(model_path)}, "inputs": {"datasets": data},
            "error_bound": {a: {"max_abs_error": 0.01, "p99_abs_error": 0.005, "w": w} for a in "xyz"},
            "uncertainty": summary, "fit_percent": {"x": 99, "y": 99, "z": 99}}))
        return m

    def run(model, w, out):
        """``sysid synthesize`` in this process (the command line's own entry, its exit code and output)."""
        capsys.readouterr()
        code = main(["synthesize", str(model), "--geofence", str(fence), "--robust-from", str(metrics(w)),
                     "--out", str(tmp_path / out)])
        return code, capsys.readouterr()

    code, ok = run(model_path, W, "robust")
    assert code == 0, ok.err
    assert "robust: tightened" in ok.out and "for every model in this set" in ok.out
    cs = read_certificates(tmp_path / "robust" / "certificates.json")
    assert cs.robust["set"]["n_models"] == 5
    assert cs.geofence.walls[0].d == pytest.approx(case["tight"].walls[0].d, abs=1e-6)
    assert cs.robust["from"]["metrics_sha256"] == file_sha256(tmp_path / f"metrics-{W}.json")
    other = tmp_path / "other.json"
    dataclasses.replace(case["model"], y0=case["model"].y0 + 1e-3).save(other)
    code, graded = run(other, W, "other")
    assert code == 2 and "grades another model" in graded.err and not (tmp_path / "other").exists()
    code, refused = run(model_path, 2.0, "refused")  # 2 m of disturbance: the tightened geofence excludes its own start
    assert code == 2
    lines = refused.err.strip().splitlines()
    assert len(lines) == 1 and "excludes its own start" in lines[0] and "more flights" in lines[0]
    assert not (tmp_path / "refused").exists()
