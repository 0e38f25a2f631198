"""The measured error bound (sysid.validation.errorbound) and its wiring into `sysid validate`.

Flights of the seed paper's appendix model (tests/helpers/validation_data.py) at 40 Hz, and of
the same model made faster (A and B scaled by the same factor: the same DC gain, other dynamics)
for a plant that differs from the model.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pytest
from helpers.paper import PAPER_A, PAPER_B, PAPER_C
from helpers.validation_data import appendix_dataset, reference_steps, true_model

from sysid.data.dataset import Dataset, Segment
from sysid.identification.identify import identify
from sysid.identification.realization import c2d_zoh
from sysid.options import ParameterError
from sysid.validation.errorbound import robustness_summary, segment_disturbance_bound
from sysid.validation.plots import encoded_figures, validation_figures
from sysid.validation.report import render_report
from sysid.validation.stage import ValidateOptions, run
from sysid.validation.validate import validate

DT = 1.0 / 40.0


def plant_flight(seed, speed=1.0, noise=1e-3, seconds=40.0, gaps=()):
    """A flight of the appendix model with time scaled by ``speed`` (1: the model itself); samples
    in ``gaps`` are not measured (their position is garbage, flagged interpolated)."""
    rng = np.random.default_rng(seed)
    n = int(seconds / DT)
    u = reference_steps(rng, n, DT)
    A, B = speed * PAPER_A, speed * PAPER_B
    Ad, Bd = c2d_zoh(A, B, DT)
    x = -np.linalg.solve(A, B @ u[0])
    y = np.empty_like(u)
    for k in range(n):
        y[k] = PAPER_C @ x
        x = Ad @ x + Bd @ u[k]
    y = y + noise * rng.standard_normal(y.shape)
    interpolated = np.zeros(n, bool)
    for a, b in gaps:
        interpolated[a:b] = True
        y[a:b] += 0.5  # never read
    return Dataset(dt=DT, t=np.arange(n) * DT, position=y, quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                   reference=u, velocity=np.zeros((n, 3)), valid=np.ones(n, bool), interpolated=interpolated,
                   outlier=np.zeros(n, bool), segments=(Segment("seg0", 0, n, ("x", "y", "z")),),
                   metadata={"sha256": hashlib.sha256(f"plant-{seed}-{speed}-{noise}".encode()).hexdigest(),
                             "source": f"plant-{seed}.mcap", "rate_hz": 1.0 / DT})


def w_of(speed, noise, seed=3):
    """w per axis [m] of the appendix model on a held-out flight of the plant ``speed``."""
    fl = [plant_flight(seed), plant_flight(seed + 1, speed, noise)]
    r = validate(true_model(fl, dt=DT), fl, uncertainty="none")
    return np.array([r.error_bound[a]["w"] for a in "xyz"]), r


def test_the_bound_covers_every_measured_deviation_and_ignores_the_unmeasured():
    gaps = ((100, 140), (700, 705))
    fl = [plant_flight(1), plant_flight(2, speed=1.2, gaps=gaps), plant_flight(4, speed=0.9)]
    model = true_model(fl[:2], dt=DT)  # flight 3 is unseen
    r = validate(model, fl, uncertainty="none")
    eb = r.error_bound
    assert eb["flights"] == sorted({fl[1].id, fl[2].id}) and eb["roles"][f"{fl[2].id}:seg0"] == "unseen"
    for j, a in enumerate("xyz"):
        errs = []
        for s in r.segments:
            m = np.ones(s.y.shape[0], bool) if s.measured is None else s.measured
            errs.append(np.abs(s.y - s.y_sim)[m, j])
        e = np.concatenate(errs)
        assert eb[a]["n_samples"] == e.size == 2 * 1600 - 45
        assert eb[a]["max_abs_error"] >= e.max() - 1e-15 and eb[a]["max_abs_error"] == pytest.approx(e.max())
        assert 0 < eb[a]["p99_abs_error"] <= eb[a]["max_abs_error"]
        assert 0.985 <= np.mean(e <= eb[a]["p99_abs_error"]) < 1.0  # interpolated quantile
        assert eb[a]["max_abs_error"] < 0.4  # the 0.5 m garbage in the gaps never counted
        assert eb[a]["w"] > 0
    assert max(eb["by_segment"][f"{fl[1].id}:seg0"].values()) > 0


def test_w_is_zero_on_a_noise_free_flight_of_the_model_itself():
    w, r = w_of(speed=1.0, noise=0.0)
    assert np.all(w < 1e-5), w
    assert all(r.error_bound[a]["max_abs_error"] < 1e-6 for a in "xyz")


def test_w_stays_within_the_noise_on_the_model_and_grows_as_the_plant_differs():
    w0, r0 = w_of(speed=1.0, noise=1e-3)
    w1, _ = w_of(speed=1.15, noise=1e-3)
    w2, _ = w_of(speed=1.4, noise=1e-3)
    assert np.all(w0 < 2e-3), w0  # noise of 1 mm on the model itself: (almost) nothing to explain
    assert all(1e-3 < r0.error_bound[a]["noise_sigma"] * 1.2 and r0.error_bound[a]["noise_sigma"] < 1.2e-3
               for a in "xyz")  # the noise estimate finds the 1 mm
    assert np.all(w1 > 3 * w0 + 2e-3), (w0, w1)
    assert np.all(w2 > 1.5 * w1), (w1, w2)


def test_w_makes_the_flight_consistent_and_a_smaller_one_does_not():
    fl = [plant_flight(5), plant_flight(6, speed=1.3)]
    model = true_model(fl, dt=DT)
    s = fl[1].io_segments()[0]
    r = segment_disturbance_bound(model, s.u, s.y, None)
    assert r["status"] == "optimal" and np.all(r["w"] > 0)
    eps = r["eps"]
    tight = segment_disturbance_bound(model, s.u, s.y, None, eps=eps * 0.5)
    assert np.all(tight["w"] >= r["w"] - 1e-9)  # a tighter tolerance needs at least as much disturbance
    loose = segment_disturbance_bound(model, s.u, s.y, None, eps=eps * 1e4)
    assert np.all(loose["w"] < 1e-9)  # a tolerance beyond the error needs none


@pytest.fixture(scope="module")
def stage_run(tmp_path_factory):
    """`sysid validate` (the stage) on an identified model, its three training flights and a held-out one;
    without plots (the report's figure captions are checked on a page of the two figures they concern)."""
    root = tmp_path_factory.mktemp("errorbound")
    fl = [appendix_dataset(40 + i, n_segments=1, segment_s=30.0, dt=DT, name="eb", noise=2e-3) for i in range(4)]
    paths = [str(d.save(root / f"ds{i}")) for i, d in enumerate(fl)]
    model = identify(fl, order=6, structure="decoupled", horizon=10, paths=paths)
    mpath = str(model.save(root / "model.json"))
    result, metrics = run(mpath, paths, root / "val", ValidateOptions(formats=()))
    return root, fl, result, metrics


def test_metrics_json_carries_the_error_bound_and_the_model_set(stage_run):
    root, fl, result, metrics = stage_run
    written = json.loads((root / "val" / "metrics.json").read_text())
    assert written["error_bound"] == json.loads(json.dumps(metrics["error_bound"]))
    for a in "xyz":
        e = written["error_bound"][a]
        assert set(e) >= {"max_abs_error", "p99_abs_error", "n_samples", "w", "noise_sigma"}
        assert e["n_samples"] == 1200 and 0 < e["p99_abs_error"] <= e["max_abs_error"] < 0.02
    assert written["error_bound"]["flights"] == [fl[-1].id]
    unc = written["uncertainty"]
    assert unc["method"] == "leave-one-flight-out" and unc["n_models"] == 3
    assert [m["left_out"] for m in unc["members"]] == [[d.id] for d in fl[:3]]
    assert len(unc["poles"]) == 6 and set(unc["dc_gain"]) == {"x", "y", "z"}
    for d in unc["dc_gain"].values():
        assert d["interval"][0] <= d["nominal"] <= d["interval"][1]
    rob = robustness_summary(written)
    assert rob["error_bound"]["x"]["max_abs_error"] == written["error_bound"]["x"]["max_abs_error"]
    assert rob["w"] == {a: written["error_bound"][a]["w"] for a in "xyz"}
    assert rob["model_set"]["n_models"] == 3 and rob["measured_on"]["flights"] == [fl[-1].id]
    assert "mm" in rob["claim"]


def test_the_report_shows_the_bands_and_the_bound(stage_run):
    root, _, result, metrics = stage_run
    page = (root / "val" / "report.html").read_text()
    assert 'id="error-bound"' in page and 'id="uncertainty"' in page
    assert "input disturbance w [mm of reference]" in page
    assert "confidence band from 3 refits" not in page  # no plots, no captions
    figs = validation_figures(result)
    # the page the stage writes with plots: the same metrics, its figures embedded with their captions
    images = encoded_figures({k: figs[k] for k in ("bode", "steps")}, ("png",)).images
    page = render_report(metrics, images, model=result.model)
    assert page.count("confidence band from 3 refits") == 2  # the Bode and the step captions
    for stem in ("bode", "steps"):
        labels = [c.get_label() for ax in figs[stem].axes for c in ax.collections]
        assert any("95 % confidence band" in lab for lab in labels), (stem, labels)
        band = [c for ax in figs[stem].axes for c in ax.collections if "confidence band" in c.get_label()][0]
        assert np.ptp(band.get_paths()[0].vertices[:, 1]) > 0  # a band, not a line
    bare = validation_figures(dataclasses.replace(result, model_set=None))
    assert not any("confidence band" in c.get_label() for ax in bare["bode"].axes for c in ax.collections)


def test_options_and_a_model_that_cannot_be_refitted(stage_run):
    _, fl, _, _ = stage_run
    with pytest.raises(ParameterError, match="uncertainty_n"):
        ValidateOptions(uncertainty_n=5).validated()
    assert ValidateOptions(uncertainty="bootstrap", uncertainty_n=5).validated().uncertainty_n == 5
    r = validate(true_model(fl, dt=DT), fl, disturbance_bound=False)  # hand-written: nothing to refit, said so
    assert r.model_set is None and r.uncertainty["n_models"] == 0
    assert "identification options" in r.uncertainty["unavailable"]
    assert any(n.startswith("no model set") for n in r.notes)
    assert "uncertainty" not in validate(true_model(fl, dt=DT), fl, uncertainty="none",
                                         disturbance_bound=False).metrics()
