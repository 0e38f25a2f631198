"""Offline velocity estimate (sysid.data.velocity) against exact simulated truth."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.ingest_flights import simulate

from erg.estimator import VelocityKF
from sysid.data.velocity import METHODS, estimate_velocity, kalman_filter, rts_smoother

DT = 1.0 / 120.0


@pytest.fixture(scope="module")
def truth():
    return simulate(duration=40.0, jitter_ns=0)


def _rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def test_filter_equals_the_online_filter_sample_by_sample(truth, rng):
    y = truth["position"][:600] + 1e-3 * rng.standard_normal((600, 3))
    y[100:104] = np.nan
    offline = kalman_filter(y, DT, R=2e-6, Q=0.05)
    kf = VelocityKF(DT, R=2e-6, Q=0.05)
    kf.reset(y[0])
    online = [np.zeros(3)] + [kf.step(y[k])[1] for k in range(1, 600)]
    np.testing.assert_allclose(offline.velocity, np.array(online), rtol=0, atol=1e-12)


def test_smoother_beats_filter_against_truth(truth, rng):
    y = truth["position"] + 1e-3 * rng.standard_normal(truth["position"].shape)
    v = truth["velocity"]
    f = kalman_filter(y, DT)
    s = rts_smoother(y, DT)
    skip = 120  # initial transient of the filter
    rf, rs = _rmse(f.velocity[skip:], v[skip:]), _rmse(s.velocity[skip:], v[skip:])
    print(f"velocity RMSE vs truth (1 mm noise, 120 Hz): filter {rf * 1000:.1f} mm/s, smoother {rs * 1000:.1f} mm/s")
    assert rf < 0.03
    assert rs < 0.6 * rf
    assert _rmse(s.position, truth["position"]) < 1e-3  # smoothed position better than the raw noise


def test_runs_are_estimated_independently(truth, rng):
    y = truth["position"] + 1e-3 * rng.standard_normal(truth["position"].shape)
    n = y.shape[0]
    runs = [(0, 2000), (2500, n)]
    v = estimate_velocity(y, DT, runs=runs)
    assert np.all(np.isnan(v[2000:2500]))
    alone = rts_smoother(y[2500:], DT).velocity
    np.testing.assert_allclose(v[2500:], alone, atol=1e-12)
    # a corrupted first run does not leak into the second
    y2 = y.copy()
    y2[:2000] += 5.0
    np.testing.assert_allclose(estimate_velocity(y2, DT, runs=runs)[2500:], alone, atol=1e-12)


def test_short_gap_of_nan_is_bridged_by_prediction(truth, rng):
    y = truth["position"] + 1e-3 * rng.standard_normal(truth["position"].shape)
    y[1000:1006] = np.nan
    v = estimate_velocity(y, DT)
    assert np.all(np.isfinite(v))
    assert _rmse(v[990:1016], truth["velocity"][990:1016]) < 0.03


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="method"):
        estimate_velocity(np.zeros((10, 3)), DT, method="spline")
    with pytest.raises(ValueError, match="shape"):
        estimate_velocity(np.zeros((10, 2)), DT)


def _textbook_rts(y, dt, R, q):
    """Time-varying RTS smoother written out sample by sample (reference for the bulk path)."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Qd = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    out = np.empty(y.shape)
    for a in range(3):
        n = y.shape[0]
        xf, Pf, xp, Pp = np.zeros((n, 2)), np.zeros((n, 2, 2)), np.zeros((n, 2)), np.zeros((n, 2, 2))
        x, P = np.array([y[0, a], 0.0]), np.diag([R, 1.0])
        for k in range(n):
            if k:
                x, P = F @ x, F @ P @ F.T + Qd
            xp[k], Pp[k] = x, P
            if k and np.isfinite(y[k, a]):
                K = P[:, 0] / (P[0, 0] + R)
                x = x + K * (y[k, a] - x[0])
                P = P - np.outer(K, P[0])
            xf[k], Pf[k] = x, P
        xs = xf.copy()
        for k in range(n - 2, -1, -1):
            C = Pf[k] @ F.T @ np.linalg.inv(Pp[k + 1])
            xs[k] = xf[k] + C @ (xs[k + 1] - xp[k + 1])
        out[:, a] = xs[:, 1]
    return out


def test_bulk_smoother_equals_the_textbook_recursion_across_gaps(truth, rng):
    y = truth["position"][:1500] + 1e-3 * rng.standard_normal((1500, 3))
    for a, b in [(300, 301), (310, 314), (900, 906)]:  # gaps, one inside the previous one's transient
        y[a:b] = np.nan
    fast = rts_smoother(y, DT, R=1e-6, Q=0.01).velocity
    ref = _textbook_rts(y, DT, 1e-6, 0.01)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)


def test_bulk_smoother_equals_the_textbook_recursion_with_random_dropouts(truth, rng):
    n = 3000
    y = truth["position"][:n] + 1e-3 * rng.standard_normal((n, 3))
    y[rng.random(n) < 0.01] = np.nan  # isolated and clustered dropouts, some inside transients
    y[2000:2003] = np.nan
    y[2500:2503] = np.nan  # the same gap length again: the recovery gains are reused
    y[1200, 1] = np.nan  # one axis only
    fast = rts_smoother(y, DT).velocity
    ref = _textbook_rts(y, DT, 1e-6, 0.01)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)
    filt = kalman_filter(y, DT)
    kf = VelocityKF(DT)
    kf.reset(y[0])
    online = np.array([np.zeros(3)] + [kf.step(y[k])[1] for k in range(1, n)])
    np.testing.assert_allclose(filt.velocity, online, rtol=0, atol=1e-9)


def test_cached_paths_give_the_fresh_estimate_bit_for_bit(truth, rng, monkeypatch):
    """The steps off the steady state a record leaves cached (start, interrupted recoveries, one-axis
    gaps) give the next record of that grid and noise the estimate a fresh model gives, to the bit;
    and a full cache computes the steps it no longer keeps."""
    import sysid.data.velocity as velocity

    n = 2000
    y = truth["position"][:n] + 1e-3 * rng.standard_normal((n, 3))
    y[rng.random(n) < 0.02] = np.nan
    y[700:705, 2] = np.nan
    z = y.copy()
    z[1000:1001] = np.nan  # one new path besides the cached ones
    velocity._cached_axes.cache_clear()
    fresh = {m: estimate_velocity(z, DT, method=m) for m in METHODS}
    velocity._cached_axes.cache_clear()
    for m in METHODS:
        estimate_velocity(y, DT, method=m)  # fills the cache with y's paths
        assert velocity._cached_axes(DT, (1e-6,) * 3, (0.01,) * 3)[0]._off_steady.next  # really cached
        np.testing.assert_array_equal(estimate_velocity(z, DT, method=m), fresh[m])
    velocity._cached_axes.cache_clear()
    monkeypatch.setattr(velocity, "_STEPS_MAX", 0)  # nothing kept: every step computed
    for m in METHODS:
        np.testing.assert_array_equal(estimate_velocity(z, DT, method=m), fresh[m])
    velocity._cached_axes.cache_clear()


def test_a_full_cache_is_freed_with_its_model(truth, rng, monkeypatch):
    """The off-steady cache's budget belongs to each model: once one grid's models have filled theirs,
    the models of a new grid (or of the same grid after the cache is cleared) still keep their steps.
    (With one count for the whole process, a long-lived process once full cached nothing after.)"""
    import sysid.data.velocity as velocity

    y = truth["position"][:1500] + 1e-3 * rng.standard_normal((1500, 3))
    y[rng.random(1500) < 0.02] = np.nan
    monkeypatch.setattr(velocity, "_STEPS_MAX", 3)
    velocity._cached_axes.cache_clear()
    estimate_velocity(y, DT)
    full = velocity._cached_axes(DT, (1e-6,) * 3, (0.01,) * 3)
    assert [one._kept for one in full] == [3, 3, 3]  # every axis filled its budget
    estimate_velocity(y, DT, R=2e-6)  # another grid's models: their own budget
    assert all(one._kept == 3 for one in velocity._cached_axes(DT, (2e-6,) * 3, (0.01,) * 3))
    velocity._cached_axes.cache_clear()
    estimate_velocity(y, DT)
    assert [one._kept for one in velocity._cached_axes(DT, (1e-6,) * 3, (0.01,) * 3)] == [3, 3, 3]  # kept again
    velocity._cached_axes.cache_clear()


@pytest.mark.parametrize("m", [1, 2, 3, 70])
@pytest.mark.parametrize("gain", ["filter", "smoother"])
def test_bulk_recursion_equals_the_state_space_loop_also_in_place(m, gain, rng, monkeypatch):
    """The second-order recursion (lfilter) is x_k = M x_{k-1} + B u_k from x_{-1}, also when
    its output overwrites its input (as the backward pass does), across block boundaries."""
    import sysid.data.velocity as velocity

    model = velocity._Model(DT, 1e-6, 0.01)
    M, B = (model.A, model.K[:, :, None]) if gain == "filter" else (model.C, model.D)
    x0 = rng.normal(size=(3, 2))
    u = rng.normal(size=(m, 3, B.shape[2]))
    x, expected = x0, []
    for k in range(m):
        x = np.einsum("aij,aj->ai", M, x) + np.einsum("aij,aj->ai", B, u[k])
        expected.append(x)
    monkeypatch.setattr(velocity, "_BLOCK", 16)  # several blocks for the longest run
    np.testing.assert_allclose(velocity._lti_run(M, B, x0, u), expected, rtol=0, atol=1e-12)
    if B.shape[2] == 2:
        buf = u.copy()
        velocity._lti_run(M, B, x0, buf, out=buf)
        np.testing.assert_allclose(buf, expected, rtol=0, atol=1e-12)


def test_a_run_with_an_axis_never_measured_has_no_estimate(truth, rng):
    y = truth["position"][:3000] + 1e-3 * rng.standard_normal((3000, 3))
    y[1500:, 2] = np.nan  # the second run never measures z
    v = estimate_velocity(y, DT, runs=[(0, 1500), (1500, 3000)])
    assert np.isfinite(v[:1500]).all()
    assert np.isnan(v[1500:]).all()  # on every axis, not only z
    np.testing.assert_array_equal(v[:1500], estimate_velocity(y[:1500], DT))
