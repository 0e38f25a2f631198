"""Model sets from the flights (sysid.identification.uncertainty): refits, matched poles, confidence regions.

Truth: the seed paper's appendix model (tests/helpers/paper.py) flown on simulated step flights
(tests/helpers/validation_data.py) at 40 Hz to keep the refits cheap.  Only invariants are
asserted (poles, DC gain, responses), never a state basis.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from helpers.paper import PAPER_A, PAPER_B, PAPER_C
from helpers.validation_data import appendix_dataset, true_model

from sysid.errors import DatasetError, ModelFormatError
from sysid.identification.identify import identify
from sysid.identification.model import Matrices
from sysid.identification.uncertainty import ModelSet, match_poles, model_set

DT = 1.0 / 40.0
TRUE_POLES = np.linalg.eigvals(PAPER_A)
TRUE_DC = np.diag(-PAPER_C @ np.linalg.solve(PAPER_A, PAPER_B))
OPTIONS = dict(order=6, structure="decoupled", horizon=10)


def flights(seed, n=5, seconds=30.0, noise=2e-3):
    """``n`` one-segment flights; the last is held out by identify."""
    return [appendix_dataset(1000 * seed + i, n_segments=1, segment_s=seconds, dt=DT, name=f"s{seed}", noise=noise)
            for i in range(n)]


@pytest.fixture(scope="module")
def sets():
    """Three seeds: flights, the identified model and its leave-one-flight-out set."""
    out = []
    for seed in range(3):
        fl = flights(seed)
        model = identify(fl, **OPTIONS)
        out.append((fl, model, model_set(fl, model)))
    return out


def test_one_refit_per_training_flight_each_leaving_it_out(sets):
    fl, model, s = sets[0]
    ids = [d.id for d in fl[:-1]]
    assert s.method == "leave-one-flight-out" and s.n_models == len(ids) and s.dof == len(ids) - 1
    assert [m["left_out"] for m in s.members] == [[i] for i in ids]
    for m in s.models:
        assert m.order == model.order and m.inputs == model.inputs and m.outputs == model.outputs
        assert not np.allclose(m.dc_gain(), model.dc_gain(), atol=1e-9)  # each refit saw other data


def test_true_poles_and_dc_gain_fall_inside_the_regions(sets):
    pole_hits, dc_hits, widths = [], [], []
    for _, _, s in sets:
        pole_hits += list(s.poles_inside(TRUE_POLES, 0.95))
        dc = s.dc_gain_interval(0.95)
        dc_hits += [bool(dc["lower"][j, j] <= TRUE_DC[j] <= dc["upper"][j, j]) for j in range(3)]
        widths += [float(dc["upper"][j, j] - dc["lower"][j, j]) for j in range(3)]
        for r in s.pole_regions(0.95):
            assert r["kind"] == "ellipse" and np.isfinite(r["scale"])
            assert max(r["semi_axes"]) < 0.25 * abs(complex(*r["nominal"]))  # a region, not the plane
    assert np.mean(pole_hits) >= 0.8, pole_hits
    assert np.mean(dc_hits) >= 0.75, dc_hits
    assert max(widths) < 0.05  # informative: a few percent of a gain near 0.9


def test_a_low_level_region_is_smaller_and_misses_more(sets):
    _, _, s = sets[0]
    hi, lo = s.dc_gain_interval(0.99), s.dc_gain_interval(0.5)
    assert np.all(hi["upper"] - hi["lower"] >= lo["upper"] - lo["lower"])
    r99, r50 = s.pole_regions(0.99), s.pole_regions(0.5)
    assert all(a["semi_axes"][0] > b["semi_axes"][0] for a, b in zip(r99, r50))


def test_spread_shrinks_with_more_data():
    short, long_ = flights(7, seconds=20.0), flights(7, seconds=120.0)
    se = {}
    for name, fl in (("short", short), ("long", long_)):
        s = model_set(fl, identify(fl, **OPTIONS))
        se[name] = (np.diag(s.dc_gain_interval()["se"]), np.array([r["se"] for r in s.pole_regions()]))
    assert np.mean(se["long"][0]) < 0.7 * np.mean(se["short"][0])
    assert np.mean(se["long"][1]) < 0.7 * np.mean(se["short"][1])


def test_poles_are_matched_by_assignment_not_by_index(sets):
    _, model, s = sets[0]
    ref, labels = s.nominal_poles()
    assert labels == ("x", "x", "y", "y", "z", "z")
    # the same model in another state basis, its states permuted: the same poles, in nominal order
    rng = np.random.default_rng(3)
    perm = rng.permutation(model.order)
    P = np.eye(model.order)[perm]
    T = P @ (np.eye(model.order) + 0.0 * rng.standard_normal((model.order,) * 2))
    Ti = np.linalg.inv(T)
    c, d = model.continuous, model.discrete
    moved = dataclasses.replace(model, continuous=Matrices(T @ c.A @ Ti, T @ c.B, c.C @ Ti, c.D),
                                discrete=Matrices(T @ d.A @ Ti, T @ d.B, d.C @ Ti, d.D), K=None)
    np.testing.assert_allclose(match_poles(ref, moved), ref, atol=1e-9)
    np.testing.assert_allclose(moved.dc_gain(), model.dc_gain(), atol=1e-9)
    # a dense change of basis mixes the axis blocks: matched over all poles, still the same
    T = np.eye(model.order) + 0.3 * rng.standard_normal((model.order,) * 2)
    Ti = np.linalg.inv(T)
    mixed = dataclasses.replace(model, continuous=Matrices(T @ c.A @ Ti, T @ c.B, c.C @ Ti, c.D),
                                discrete=Matrices(T @ d.A @ Ti, T @ d.B, d.C @ Ti, d.D), K=None)
    np.testing.assert_allclose(match_poles(ref, mixed), ref, atol=1e-8)
    # every refit's matched pole is its nearest, and conjugates stay paired
    P = s.poles()
    for row in P:
        np.testing.assert_allclose(row[0::2], np.conj(row[1::2]), atol=1e-12)
        assert np.all(np.abs(row - ref) < 0.1 * np.abs(ref))


def test_bands_hold_the_nominal_and_the_refits_spread_them(sets):
    _, model, s = sets[0]
    st = s.step_band(0.95, horizon_s=10.0)
    assert st["nominal"].shape == (st["t"].size, 3) and st["samples"].shape == (s.n_models, st["t"].size, 3)
    assert np.all(st["lower"] <= st["nominal"] + 1e-12) and np.all(st["nominal"] <= st["upper"] + 1e-12)
    np.testing.assert_allclose(st["nominal"][-1], np.diag(model.dc_gain()), atol=5e-3)  # settled on the DC gain
    assert np.all((st["upper"] - st["lower"])[-1] > 0)
    f = np.logspace(-2, np.log10(0.45 / DT), 50)
    bo = s.bode_band(f, 0.95)
    assert np.all(bo["gain_db_lower"] <= bo["gain_db"] + 1e-12) and np.all(bo["gain_db"] <= bo["gain_db_upper"] + 1e-12)
    np.testing.assert_allclose(bo["gain_db"][0], 20 * np.log10(np.diag(model.dc_gain())), atol=0.05)
    pct = s.dc_gain_interval(0.9, "percentile")
    assert np.all(pct["lower"] <= pct["upper"])


def test_json_round_trip_keeps_every_invariant(sets):
    _, _, s = sets[0]
    back = ModelSet.from_dict(json.loads(json.dumps(s.to_dict())))
    assert back.method == s.method and back.members == s.members and back.n_models == s.n_models
    np.testing.assert_allclose(back.poles(), s.poles(), atol=1e-12)
    for k in ("lower", "upper", "se"):
        np.testing.assert_allclose(back.dc_gain_interval()[k], s.dc_gain_interval()[k], atol=1e-12)
    np.testing.assert_allclose(back.step_band(horizon_s=5.0)["upper"], s.step_band(horizon_s=5.0)["upper"], atol=1e-12)
    summary = s.summary()
    json.dumps(summary, allow_nan=False)
    assert summary["n_models"] == s.n_models and set(summary["dc_gain"]) == {"x", "y", "z"}
    with pytest.raises(ModelFormatError, match="model set"):
        ModelSet.from_dict({"format": "something else"})


def test_bootstrap_is_reproducible_from_its_seed():
    fl = flights(5, n=3, seconds=40.0)
    model = identify(fl, **OPTIONS)
    a = model_set(fl, model, "bootstrap", n=4, seed=1, block_s=10.0)
    b = model_set(fl, model, "bootstrap", n=4, seed=1, block_s=10.0)
    c = model_set(fl, model, "bootstrap", n=4, seed=2, block_s=10.0)
    assert a.n_models == 4 and a.seed == 1 and a.block_s == 10.0
    assert a.members == b.members and a.members != c.members
    np.testing.assert_allclose(a.poles(), b.poles(), atol=1e-12)
    blocks = {d for m in a.members for d in m["drawn"]}
    assert all(name.split(":", 1)[0] in {d.id for d in fl[:-1]} for name in blocks)
    assert len(a.members[0]["drawn"]) == 8  # 2 training flights of 40 s in blocks of 10 s


def test_what_cannot_be_refitted_is_refused_naming_why(sets):
    fl, model, _ = sets[0]
    with pytest.raises(ModelFormatError, match="identification options"):
        model_set(fl, true_model(fl))  # hand-written: no recorded options
    with pytest.raises(DatasetError, match="training segments"):
        model_set(fl[-1:], model)  # its training flights not given
    with pytest.raises(ValueError, match="bootstrap"):
        model_set(fl, model, "leave-one-flight-out", n=5)
    with pytest.raises(ValueError, match="method"):
        model_set(fl, model, "jackknife")
    one = identify(flights(9, n=2), **OPTIONS)  # one training flight of one segment
    with pytest.raises(DatasetError, match="one training segment"):
        model_set(flights(9, n=2), one)
