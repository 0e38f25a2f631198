"""The held-out search decides from the scores its fit callable returns, and from nothing else.

The callables here are stand-ins with made-up held-out fits: what is asserted is the rule
(folds, pooling, the order and delay tolerances, the fallback on all data), not a model."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.errors import IdentificationError
from sysid.identification import search
from sysid.identification.order import Candidate


def _segment(n):
    return np.zeros((n, 2)), np.zeros((n, 1))


def test_folds_hold_out_the_last_segments_or_the_last_quarter():
    pieces, folds = search.folds([_segment(100)] * 5, 4)
    assert len(pieces) == 5 and folds == [([0, 1, 3, 4], [2]), ([0, 1, 2, 4], [3]), ([0, 1, 2, 3], [4])]
    pieces, folds = search.folds([_segment(400)], 10)
    assert [u.shape[0] for u, _ in pieces] == [300, 100] and folds == [([0], [1])]
    pieces, folds = search.folds([_segment(30)], 10)  # 8 samples left for a window of 20
    assert len(pieces) == 1 and folds == []
    assert search.order_folds([_segment(30)], 10)[1] == [([0], [])]
    with pytest.raises(IdentificationError, match="^axis x: delay='auto' needs training data to hold out"):
        search.delay_folds([_segment(50)], 10, 8, "axis x")


def test_orders_from_twice_the_outputs_up_to_what_the_horizon_supports():
    assert search.candidate_orders("auto", 4, 1) == [2, 3, 4]
    assert search.candidate_orders("auto", 9, 3) == [6, 7, 8, 9]
    assert search.candidate_orders("auto", 4, 3) == [4]
    assert search.candidate_orders(5, 4, 1) == [] and search.candidate_orders(3, 4, 1) == [3]


def test_order_is_chosen_on_the_fit_averaged_over_the_folds():
    fits = {0: {2: 90.0, 3: 99.0, 4: 99.2}, 1: {2: 92.0, 3: 99.0, 4: 98.9}}
    calls = []

    def score(k, n):
        calls.append((k, n))
        return Candidate(n, fits[k][n], -float(n), stable=True)

    n, dec = search.choose_order(score, 2, [2, 3, 4], tolerance=0.1, allow_unstable=False, validation="two folds")
    assert calls == [(0, 2), (0, 3), (0, 4), (1, 2), (1, 3), (1, 4)]  # a fold's orders in turn
    assert n == 3 and dec["best_fit"] == pytest.approx(99.05) and dec["ranking"][:2] == [3, 4]
    assert dec["mode"] == "auto" and dec["smallest_considered"] == 2 and dec["internal_validation"] == "two folds"
    (one,) = search.pooled([[Candidate(3, 99.0, 0.0, True)], [Candidate(3, np.nan, np.inf, False, False, "no log")]])
    assert not one.usable and not one.stable and np.isnan(one.fit) and one.note == "no log"


def test_delay_is_the_smallest_within_the_tolerance_of_the_best_error():
    error = {0: 5.0, 1: 1.0, 2: 0.99, 3: 2.0}  # 100 - held-out fit; 1.0 is within 2 % of 0.99

    def score(k, n, d):
        return Candidate(n, 100.0 - error[d] - 0.01 * (n == 2), 0.0, stable=True)

    d, dec, (n, order_dec) = search.choose_delay(score, 3, [0, 1, 2, 3], [2, 3], tolerance=0.1,
                                                 allow_unstable=False, source="axis x", validation="3 folds")
    assert d == 1 and dec["best_fit"] == pytest.approx(100.0 - 0.99 - 0.01)
    assert [c["delay"] for c in dec["candidates"]] == [0, 1, 2, 3] and {c["order"] for c in dec["candidates"]} == {2}
    # the order decision at the chosen delay is choose_order's on that delay's candidates
    assert (n, order_dec) == search.choose_order(lambda k, n: score(k, n, 1), 3, [2, 3], tolerance=0.1,
                                                 allow_unstable=False, validation="3 folds")
    with pytest.raises(IdentificationError, match="^axis x: no delay candidate gives a usable model"):
        search.choose_delay(lambda k, n, d: Candidate(n, np.nan, np.inf, True, False), 1, [0, 1], [2],
                            tolerance=0.1, allow_unstable=False, source="axis x", validation="")


def test_the_model_is_the_first_ranked_order_that_builds_and_is_stable():
    def build(n):
        if n == 4:
            raise IdentificationError("axis z", "no real logarithm")
        return {"order": n, "stable": n != 3}

    def stable(model):
        return model["stable"]

    n, model, dec = search.first_buildable(build, [4, 3, 2], stable, "axis z")
    assert n == 2 and model["order"] == 2
    assert dec == {"chosen": 2,
                   "rejected_on_all_data": {"4": "no real logarithm", "3": "unstable on all training data"}}
    n, _, dec = search.first_buildable(build, [3], stable, "axis z")
    assert n == 3 and "warning" in dec
    assert search.first_buildable(build, [2], stable, "axis z")[2] == {"chosen": 2}
    with pytest.raises(IdentificationError, match="^axis z: no candidate order gives a usable model"):
        search.first_buildable(build, [4], stable, "axis z")


def test_order_auto_without_held_out_data_is_a_refusal_naming_order():
    from sysid.errors import ParameterError

    with pytest.raises(ParameterError, match="give the order") as e:
        search.choose_order(lambda k, n: None, 0, [2, 3], tolerance=0.1, allow_unstable=True, validation="")
    assert e.value.parameter == "order"


@pytest.mark.parametrize("n", [40, 200])
def test_order_auto_on_too_little_data_says_why_in_one_error(n):
    """Not a bare ValueError ('no usable order candidate'): an input error naming the option."""
    from sysid.errors import InputError
    from sysid.identification.n4sid import N4SID

    rng = np.random.default_rng(0)
    u = rng.standard_normal((n, 3))
    y = np.cumsum(u, axis=0) * 0.01 + 1e-3 * rng.standard_normal((n, 3))
    with pytest.raises(InputError, match="^order: "):
        N4SID(order="auto").fit(u, y, dt=0.01)
