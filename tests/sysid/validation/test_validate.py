"""The validation stage on flights of the appendix model (true model known exactly).

Every validation here skips the disturbance bound's linear programs (``disturbance_bound=False``, most of
a validation's CPU): no test here reads ``w``; tests/sysid/validation/test_error_bound.py does.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from helpers.validation_data import appendix_dataset, kalman_gain, true_model, wrong_order_model

from sysid.errors import DatasetError
from sysid.identification.model import StateSpaceModel
from sysid.validation.validate import model_unit_steps, predictor_x0, validate


@pytest.fixture(scope="module")
def flights():
    """Two flights: the first trains, the last (two segments) is held out."""
    return [appendix_dataset(11, name="a"), appendix_dataset(12, n_segments=2, name="b")]


@pytest.fixture(scope="module")
def true_result(flights):
    return validate(true_model(flights), flights, disturbance_bound=False)


@pytest.fixture(scope="module")
def wrong_result(flights):
    return validate(wrong_order_model(flights), flights, disturbance_bound=False)


def test_true_model_held_out_fit_beats_baselines(true_result):
    r = true_result
    assert np.all(r.fit_percent >= 98.0)
    for name in ("identity", "low_order"):
        assert np.all(r.baselines[name] < r.fit_percent)
        assert np.all(r.improvement[name] > 0)
    assert np.all(r.rmse < 2e-3)  # 1 mm measurement noise
    assert np.all(r.baseline_rmse["identity"] > 10 * r.rmse)


def test_only_held_out_segments_are_evaluated(flights, true_result):
    split = true_result.split
    held = [s.name for s in flights[-1].io_segments()]
    train = [s.name for s in flights[0].io_segments()]
    assert [s.name for s in true_result.segments] == held
    assert split["evaluated"] == held and split["validation"] == held and split["training"] == train
    assert split["evaluated_on"] == "held-out" and not true_result.on_training
    # the first-order baseline was fitted on the training flight only
    assert set(true_result.low_order.fitted_on) == set(train)


def test_whiteness_true_model_passes_wrong_order_fails(true_result, wrong_result):
    assert true_result.whiteness.all_white
    assert true_result.independence.all_independent
    assert not wrong_result.whiteness.white.any()
    assert not wrong_result.independence.all_independent
    assert np.all(wrong_result.fit_percent < true_result.fit_percent)


def test_step_characteristics_model_vs_data(true_result, wrong_result):
    steps = true_result.steps
    assert len(steps) >= 6 and {s.axis for s in steps} == {0, 1, 2}
    for s in steps:
        assert s.model.rise_time == pytest.approx(s.data.rise_time, abs=0.05)
        assert s.model.overshoot_percent == pytest.approx(s.data.overshoot_percent, abs=3.0)
    # the appendix model is underdamped (zeta ~ 0.43): data overshoot, a first-order model cannot
    assert np.mean([s.data.overshoot_percent for s in wrong_result.steps]) > 10.0
    assert max(s.model.overshoot_percent for s in wrong_result.steps) < 1.0


def test_model_unit_step_final_is_dc_gain(true_result):
    m = true_result.model
    chars = model_unit_steps(m)
    assert [c.final for c in chars] == pytest.approx(np.diag(m.dc_gain()).tolist())
    # damping of the appendix x pair: overshoot exp(-zeta pi / sqrt(1 - zeta^2)) of the dominant poles
    lam = np.linalg.eigvals(m.continuous.A)
    lx = lam[np.argmin(np.abs(lam - (-0.588 + 1.228j)))]
    zeta = -lx.real / abs(lx)
    assert chars[0].overshoot_percent == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), abs=3.0)


def test_metrics_json_has_the_contract_keys(true_result):
    d = json.loads(json.dumps(true_result.metrics(), allow_nan=False))
    for key in ("fit_percent", "baselines", "split"):
        assert key in d
    assert set(d["fit_percent"]) == {"x", "y", "z"}
    assert set(d["baselines"]) == {"identity", "low_order"}
    assert all(set(v) == {"x", "y", "z"} for v in d["baselines"].values())
    assert d["split"]["training"] and d["split"]["validation"]
    assert d["evaluated_on"] == "held-out" and d["on_training"] is False
    assert d["fit_percent"]["x"] == pytest.approx(true_result.fit_percent[0])
    assert d["whiteness"]["all_white"] is True
    assert len(d["steps"]) == len(true_result.steps)


def test_on_training_is_explicit_and_labelled(flights):
    r = validate(true_model(flights), flights, on_training=True, disturbance_bound=False)
    assert [s.name for s in r.segments] == [s.name for s in flights[0].io_segments()]
    assert r.on_training and r.split["evaluated_on"] == "training"
    assert any("TRAINING" in n for n in r.notes)
    assert r.metrics()["on_training"] is True
    # baseline cannot be fitted on data other than the evaluated ones here: said so
    assert any("optimistic" in n for n in r.notes)


def test_missing_held_out_data_is_an_input_error(flights):
    model = true_model(flights)
    with pytest.raises(DatasetError, match="on_training=True"):
        validate(model, flights[:1])


def test_model_without_split_evaluates_everything_and_says_so(flights):
    model = dataclasses.replace(true_model(flights), provenance={})
    r = validate(model, flights, disturbance_bound=False)
    assert len(r.segments) == 5
    assert r.split["evaluated_on"].startswith("unseen")
    with pytest.raises(DatasetError, match="no training segments"):
        validate(model, flights, on_training=True)


def test_continuous_only_model_is_sampled_at_the_data_rate(flights):
    m = true_model(flights)
    cont = StateSpaceModel(dt=None, discrete=None, continuous=m.continuous, provenance=m.provenance)
    r = validate(cont, flights, disturbance_bound=False)
    assert r.model.dt == pytest.approx(flights[0].dt)
    assert np.allclose(r.fit_percent, validate(m, flights, disturbance_bound=False).fit_percent, atol=1e-6)
    assert any("zero-order hold" in n for n in r.notes)


def test_kalman_predictor_whitens_residuals_under_process_noise():
    flights = [appendix_dataset(21, name="pa", process=2e-3), appendix_dataset(22, n_segments=2, name="pb", process=2e-3)]
    K, S = kalman_gain(2e-3, 1e-3)
    with_k = validate(true_model(flights, K=K, noise_cov=S), flights, disturbance_bound=False)
    without = validate(true_model(flights), flights, disturbance_bound=False)
    # the disturbance makes simulation errors coloured; the Kalman innovations are white
    assert not without.whiteness.white.any()
    assert with_k.whiteness.all_white
    assert "prediction" in with_k.residual_kind
    ks = sorted(with_k.prediction_fit)
    assert ks[0] == 1 and len(ks) == 3
    # prediction degrades monotonically with the horizon, towards the simulation fit
    fits = np.array([with_k.prediction_fit[k] for k in ks])
    assert np.all(np.diff(fits, axis=0) < 0)
    assert np.all(fits[-1] > with_k.fit_percent)


def test_predictor_x0_minimises_prediction_errors(flights):
    K, S = kalman_gain(2e-3, 1e-3)
    m = true_model(flights, K=K, noise_cov=S)
    seg = flights[-1].io_segments()[0]
    x0 = predictor_x0(m, seg.u, seg.y)

    def sse(x):
        return np.sum((seg.y - m.predict(seg.u, seg.y, 1, x)) ** 2)

    base = sse(x0)
    rng = np.random.default_rng(3)
    assert all(sse(x0 + 1e-3 * rng.standard_normal(6)) > base for _ in range(5))


# -- on simulator logs: nonlinear quadrotor (lagging attitude loop), written as CSV logs, ingested, identified
@pytest.fixture(scope="module")
def sim_flights(tmp_path_factory):
    from sysid.data import writers
    from sysid.data.ingest import ingest_log
    from sysid.sim.scenarios import simulate_scenario

    root = tmp_path_factory.mktemp("sim_flights")
    programs = [{"holds": (4.0, 5.0, 4.5), "takeoff_hold": 5.0}, {"amplitudes": (-0.4, 0.6), "holds": (5.0, 4.0), "takeoff_hold": 5.0}]
    out = []
    for i, kw in enumerate(programs):
        path = root / f"flight{i}.csv"
        writers.write("csv", simulate_scenario("paper-steps", seed=10 + i, **kw), path)
        out.append(ingest_log(path, velocity="filter"))
    return out


def test_simulator_held_out_fit_and_baselines(sim_flights):
    from sysid.identification.identify import identify

    model = identify(sim_flights, holdout="last", order="auto", structure="decoupled", max_order=3)
    # x, y: PD loop + attitude lag (3 states); z: thrust acts directly (2 states)
    assert model.order >= 6
    r = validate(model, sim_flights, disturbance_bound=False)
    assert [s.name for s in r.segments] == [s.name for s in sim_flights[-1].io_segments()]
    assert np.all(r.fit_percent >= 98.0), r.fit_percent
    assert np.all(r.baselines["identity"] < r.fit_percent - 20.0)
    assert np.all(r.baselines["low_order"] < r.fit_percent)


def test_non_finite_samples_in_an_evaluated_segment_are_refused(flights):
    held = flights[-1]
    pos = held.position.copy()
    pos[held.segments[0].start + 5, 1] = np.nan
    broken = dataclasses.replace(held, position=pos)
    with pytest.raises(DatasetError, match="not finite"):
        validate(true_model(flights), [flights[0], broken])


def test_step_summary_averages_the_detected_steps(true_result):
    summary = true_result.metrics()["step_summary"]
    assert set(summary) == {"x", "y", "z"}
    for j, axis in enumerate("xyz"):
        steps = [s for s in true_result.steps if s.axis == j]
        assert summary[axis]["n_steps"] == len(steps)
        assert summary[axis]["overshoot_percent"]["data"] == pytest.approx(
            np.mean([s.data.overshoot_percent for s in steps])
        )


def test_simulator_true_model_is_white_wrong_order_is_not(tmp_path):
    """Simulator with an ideal attitude loop and jitter-free frames: the linear PD model is then exact.

    (With the default attitude lag no 6-state model is exact, and with timestamp
    jitter the grid interpolation and sub-frame reference switches colour even
    the true model's residuals slightly; see the report's residual plot.)
    """
    from sysid.identification.identify import identify
    from sysid.data import writers
    from sysid.data.ingest import ingest_log
    from sysid.identification.model import Matrices
    from sysid.identification.realization import c2d_zoh
    from sysid.sim.quadrotor import linear_pd_model
    from sysid.sim.scenarios import simulate_scenario

    programs = [{"amplitudes": (0.5, -0.3), "holds": (4.0, 5.0), "takeoff_hold": 4.0},
                {"amplitudes": (-0.4, 0.6), "holds": (5.0, 4.0), "takeoff_hold": 4.0}]
    flights = []
    for i, kw in enumerate(programs):
        path = tmp_path / f"ideal{i}.csv"
        flight = simulate_scenario("paper-steps", seed=20 + i, attitude_tau=0.0, timestamp_jitter_std_ns=0.0, **kw)
        writers.write("csv", flight, path)
        flights.append(ingest_log(path, velocity="filter"))
    A, B, C, D = linear_pd_model()
    dt = flights[0].dt
    Ad, Bd = c2d_zoh(A, B, dt)
    wrong = identify(flights, holdout="last", order=3, structure="decoupled")
    truth = StateSpaceModel(
        dt=dt, discrete=Matrices(Ad, Bd, C, D), continuous=Matrices(A, B, C, D), structure="decoupled",
        provenance={"split": wrong.provenance["split"]},
    )
    r_true, r_wrong = (validate(m, flights, disturbance_bound=False) for m in (truth, wrong))
    assert np.all(r_true.fit_percent >= 98.0)
    assert r_true.whiteness.all_white
    assert np.all(r_true.rmse < 1.2e-3)  # the 1 mm mocap noise, nothing else
    # a deliberately wrong order (1 state per axis) cannot explain the oscillatory response
    assert not r_wrong.whiteness.white.any()
    assert np.all(r_wrong.fit_percent < r_true.fit_percent - 10.0)


# -- flights identification never saw -------------------------------------------------------


@pytest.fixture(scope="module")
def new_flight():
    return appendix_dataset(13, n_segments=1, name="new")


def test_unseen_flight_is_evaluated_and_labelled_apart_from_the_held_out_split(flights, new_flight):
    r = validate(true_model(flights), [*flights, new_flight], disturbance_bound=False)
    split = r.split
    held = [s.name for s in flights[-1].io_segments()]
    unseen = [s.name for s in new_flight.io_segments()]
    assert split["held_out"] == held and split["unseen"] == unseen
    assert split["evaluated_on"] == "held-out + unseen"
    assert split["skipped_training"] == [s.name for s in flights[0].io_segments()]
    assert {s.name for s in r.segments} == set(held + unseen)
    assert any("training segments skipped" in n for n in r.notes)
    m = r.metrics()
    assert {s["name"]: s["role"] for s in m["segments"]} == {**{n: "held-out" for n in held},
                                                            **{n: "unseen" for n in unseen}}
    assert set(m["by_role"]) == {"held-out", "unseen"}
    assert m["by_role"]["unseen"]["segments"] == unseen
    for role in ("held-out", "unseen"):
        fit = m["by_role"][role]["fit_percent"]
        ident = m["by_role"][role]["baselines"]["identity"]
        assert all(fit[a] > 98 and fit[a] > ident[a] for a in "xyz")
    # metrics.json keeps the pooled keys outside tools read
    assert set(m["fit_percent"]) == set("xyz") and set(m["baselines"]["identity"]) == set("xyz")
    json.dumps(m, allow_nan=False)


def test_a_new_flight_alone_validates(flights, new_flight):
    r = validate(true_model(flights), [new_flight], disturbance_bound=False)
    assert r.split["evaluated_on"] == "unseen" and r.split["held_out"] == []
    assert r.split["missing"] == [s.name for s in flights[-1].io_segments()]
    assert np.all(r.fit_percent > 98)


def test_refused_only_when_nothing_given_is_evaluable(flights):
    with pytest.raises(DatasetError, match="nothing to evaluate: every segment given is a training segment"):
        validate(true_model(flights), [flights[0]])
    r = validate(true_model(flights), [flights[0]], on_training=True, disturbance_bound=False)
    assert r.split["evaluated_on"] == "training"


def test_feedforward_model_is_validated_on_its_reference_channels():
    from helpers.n4sid_data import ff_dataset, ff_segments

    from sysid.identification.identify import identify

    segs = ff_segments(np.random.default_rng(41), n_segments=4, seconds=20.0)
    sets = [ff_dataset(s, sha) for s, sha in zip(segs, "ghij")]
    model = identify(sets[:3], order=6, inputs=("position", "velocity"))
    r = validate(model, sets, disturbance_bound=False)
    assert r.split["unseen"] == [s.name for s in sets[3].io_segments()]
    assert np.all(r.fit_percent > 99) and np.all(r.fit_percent > r.baselines["identity"])
    m = r.metrics()
    assert m["model"]["inputs"][3:] == ["ref_vx", "ref_vy", "ref_vz"]
    assert "ref_vx->x" in m["cross_correlation"]["independent"]
    # the identity baseline is position = position reference
    np.testing.assert_allclose(r.baselines["identity"][0],
                               100 * (1 - np.linalg.norm(np.vstack([s.y[:, 0] - s.u[:, 0] for s in r.segments]))
                                      / np.linalg.norm(np.concatenate([s.y[:, 0] for s in r.segments])
                                                       - np.mean(np.concatenate([s.y[:, 0] for s in r.segments])))))
    import dataclasses as dc

    with pytest.raises(DatasetError, match="holds no reference velocity"):
        validate(model, [dc.replace(sets[3], reference_velocity=None)])


def test_logs_of_one_mocap_rate_validate_and_another_rate_is_refused(flights):
    """Each log's grid period is estimated from its own stamps: periods 1.1e-6 apart (what three
    20 s flights of one 100 Hz mocap give) are one rate, as identify takes them; 1 % is another."""
    model = true_model(flights)
    near = [dataclasses.replace(d, dt=d.dt * (1 + 1.1e-6)) for d in flights]
    assert validate(model, near, disturbance_bound=False).fit_percent == pytest.approx(
        validate(model, flights, disturbance_bound=False).fit_percent, abs=1e-3)
    far = [dataclasses.replace(d, dt=d.dt * 1.01) for d in flights]
    with pytest.raises(DatasetError, match=r"sample period 0\.00841666667 s \(118\.812 Hz\) differs from "
                                           r"the 0\.00833333333 s \(120 Hz\)"):
        validate(model, far)
