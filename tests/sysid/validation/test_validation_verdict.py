"""The verdict per axis and the acceptance thresholds, on flights of the appendix model (true model known)."""

from __future__ import annotations

import copy

import pytest
from helpers.validation_data import appendix_dataset, true_model

from sysid.identification.identify import identify
from sysid.validation.stage import ValidateOptions
from sysid.validation.validate import validate
from sysid.validation.verdict import acceptance, acceptance_refusal, verdict

AXES = ("x", "y", "z")
# The validations skip the disturbance bound's linear programs: the verdict never reads w (test_error_bound.py does).


@pytest.fixture(scope="module")
def flights():
    return [appendix_dataset(71, name="va"), appendix_dataset(72, n_segments=2, name="vb")]


@pytest.fixture(scope="module")
def good(flights):
    return validate(true_model(flights), flights, disturbance_bound=False).metrics()


@pytest.fixture(scope="module")
def too_low(flights):
    """N4SID at order 3 (one state per axis) on second-order-per-axis data: deliberately too low."""
    return validate(identify(flights, order=3), flights, disturbance_bound=False).metrics()


def test_true_model_passes_every_check_on_every_axis(good):
    v = good["verdict"]
    assert v["status"] == "green" and v["evaluated_on"] == "held-out"
    assert set(v["axes"]) == set(AXES)
    for a in AXES:
        ax = v["axes"][a]
        assert ax["status"] == "green"
        assert {k: c["passed"] for k, c in ax["checks"].items()} == {
            "fit": True, "whiteness": True, "input_correlation": True, "frequency": True}
        fit = ax["checks"]["fit"]
        assert fit["fit_percent"] == good["fit_percent"][a]
        assert all(fit["fit_percent"] > b for b in fit["baselines"].values())
        assert ax["messages"] and all(m.startswith(f"{a}:") for m in ax["messages"])
    assert "Every check passes" in v["headline"]


def test_too_low_an_order_fails_whiteness_and_says_what_to_do(too_low):
    v = too_low["verdict"]
    assert v["status"] in ("amber", "red")
    for a in AXES:
        ax = v["axes"][a]
        w = ax["checks"]["whiteness"]
        assert w["passed"] is False and not too_low["whiteness"]["white"][a]
        assert w["lags_outside"] == too_low["whiteness"]["lags_outside"][a]
        text = " ".join(ax["messages"])
        assert f"model misses dynamics on {a}" in text and "order auto" in text
        # the sentence gives the figures the table tests, in plain words
        assert f"{w['lags_outside']} of {too_low['whiteness']['max_lag']} lags" in text
        assert "ref_" not in text and "[" not in text
    # first order per axis is the first-order baseline's own structure: it cannot beat it
    assert any(v["axes"][a]["checks"]["fit"]["passed"] is False for a in AXES) == (v["status"] == "red")
    assert "misses dynamics" in v["headline"] or "does not beat" in v["headline"]


def test_the_advice_names_only_what_the_identification_did_not_try(too_low):
    assert too_low["model"]["identified_with"]["order"] == 3  # as identify was asked
    m = copy.deepcopy({k: v for k, v in too_low.items() if k != "verdict"})
    m["model"]["identified_with"] = {"order": "auto", "delay": "auto", "structure": "decoupled"}
    for a in AXES:
        text = " ".join(verdict(copy.deepcopy(m))["axes"][a]["messages"])
        assert "model misses dynamics" in text and "order auto" not in text and "delay auto" not in text
        assert "already chosen from the data" in text
    m["model"]["identified_with"] = {"order": "auto", "delay": 0}
    text = " ".join(verdict(copy.deepcopy(m))["axes"]["x"]["messages"])
    assert "input delay (delay auto)" in text and "order auto" not in text


def test_verdict_is_recomputed_from_the_written_metrics(good, too_low):
    for m in (good, too_low):
        plain = {k: v for k, v in m.items() if k != "verdict"}
        assert verdict(copy.deepcopy(plain)) == m["verdict"]


def test_a_model_below_a_baseline_is_red(good):
    m = copy.deepcopy(good)
    m["fit_percent"]["y"] = m["baselines"]["low_order"]["y"] - 1.0
    v = verdict(m)
    assert v["status"] == "red" and v["axes"]["y"]["status"] == "red" and v["axes"]["x"]["status"] == "green"
    msg = v["axes"]["y"]["checks"]["fit"]["message"]
    assert "does no better than a first-order lag" in msg
    assert "does not beat a baseline on y" in v["headline"]


def test_training_data_is_never_green(flights):
    m = validate(true_model(flights), flights, on_training=True, disturbance_bound=False).metrics()
    assert m["verdict"]["status"] == "amber" and "TRAINING" in m["verdict"]["headline"]


def test_no_threshold_accepts_everything(too_low):
    acc = acceptance(too_low)
    assert acc == {"thresholds": {"min_fit": None, "require_white": False, "require_uncorrelated": False},
                   "passed": True, "failures": []}
    assert acceptance_refusal({**too_low, "acceptance": acc}) is None
    assert acceptance_refusal(too_low) is None  # written before thresholds existed: not refused


def test_thresholds_pass_and_fail_are_recorded(good, too_low):
    low = min(good["fit_percent"].values())
    ok = acceptance(good, min_fit=low - 0.5, require_white=True, require_uncorrelated=True)
    assert ok["passed"] and ok["failures"] == [] and ok["thresholds"]["min_fit"] == low - 0.5
    assert acceptance_refusal({**good, "acceptance": ok}) is None

    high = acceptance(good, min_fit=low + 0.01)
    worst = min(good["fit_percent"], key=good["fit_percent"].get)
    assert not high["passed"] and len(high["failures"]) == 1
    assert high["failures"][0].startswith(f"{worst}: simulation fit") and "min_fit" in high["failures"][0]

    white = acceptance(too_low, require_white=True)
    assert not white["passed"] and [f[0] for f in white["failures"]] == list(AXES)
    assert all("require_white" in f for f in white["failures"])
    refusal = acceptance_refusal({**too_low, "acceptance": white})
    assert refusal is not None and "\n" not in refusal
    assert "require_white" in refusal and "acceptance thresholds" in refusal

    unc = acceptance(too_low, require_uncorrelated=True)
    failing = [a for a in AXES if not too_low["verdict"]["axes"][a]["checks"]["input_correlation"]["passed"]]
    assert [f[0] for f in unc["failures"]] == failing


def test_thresholds_are_validate_options():
    o = ValidateOptions.from_mapping({"min_fit": 90, "require_white": True, "formats": ["png", "pdf"]})
    assert (o.min_fit, o.require_white, o.require_uncorrelated, o.formats) == (90.0, True, False, ("png", "pdf"))
    assert {"min_fit", "require_white", "require_uncorrelated", "formats"} <= ValidateOptions.keys()
    assert ValidateOptions().formats == ("png",) and ValidateOptions().min_fit is None
    from sysid.options import ParameterError

    for bad in ({"min_fit": "high"}, {"min_fit": 101}, {"require_white": "maybe"}, {"formats": "gif"},
                {"formats": "pdf"}):
        with pytest.raises(ParameterError) as e:
            ValidateOptions.from_mapping(bad)
        assert e.value.parameter == next(iter(bad))


def test_a_frequency_response_error_beyond_6_db_makes_the_verdict_amber(good):
    """The report's own frequency check joins the verdict (issue 23 item 6): a model whose gain differs
    from the data's frequency-response estimate by 12-23 dB in the coherent band is not green."""
    import copy

    from sysid.validation.verdict import FREQUENCY_GAIN_DB, verdict

    assert verdict(good)["status"] == "green"
    bad = copy.deepcopy(good)
    bad["frequency_response"]["agreement"]["y"]["max_gain_error_db"] = 2 * FREQUENCY_GAIN_DB
    v = verdict(bad)
    assert v["status"] == "amber" and v["axes"]["y"]["status"] == "amber" and v["axes"]["x"]["status"] == "green"
    assert v["axes"]["y"]["checks"]["frequency"]["passed"] is False
    assert any("dB" in m for m in v["axes"]["y"]["messages"])
