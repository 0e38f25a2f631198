"""The Python front door checks its arguments the way the command line does (issue 26, item 6).

A table of hostile inputs per public name of ``sysid`` (``sysid.api`` and the
lazy names of ``sysid/__init__.py``): wrong types, NaN and inf, negative or
zero rates, empty lists and arrays, wrong shapes, unknown keywords.  Each must
raise a TypeError, a ValueError or the project's own error (``sysid.errors``,
whose ``InputError`` is a ValueError) whose message names the offending
argument; never an AttributeError, a numpy or scipy error from deep inside, a
leaked RuntimeWarning, a silent result, or a file written.
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import sysid
from sysid.errors import InfeasibleSynthesis, InputError, NotFittedError

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data"
FENCE = ROOT / "pipelines" / "geofences" / "paper-1.toml"
NAN, INF = math.nan, math.inf


@pytest.fixture(scope="module")
def ctx():
    """Valid objects of every stage: two flights, a model, its certificates, a validation."""
    ds = [sysid.ingest(DATA / "flight-01.mcap"), sysid.ingest(DATA / "flight-04.mcap")]
    model = sysid.identify(ds, order=6)
    certs = sysid.certify(model, FENCE)
    result = sysid.validate(model, ds, disturbance_bound=False, uncertainty="none")  # no test here reads them
    rng = np.random.default_rng(0)
    u = rng.standard_normal((600, 3))
    return {"ds": ds, "model": model, "certs": certs, "result": result, "u": u, "y": np.cumsum(u, 0) * 0.01}


def _with_continuous_a(model, a):
    return dataclasses.replace(model, continuous=dataclasses.replace(model.continuous, A=a))


def _nan_a(model):
    a = np.array(model.continuous.A, dtype=float)
    a[0, 0] = NAN
    return _with_continuous_a(model, a)


PHRASES = {"fit", "continuous"}
"""Expected fragments that are words of the message, not the argument it starts with."""


def _fragment(names: str) -> str:
    """An argument's name is expected as ``name:`` (``InputError``'s ``source: problem``); else the phrase."""
    return names + ":" if re.fullmatch(r"[A-Za-z_]+(\[\d+\])?", names) and names not in PHRASES else names


# (case id, call(ctx), the argument the message must name, or a phrase it must hold)
CASES = [
    # ingest
    ("ingest:none", lambda c: sysid.ingest(None), "log"),
    ("ingest:int", lambda c: sysid.ingest(3), "log"),
    ("ingest:bytes", lambda c: sysid.ingest(b"data/flight-01.mcap"), "log"),
    ("ingest:empty-list", lambda c: sysid.ingest([]), "log"),
    ("ingest:none-in-list", lambda c: sysid.ingest([DATA / "flight-01.mcap", None]), "log[1]"),
    ("ingest:missing", lambda c: sysid.ingest("no-such-log.mcap"), "no-such-log.mcap"),
    ("ingest:rate-negative", lambda c: sysid.ingest(DATA / "flight-01.mcap", rate=-1), "rate"),
    ("ingest:rate-nan", lambda c: sysid.ingest(DATA / "flight-01.mcap", rate=NAN), "rate"),
    ("ingest:rate-inf", lambda c: sysid.ingest(DATA / "flight-01.mcap", rate=INF), "rate"),
    ("ingest:rate-absurd", lambda c: sysid.ingest(DATA / "flight-01.mcap", rate=1e9), "rate"),
    ("ingest:kf-r-nan", lambda c: sysid.ingest(DATA / "flight-01.mcap", kf_r=NAN), "kf_r"),
    ("ingest:flag-text", lambda c: sysid.ingest(DATA / "flight-01.mcap", drop_duplicates="yes please"),
     "drop_duplicates"),
    ("ingest:unknown-keyword", lambda c: sysid.ingest(DATA / "flight-01.mcap", rat=100), "rat"),
    ("ingest:out-int", lambda c: sysid.ingest(DATA / "flight-01.mcap", out=3), "out"),
    ("ingest:progress-int", lambda c: sysid.ingest(DATA / "flight-01.mcap", progress=3), "progress"),
    # identify
    ("identify:none", lambda c: sysid.identify(None), "datasets"),
    ("identify:empty-list", lambda c: sysid.identify([]), "datasets"),
    ("identify:int-in-list", lambda c: sysid.identify([c["ds"][0], 3]), "datasets[1]"),
    ("identify:array", lambda c: sysid.identify(np.zeros((100, 3))), "datasets"),
    ("identify:a-model", lambda c: sysid.identify(c["model"]), "datasets"),
    ("identify:order-negative", lambda c: sysid.identify(c["ds"], order=-1), "order"),
    ("identify:order-nan", lambda c: sysid.identify(c["ds"], order=NAN), "order"),
    ("identify:order-absurd", lambda c: sysid.identify(c["ds"], order=999), "order"),
    ("identify:order-axis-absurd", lambda c: sysid.identify(c["ds"], order={"x": 2, "y": 2, "z": 400}), "order"),
    ("identify:flag-text", lambda c: sysid.identify(c["ds"], cb_zero="no"), "cb_zero"),
    ("identify:unknown-keyword", lambda c: sysid.identify(c["ds"], ordr=6), "ordr"),
    ("identify:progress-int", lambda c: sysid.identify(c["ds"], progress=3), "progress"),
    # validate
    ("validate:model-none", lambda c: sysid.validate(None, c["ds"]), "model"),
    ("validate:model-dict", lambda c: sysid.validate({"A": [[1.0]]}, c["ds"]), "model"),
    ("validate:swapped", lambda c: sysid.validate(c["ds"], c["model"]), "model"),
    ("validate:datasets-empty", lambda c: sysid.validate(c["model"], []), "datasets"),
    ("validate:datasets-int", lambda c: sysid.validate(c["model"], [3]), "datasets[0]"),
    ("validate:datasets-array", lambda c: sysid.validate(c["model"], np.zeros((5, 3))), "datasets"),
    ("validate:confidence-nan", lambda c: sysid.validate(c["model"], c["ds"], confidence=NAN), "confidence"),
    ("validate:confidence-above-1", lambda c: sysid.validate(c["model"], c["ds"], confidence=2), "confidence"),
    ("validate:max-lag-negative", lambda c: sysid.validate(c["model"], c["ds"], max_lag=-1), "max_lag"),
    ("validate:flag-text", lambda c: sysid.validate(c["model"], c["ds"], on_training="yes please"), "on_training"),
    ("validate:nan-model", lambda c: sysid.validate(dataclasses.replace(c["model"], discrete=dataclasses.replace(
        c["model"].discrete, A=np.full_like(np.asarray(c["model"].discrete.A), NAN))), c["ds"]), "discrete.A"),
    # compare
    ("compare:models-none", lambda c: sysid.compare(None, c["ds"]), "models"),
    ("compare:models-empty", lambda c: sysid.compare([], c["ds"]), "models"),
    ("compare:models-int", lambda c: sysid.compare([c["model"], 3], c["ds"]), "models[1]"),
    ("compare:datasets-empty", lambda c: sysid.compare([c["model"]], []), "datasets"),
    ("compare:datasets-int", lambda c: sysid.compare([c["model"]], [3]), "datasets[0]"),
    ("compare:names-count", lambda c: sysid.compare([c["model"]], c["ds"], names="a,b"), "names"),
    ("compare:names-same", lambda c: sysid.compare([c["model"], c["model"]], c["ds"], names="a,a"), "names"),
    ("compare:max-lag-negative", lambda c: sysid.compare([c["model"]], c["ds"], max_lag=-1), "max_lag"),
    ("compare:unknown-option", lambda c: sysid.compare([c["model"]], c["ds"], fast=True), "fast"),
    # a pipeline file: sysid.run, sysid.status
    ("run:pipeline-int", lambda c: sysid.run(3), "pipeline"),
    ("run:pipeline-missing", lambda c: sysid.run("no-such-pipeline.toml"), "no-such-pipeline.toml"),
    ("run:stage-int", lambda c: sysid.run("no-such-pipeline.toml", 3), "stages[0]"),
    ("status:pipeline-int", lambda c: sysid.status(3), "pipeline"),
    ("status:pipeline-missing", lambda c: sysid.status("no-such-pipeline.toml"), "no-such-pipeline.toml"),
    # certify
    ("certify:model-none", lambda c: sysid.certify(None, FENCE), "model"),
    ("certify:model-a-dataset", lambda c: sysid.certify(c["ds"][0], FENCE), "model"),
    ("certify:geofence-none", lambda c: sysid.certify(c["model"], None), "geofence"),
    ("certify:geofence-dict", lambda c: sysid.certify(c["model"], {"wall": []}), "geofence"),
    ("certify:geofence-missing", lambda c: sysid.certify(c["model"], "no-such-fence.toml"), "no-such-fence.toml"),
    ("certify:nan-model", lambda c: sysid.certify(_nan_a(c["model"]), FENCE), "continuous.A"),
    ("certify:wrong-shape-model", lambda c: sysid.certify(_with_continuous_a(c["model"], np.eye(3)), FENCE),
     "continuous"),
    ("certify:unstable-model", lambda c: sysid.certify(_with_continuous_a(
        c["model"], np.asarray(c["model"].continuous.A) + 5 * np.eye(len(c["model"].continuous.A))), FENCE),
     "is not Hurwitz"),
    ("certify:eps-negative", lambda c: sysid.certify(c["model"], FENCE, eps=-1), "eps"),
    ("certify:eps-nan", lambda c: sysid.certify(c["model"], FENCE, eps=NAN), "eps"),
    ("certify:objective", lambda c: sysid.certify(c["model"], FENCE, objective="max"), "objective"),
    # bundle
    ("bundle:model-int", lambda c: sysid.bundle(3, c["certs"]), "model"),
    ("bundle:swapped", lambda c: sysid.bundle(c["certs"], c["model"]), "model"),
    ("bundle:certificates-none", lambda c: sysid.bundle(c["model"], None), "certificates"),
    ("bundle:certificates-dict", lambda c: sysid.bundle(c["model"], {}), "certificates"),
    ("bundle:certificates-of-another-model", lambda c: sysid.bundle(
        _with_continuous_a(c["model"], 1.1 * np.asarray(c["model"].continuous.A)), c["certs"]), "certificates"),
    ("bundle:nan-model", lambda c: sysid.bundle(_nan_a(c["model"]), c["certs"]), "continuous.A"),
    ("bundle:validation-int", lambda c: sysid.bundle(c["model"], c["certs"], validation=3), "validation"),
    ("bundle:validation-list", lambda c: sysid.bundle(c["model"], c["certs"], validation=[]), "validation"),
    ("bundle:validation-empty", lambda c: sysid.bundle(c["model"], c["certs"], validation={}), "validation"),
    ("bundle:validation-nan", lambda c: sysid.bundle(c["model"], c["certs"], validation={
        **c["result"].metrics(), "fit_percent": {"x": NAN, "y": 90.0, "z": 90.0}}), "validation"),
    ("bundle:validation-text-fit", lambda c: sysid.bundle(c["model"], c["certs"], validation={
        **c["result"].metrics(), "fit_percent": {"x": "high", "y": 90.0, "z": 90.0}}), "validation: fit_percent"),
    ("bundle:kappa-nan", lambda c: sysid.bundle(c["model"], c["certs"], kappa=NAN), "kappa"),
    ("bundle:kappa-negative", lambda c: sysid.bundle(c["model"], c["certs"], kappa=-1), "kappa"),
    ("bundle:kappa-bool", lambda c: sysid.bundle(c["model"], c["certs"], kappa=True), "kappa"),
    ("bundle:rate-zero", lambda c: sysid.bundle(c["model"], c["certs"], rate=0), "rate"),
    ("bundle:rate-negative", lambda c: sysid.bundle(c["model"], c["certs"], rate=-100), "rate"),
    ("bundle:rate-inf", lambda c: sysid.bundle(c["model"], c["certs"], rate=INF), "rate"),
    ("bundle:flag-text", lambda c: sysid.bundle(c["model"], c["certs"], accept_below_thresholds="sure"),
     "accept_below_thresholds"),
    ("bundle:out-int", lambda c: sysid.bundle(c["model"], c["certs"], out=3), "out"),
    # design
    ("design:none", lambda c: sysid.design(None), "geofence"),
    ("design:int", lambda c: sysid.design(3), "geofence"),
    ("design:amplitude-negative", lambda c: sysid.design(FENCE, amplitude=-1), "amplitude"),
    ("design:amplitude-nan", lambda c: sysid.design(FENCE, amplitude=NAN), "amplitude"),
    ("design:bandwidth-inf", lambda c: sysid.design(FENCE, bandwidth=INF), "bandwidth"),
    ("design:rate-zero", lambda c: sysid.design(FENCE, rate=0), "rate"),
    ("design:center-nan", lambda c: sysid.design(FENCE, center=[NAN, 0.0, -1.0]), "center"),
    ("design:center-short", lambda c: sysid.design(FENCE, center=[0.0, 0.0]), "center"),
    ("design:flag-text", lambda c: sysid.design(FENCE, feedforward="maybe"), "feedforward"),
    # loaders
    ("load_model:none", lambda c: sysid.load_model(None), "path"),
    ("load_model:int", lambda c: sysid.load_model(3), "path"),
    ("load_model:a-model", lambda c: sysid.load_model(c["model"]), "path"),
    ("load_model:missing", lambda c: sysid.load_model("no-such-model.json"), "no-such-model.json"),
    ("load_model:a-log", lambda c: sysid.load_model(DATA / "flight-01.mcap"), "flight-01.mcap"),
    ("load_geofence:none", lambda c: sysid.load_geofence(None), "path"),
    ("load_geofence:list", lambda c: sysid.load_geofence([FENCE]), "path"),
    ("load_geofence:a-log", lambda c: sysid.load_geofence(DATA / "flight-01.mcap"), "flight-01.mcap"),
    ("load_dataset:none", lambda c: sysid.load_dataset(None), "path"),
    ("load_dataset:int", lambda c: sysid.load_dataset(3), "path"),
    ("load_dataset:a-log", lambda c: sysid.load_dataset(DATA / "flight-01.mcap"), "flight-01.mcap"),
    # N4SID
    ("N4SID:fit-none", lambda c: sysid.N4SID().fit(None), "data"),
    ("N4SID:fit-int", lambda c: sysid.N4SID().fit(3), "data"),
    ("N4SID:fit-a-path", lambda c: sysid.N4SID().fit(str(DATA / "flight-01.mcap")), "data"),
    ("N4SID:fit-empty-list", lambda c: sysid.N4SID().fit([]), "data"),
    ("N4SID:fit-no-samples", lambda c: sysid.N4SID(order=3).fit(np.zeros((0, 3)), np.zeros((0, 3)), dt=0.01), "u"),
    ("N4SID:fit-no-channels", lambda c: sysid.N4SID(order=3).fit(c["u"][:, :0], c["y"], dt=0.01), "u"),
    ("N4SID:fit-one-empty-segment", lambda c: sysid.N4SID(order=3).fit(
        [c["u"], c["u"][:0]], [c["y"], c["y"][:0]], dt=0.01), "u[1]"),
    ("N4SID:fit-ragged", lambda c: sysid.N4SID(order=3).fit([[1.0, 2.0], [3.0]], [[1.0, 2.0], [3.0]], dt=0.01), "u"),
    ("N4SID:fit-nan", lambda c: sysid.N4SID(order=3).fit(np.where(np.arange(600)[:, None] == 7, NAN, c["u"]),
                                                         c["y"], dt=0.01), "u"),
    ("N4SID:fit-inf-output", lambda c: sysid.N4SID(order=3).fit(c["u"], c["y"] + INF, dt=0.01), "y"),
    ("N4SID:fit-dt-negative", lambda c: sysid.N4SID(order=3).fit(c["u"], c["y"], dt=-0.01), "dt"),
    ("N4SID:fit-dt-nan", lambda c: sysid.N4SID(order=3).fit(c["u"], c["y"], dt=NAN), "dt"),
    ("N4SID:fit-dt-bool", lambda c: sysid.N4SID(order=3).fit(c["u"], c["y"], dt=True), "dt"),
    ("N4SID:fit-lengths", lambda c: sysid.N4SID(order=3).fit(c["u"], c["y"][:500], dt=0.01), "mismatched lengths"),
    ("N4SID:fit-3d", lambda c: sysid.N4SID(order=3).fit(c["u"][:, :, None], c["y"], dt=0.01), "2-D"),
    ("N4SID:fit-complex", lambda c: sysid.N4SID(order=3).fit(c["u"] + 1j, c["y"], dt=0.01), "u"),
    ("N4SID:fit-text", lambda c: sysid.N4SID(order=3).fit(np.full((600, 3), "a"), c["y"], dt=0.01), "u"),
    ("N4SID:order-absurd", lambda c: sysid.N4SID(order=999).fit(c["u"], c["y"], dt=0.01), "order"),
    ("N4SID:max-order-absurd", lambda c: sysid.N4SID(order="auto", max_order=999).fit(c["u"], c["y"], dt=0.01),
     "max_order"),
    ("N4SID:flag-text", lambda c: sysid.N4SID(order=3, cb_zero="no").fit(c["u"], c["y"], dt=0.01), "cb_zero"),
    ("N4SID:set-params-unknown", lambda c: sysid.N4SID().set_params(ordr=3), "ordr"),
    ("N4SID:learned-before-fit", lambda c: sysid.N4SID().A_, "fit"),
    # synthesize (certify by the command's name) and scenario
    ("synthesize:model-none", lambda c: sysid.synthesize(None, FENCE), "model"),
    ("synthesize:objective", lambda c: sysid.synthesize(c["model"], FENCE, objective="max"), "objective"),
    ("scenario:bundle-int", lambda c: sysid.scenario(3, "paper-1"), "bundle"),
    ("scenario:bundle-missing", lambda c: sysid.scenario("no-such-bundle.json", "paper-1"), "no-such-bundle.json"),
    ("scenario:name-int", lambda c: sysid.scenario("no-such-bundle.json", 1), "scenario"),
    ("scenario:unknown-option", lambda c: sysid.scenario("no-such-bundle.json", "paper-1", speed_of_light=3),
     "speed_of_light"),
    ("export_c:bundle-int", lambda c: sysid.export_c(3, "c-out"), "bundle"),
    ("export_c:bundle-missing", lambda c: sysid.export_c("no-such-bundle.json", "c-out"), "no-such-bundle.json"),
    ("export_c:no-out", lambda c: sysid.export_c("no-such-bundle.json", None), "out"),
    ("export_c:unknown-option", lambda c: sysid.export_c("no-such-bundle.json", "c-out", fast=True), "fast"),
    ("simulate:out-int", lambda c: sysid.simulate(3), "out"),
    ("simulate:unknown-scenario", lambda c: sysid.simulate("f.mcap", scenario="loop-the-loop"), "scenario"),
    ("simulate:unknown-format", lambda c: sysid.simulate("f.mcap", format="vhs"), "format"),
    ("simulate:no-suffix", lambda c: sysid.simulate("flight"), "flight"),
]


@pytest.mark.parametrize("call,names", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_hostile_argument_is_refused_naming_it(ctx, call, names, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # whatever a call might write lands here: nothing may
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a leaked numpy RuntimeWarning fails the case
        with pytest.raises((TypeError, ValueError, InfeasibleSynthesis)) as info:
            call(ctx)
    exc = info.value
    assert not isinstance(exc, AttributeError) or isinstance(exc, NotFittedError), repr(exc)
    assert type(exc).__module__.startswith(("sysid", "builtins")), f"raised from deep inside: {exc!r}"
    message = str(exc)
    assert _fragment(names) in message and "\n" not in message.strip(), message
    assert list(tmp_path.iterdir()) == []


def test_every_public_name_has_cases():
    covered = {c[0].split(":")[0] for c in CASES}
    assert covered == set(sysid.__all__) - {"__version__"}, covered ^ (set(sysid.__all__) - {"__version__"})


def test_out_is_refused_before_any_work(ctx, tmp_path):
    # an --out the stage may not write is refused before the synthesis or the fit, not after
    mine = tmp_path / "certs"
    mine.mkdir()
    (mine / "certificates.json").write_text('{"mine": true}\n')
    import sysid.certification.stage as certify_stage

    def never(*args, **kwargs):
        raise AssertionError("the synthesis ran before the output was checked")

    original = certify_stage.certify_model
    certify_stage.certify_model = never
    try:
        with pytest.raises(InputError, match="certificates.json"):
            sysid.certify(ctx["model"], FENCE, out=mine)
    finally:
        certify_stage.certify_model = original
    assert (mine / "certificates.json").read_text() == '{"mine": true}\n'


def test_valid_arguments_still_work(ctx, tmp_path):
    est = sysid.N4SID(order=3, cb_zero="false").fit(ctx["u"], ctx["y"], dt=0.01)
    assert est.A_.shape == (3, 3) and hasattr(est, "model_")
    assert not hasattr(sysid.N4SID(), "A_")  # scikit-learn's convention: unfitted is "no attribute"
    assert isinstance(est, __import__("sysid.identification.n4sid", fromlist=["N4SID"]).N4SID)
    model = sysid.load_model(sysid.identify([str(p) for p in _dataset_dirs(ctx, tmp_path)], order=6,
                                            out=tmp_path / "m") and tmp_path / "m" / "model.json")
    assert model.order == 6
    assert sysid.load_geofence(str(FENCE)).constraints
    assert sysid.bundle(model, sysid.certify(model, FENCE), validation=ctx["result"].metrics(), kappa=2.0)["bundle_id"]


def _dataset_dirs(ctx, tmp_path):
    out = tmp_path / "ds"
    sysid.ingest([DATA / "flight-01.mcap", DATA / "flight-04.mcap"], out=out)
    return sorted(p for p in out.iterdir() if p.is_dir())


def test_validate_in_memory_takes_the_stage_options(ctx):
    """sysid.validate(model, datasets, **options) without ``out`` honours every validation option of
    the stage, not only the residual tests' (it dropped ``disturbance_bound`` and ``uncertainty``)."""
    metrics = ctx["result"].metrics()  # the fixture asks for neither
    assert "disturbance" not in metrics["error_bound"] and "uncertainty" not in metrics
    assert all("w" not in metrics["error_bound"][a] for a in "xyz")
    full = sysid.validate(ctx["model"], ctx["ds"], predict_horizons=[5]).metrics()
    assert {"disturbance", "x"} <= set(full["error_bound"]) and "w" in full["error_bound"]["x"]
    assert full["uncertainty"]["method"] == "leave-one-flight-out" and set(full["prediction"]) == {"5"}
