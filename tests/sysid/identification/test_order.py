"""Order selection rules."""

from __future__ import annotations

import numpy as np

from sysid.identification.order import Candidate, aic, gap_order, nrmse_fit, select_order


def test_nrmse_fit_conventions(rng):
    y = rng.normal(size=(200, 2))
    np.testing.assert_allclose(nrmse_fit(y, y), 100)
    np.testing.assert_allclose(nrmse_fit(y, np.tile(y.mean(axis=0), (200, 1))), 0, atol=1e-12)
    assert np.all(nrmse_fit(y, y + 0.1 * rng.normal(size=y.shape)) < 100)


def test_gap_order_finds_the_drop():
    assert gap_order(np.array([10, 8, 7, 0.01, 0.009, 0.008]), 5) == 3
    assert gap_order(np.array([1.0, 0.5, 0.25, 0.125]), 3) in (1, 2, 3)


def test_aic_penalises_parameters():
    assert aic(1.0, 1000, 10) < aic(1.0, 1000, 20)
    assert aic(0.5, 1000, 10) < aic(1.0, 1000, 10)


def test_select_smallest_order_within_tolerance():
    cands = [Candidate(1, 80.0, 0.0, True), Candidate(2, 99.0, -5.0, True), Candidate(3, 99.05, -6.0, True),
             Candidate(4, 99.5, -7.0, False)]
    n, dec = select_order(cands, tolerance=0.1)
    assert n == 2  # 4 is unstable, 3 is within 0.1 pp of 2
    assert dec["ranking"][0] == 2 and dec["by_aic"] == 3
    n, _ = select_order(cands, tolerance=0.1, allow_unstable=True)
    assert n == 4
    n, _ = select_order(cands, tolerance=1.0, allow_unstable=True)
    assert n == 2


def test_unusable_candidates_are_skipped():
    cands = [Candidate(1, float("nan"), np.inf, True, False, "no real log"), Candidate(2, 90.0, 0.0, True)]
    n, dec = select_order(cands)
    assert n == 2 and dec["candidates"][0]["note"] == "no real log"
