"""Validation metrics against their definitions and analytic responses."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from sysid.validation import metrics as M


# -- fit / RMSE -------------------------------------------------------------------------
def test_fit_definition_by_hand():
    y = np.array([[1.0], [2.0], [3.0]])
    y_hat = y + np.array([[1.0], [0.0], [0.0]])
    # ||e|| = 1, ||y - mean|| = sqrt(2)
    assert M.fit_percent(y, y_hat)[0] == pytest.approx(100 * (1 - 1 / np.sqrt(2)))


def test_fit_perfect_mean_and_scale(rng):
    y = rng.standard_normal((500, 3)).cumsum(axis=0)
    assert np.allclose(M.fit_percent(y, y), 100.0)
    assert np.allclose(M.fit_percent(y, np.tile(y.mean(axis=0), (500, 1))), 0.0)
    y_hat = y + 0.1 * rng.standard_normal(y.shape)
    assert np.allclose(M.fit_percent(3.7 * y, 3.7 * y_hat), M.fit_percent(y, y_hat))
    assert np.all(M.fit_percent(y, y_hat) < 100.0)


def test_fit_pools_segments_like_their_concatenation(rng):
    a, b = rng.standard_normal((100, 2)), rng.standard_normal((60, 2)) + 1.0
    ha, hb = a + 0.2, b - 0.1
    pooled = M.fit_percent([a, b], [ha, hb])
    assert np.allclose(pooled, M.fit_percent(np.vstack([a, b]), np.vstack([ha, hb])))


def test_fit_shape_mismatch_and_constant_channel():
    with pytest.raises(ValueError, match="differ in shape"):
        M.fit_percent(np.zeros((5, 2)), np.zeros((5, 3)))
    y = np.column_stack([np.ones(10), np.arange(10.0)])
    fit = M.fit_percent(y, y)
    assert np.isnan(fit[0]) and fit[1] == 100.0


def test_rmse_of_constant_offset(rng):
    y = rng.standard_normal((200, 3))
    assert np.allclose(M.rmse(y, y + np.array([0.1, -0.2, 0.0])), [0.1, 0.2, 0.0])


# -- correlation ------------------------------------------------------------------------
def test_autocorrelation_of_ar1_follows_phi_power_k(rng):
    phi = 0.8
    e = signal.lfilter([1.0], [1.0, -phi], rng.standard_normal(200_000))[:, None]
    r = M.autocorrelation(e, 5)[:, 0]
    assert r[0] == 1.0
    assert np.allclose(r, phi ** np.arange(6), atol=0.02)


def test_autocorrelation_never_joins_segments():
    a, b = np.ones((3, 1)), -np.ones((3, 1))
    # within segments: lag-1 products 2 + 2 over energy 6; joining would add -1
    assert M.autocorrelation([a, b], 1)[1, 0] == pytest.approx(4 / 6)
    assert M.autocorrelation(np.vstack([a, b]), 1)[1, 0] == pytest.approx(3 / 6)


def test_band_and_allowance():
    assert M.confidence_band(10_000, 0.99) == pytest.approx(2.5758 / 100, rel=1e-4)
    assert M.allowed_excursions(25, 0.99) == 2  # P(B(25, .01) <= 2) = 0.998 >= 0.99 > P(<= 1) = 0.974
    with pytest.raises(ValueError):
        M.confidence_band(100, 1.5)


def test_whiteness_false_alarm_rate_is_small(rng):
    rejected = sum(not M.whiteness_test(rng.standard_normal((2000, 1))).all_white for _ in range(300))
    assert rejected / 300 < 0.03


def test_whiteness_rejects_coloured_residuals(rng):
    e = signal.lfilter([1.0], [1.0, -0.3], rng.standard_normal((5000, 2)), axis=0)
    res = M.whiteness_test(e)
    assert not res.white.any()
    assert np.all(res.outside >= 1)  # lag 1 (0.3) far outside; lag 3 (0.027) inside the 0.036 band
    assert np.all(res.ljung_box_p < 0.01)
    assert res.acf.shape == (26, 2) and res.lags[-1] == 25


def test_whiteness_sees_a_bias_as_correlation(rng):
    e = 0.5 + rng.standard_normal((5000, 1))
    assert not M.whiteness_test(e).all_white


def test_cross_correlation_finds_the_delay(rng):
    u = np.repeat(rng.standard_normal(400), 10)[:, None]  # piecewise constant, like steps
    d = 7
    e = np.zeros_like(u)
    e[d:] = u[:-d]
    e += 0.01 * rng.standard_normal(e.shape)
    r = M.cross_correlation(u, e, 20)
    assert r.shape == (41, 1, 1)
    assert int(np.argmax(r[:, 0, 0])) - 20 == d
    res = M.independence_test(u, e, 20)
    assert not res.all_independent


def test_independence_of_unrelated_noise_and_untested_input(rng):
    n = 6000
    u = np.column_stack([np.repeat(rng.standard_normal(n // 100), 100), np.full(n, 3.0)])
    e = rng.standard_normal((n, 1))
    res = M.independence_test(u, e, 25)
    assert res.tested.tolist() == [[True], [False]]
    assert res.all_independent
    assert np.all(np.isnan(res.ccf[:, 1, 0]))


# -- steps ------------------------------------------------------------------------------
def test_detect_steps_per_channel():
    u = np.zeros((100, 2))
    u[20:, 0] = 0.5
    u[60:, 0] = 0.1
    u[40:, 1] = -0.3
    u[70:, 1] = -0.31  # below min_amplitude
    steps = M.detect_steps(u, min_amplitude=0.05)
    assert [(s.channel, s.index, s.stop) for s in steps] == [(0, 20, 60), (1, 40, 100), (0, 60, 100)]
    assert steps[0].amplitude == pytest.approx(0.5) and steps[2].amplitude == pytest.approx(-0.4)


def test_first_order_step_characteristics_match_analytic():
    tau, dt = 0.8, 1e-3
    t = np.arange(0, 10, dt)
    y = 2.0 + 0.5 * (1 - np.exp(-t / tau))
    ch = M.step_characteristics(y, dt, initial=2.0, final=2.5)
    assert ch.rise_time == pytest.approx(tau * np.log(9), rel=1e-3)
    assert ch.settling_time == pytest.approx(tau * np.log(50), abs=2 * dt)
    assert ch.overshoot_percent == 0.0


def test_second_order_overshoot_matches_analytic():
    zeta, wn, dt = 0.4, 2.0, 1e-3
    t = np.arange(0, 20, dt)
    _, y = signal.step(([wn**2], [1, 2 * zeta * wn, wn**2]), T=t)
    ch = M.step_characteristics(-0.3 * y, dt, initial=0.0, final=-0.3)  # downward step
    assert ch.overshoot_percent == pytest.approx(100 * np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), rel=1e-3)
    assert ch.rise_time > 0 and ch.settling_time > ch.rise_time


def test_step_characteristics_undefined_cases():
    dt = 0.01
    flat = M.step_characteristics(np.zeros(100), dt)
    assert np.isnan(flat.rise_time) and np.isnan(flat.overshoot_percent)
    slow = M.step_characteristics(np.linspace(0, 0.5, 100), dt, initial=0.0, final=1.0)
    assert np.isnan(slow.rise_time) and np.isnan(slow.settling_time)


# -- invariances (property-based) -------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(1e-3, 1e3),
    offset=st.floats(-100, 100),
    noise=st.floats(1e-3, 2.0),
)
def test_fit_is_invariant_to_units_and_origin(seed, scale, offset, noise):
    g = np.random.default_rng(seed)
    y = g.standard_normal((64, 2)).cumsum(axis=0) + g.standard_normal(2)
    y_hat = y + noise * g.standard_normal(y.shape)
    fit = M.fit_percent(y, y_hat)
    assert np.allclose(M.fit_percent(scale * y + offset, scale * y_hat + offset), fit, atol=1e-6)
    assert np.all(fit <= 100.0)
    assert np.allclose(M.rmse(scale * y + offset, scale * y_hat + offset), scale * M.rmse(y, y_hat), rtol=1e-9)
