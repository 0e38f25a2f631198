"""Online velocity Kalman filter (erg.estimator): model, NaN tolerance, accuracy."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import numpy as np
import pytest

import erg.estimator as est
from erg.estimator import VelocityKF, constant_velocity_model

DT = 1.0 / 120.0


def _step_response(n=2400, dt=DT):
    """Damped second-order step response (x), half of it on y, mirrored on z; position and velocity."""
    t = np.arange(n) * dt
    wn, zeta = 1.36, 0.43
    wd = wn * np.sqrt(1 - zeta**2)

    def resp(tt):
        tt = np.maximum(tt, 0.0)
        return 1 - np.exp(-zeta * wn * tt) * (np.cos(wd * tt) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * tt))

    def dresp(tt):
        pos = tt > 0
        tt = np.maximum(tt, 0.0)
        return pos * wn / np.sqrt(1 - zeta**2) * np.exp(-zeta * wn * tt) * np.sin(wd * tt)

    p1 = resp(t - 2) - resp(t - 10)
    v1 = dresp(t - 2) - dresp(t - 10)
    return np.column_stack([p1, 0.5 * p1, -p1]), np.column_stack([v1, 0.5 * v1, -v1])


def _run(kf, y):
    kf.reset(y[0])
    out = [np.zeros(3)]
    for k in range(1, y.shape[0]):
        out.append(kf.step(y[k])[1])
    return np.array(out)


def test_model_matrices_are_the_discretised_white_acceleration_model():
    F, Qd = constant_velocity_model(0.01, [0.01, 0.02, 0.03])
    assert np.array_equal(F, [[1.0, 0.01], [0.0, 1.0]])
    assert Qd.shape == (3, 2, 2)
    # Q_d = q * [[dt^3/3, dt^2/2], [dt^2/2, dt]] (integral of e^{Fs} G q G^T e^{F^T s})
    np.testing.assert_allclose(Qd[1], 0.02 * np.array([[1e-6 / 3, 5e-5], [5e-5, 0.01]]), rtol=1e-12)
    for q in Qd:
        assert np.all(np.linalg.eigvalsh(q) > 0)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan])
def test_bad_dt_and_noise_are_refused(bad):
    with pytest.raises(ValueError, match="dt"):
        constant_velocity_model(bad, 0.01)
    with pytest.raises(ValueError, match="Q"):
        constant_velocity_model(DT, bad)
    kf = VelocityKF(DT, R=bad)
    with pytest.raises(ValueError, match="R"):
        kf.reset(np.zeros(3))


def test_step_before_reset_is_a_clear_error():
    with pytest.raises(RuntimeError, match="reset"):
        VelocityKF(DT).step(np.zeros(3))


def test_constant_velocity_is_tracked_exactly_without_noise():
    kf = VelocityKF(DT)
    v = np.array([0.3, -0.2, 0.1])
    kf.reset(np.zeros(3))
    for k in range(1, 600):
        p_hat, v_hat = kf.step(v * k * DT)
    np.testing.assert_allclose(v_hat, v, atol=1e-6)
    np.testing.assert_allclose(p_hat, v * 599 * DT, atol=1e-9)


def test_nan_measurement_predicts_only_on_that_axis():
    kf = VelocityKF(DT)
    kf.reset(np.zeros(3))
    v = np.array([0.5, 0.5, 0.5])
    for k in range(1, 240):
        kf.step(v * k * DT)
    P_before = kf.covariance
    p_hat, v_hat = kf.step(np.array([np.nan, 240 * DT * 0.5, np.nan]))
    assert np.all(np.isfinite(p_hat)) and np.all(np.isfinite(v_hat))
    # predicted only on x and z: position advanced by v dt, uncertainty grew
    np.testing.assert_allclose(p_hat, 240 * DT * v, atol=1e-6)
    P = kf.covariance
    assert P[0, 0, 0] > P_before[0, 0, 0] and P[2, 0, 0] > P_before[2, 0, 0]
    assert P[1, 0, 0] < P[0, 0, 0]
    p_hat, v_hat = kf.step(np.full(3, np.nan), dt=2 * DT)  # a whole occluded frame, longer interval
    np.testing.assert_allclose(p_hat, 242 * DT * v, atol=1e-6)


def test_variable_dt_is_used():
    kf_a, kf_b = VelocityKF(DT), VelocityKF(DT)
    kf_a.reset(np.zeros(3))
    kf_b.reset(np.zeros(3))
    z = np.array([0.01, 0.0, 0.0])
    _, va = kf_a.step(z)
    _, vb = kf_b.step(z, dt=2 * DT)
    assert va[0] > vb[0] > 0


def test_paper_noise_settings_give_a_usable_velocity_and_beat_per_step_reading(rng):
    p, v = _step_response()
    y = p + 1e-3 * rng.standard_normal(p.shape)
    vel = _run(VelocityKF(DT, R=1e-6, Q=0.01), y)
    rmse = float(np.sqrt(np.mean((vel[240:] - v[240:]) ** 2)))
    print(f"online KF velocity RMSE (paper R, Q; 1 mm noise, 120 Hz): {rmse * 1000:.1f} mm/s")
    assert rmse < 0.03  # peak speed ~0.5 m/s
    # Reading Q = 0.01 I as a per-step covariance on [p, v] instead (see the module docstring):
    F = np.array([[1.0, DT], [0.0, 1.0]])
    x = np.column_stack([y[0], np.zeros(3)])
    P = np.tile(np.diag([1e-6, 1.0]), (3, 1, 1))
    alt = [np.zeros(3)]
    for k in range(1, y.shape[0]):
        x, P = est.predict(x, P, F, np.tile(0.01 * np.eye(2), (3, 1, 1)))
        x, P = est.update(x, P, y[k], np.full(3, 1e-6))
        alt.append(x[:, 1])
    rmse_alt = float(np.sqrt(np.mean((np.array(alt)[240:] - v[240:]) ** 2)))
    print(f"same filter with Q as a per-step covariance: {rmse_alt * 1000:.1f} mm/s")
    assert rmse_alt > 5 * rmse


def test_estimator_module_imports_numpy_only():
    tree = ast.parse(Path(est.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            imported.add(node.module.split(".")[0])
    assert imported - sys.stdlib_module_names <= {"numpy"}  # numpy and the standard library (math)


def test_from_bundle_uses_the_bundles_rate_and_noise():
    from erg.estimator import VelocityKF

    est = {"kind": "constant-velocity-kf", "rate_hz": 100.0,
           "R": (2e-6 * np.eye(3)).tolist(), "Q": np.diag([0.01, 0.02, 0.03]).tolist()}
    kf = VelocityKF.from_bundle(est)
    assert kf.dt == pytest.approx(0.01)
    kf.reset(np.zeros(3))
    assert np.allclose(kf.covariance[:, 0, 0], 2e-6)
    kf.step(np.array([0.001, 0.0, -0.001]))
    with pytest.raises(ValueError, match="diagonal"):
        VelocityKF.from_bundle(dict(est, R=[[1e-6, 1e-7, 0], [1e-7, 1e-6, 0], [0, 0, 1e-6]])).reset(np.zeros(3))
    with pytest.raises(ValueError, match="constant-velocity-kf"):
        VelocityKF.from_bundle({"kind": "ekf"})


def test_a_changed_noise_setting_is_used_at_the_next_step():
    """The discretised model is cached for a steady loop, but a new Q or R (or one edited in place) is read."""
    import numpy as np

    from erg.estimator import VelocityKF

    a, b = VelocityKF(0.01, R=1e-6, Q=np.array([0.01, 0.01, 0.01])), VelocityKF(0.01, R=1e-6, Q=0.5)
    for kf in (a, b):
        kf.reset(np.zeros(3))
    rng = np.random.default_rng(0)
    for k in range(50):
        p = np.array([0.01 * k, 0.0, 0.0]) + 1e-4 * rng.standard_normal(3)
        if k == 10:
            a.Q[:] = 0.5  # in place: the two filters are the same from here
        va, vb = a.step(p)[1], b.step(p)[1]
    np.testing.assert_allclose(a.covariance, b.covariance, rtol=1e-6)


def test_a_step_is_the_array_predict_and_update():
    """VelocityKF.step computes per axis in floats what erg.estimator.predict and update compute on the
    (3, ...) arrays (and sysid.data.velocity offline): from the same state, the same numbers to rounding
    (amplified by the update's P - K P, whose gain is near 1 at mocap noise), over jittered frame
    intervals, axes occluded alone and frames with no measurement at all."""
    rng = np.random.default_rng(7)
    R, Q = np.array([1e-6, 2e-6, 3e-6]), np.array([0.01, 0.02, 0.03])
    kf = VelocityKF(DT, R=R, Q=Q)
    kf.reset(rng.normal(size=3), rng.normal(size=3))
    statuses = set()
    for k in range(600):
        x, P = kf._x.copy(), kf.covariance
        dt = float(rng.choice([DT, 0.01, 0.013]))
        z = rng.normal(scale=0.01, size=3) + x[:, 0]
        if k % 7 == 0:
            z[k % 3] = np.nan
        if k % 31 == 0:
            z[:] = np.nan
        x, P = est.update(*est.predict(x, P, *constant_velocity_model(dt, Q)), z, R)
        p_hat, v_hat = kf.step(z, dt)
        statuses.add(kf.status)
        np.testing.assert_allclose(np.column_stack([p_hat, v_hat]), x, rtol=1e-12, atol=0)
        np.testing.assert_allclose(kf.covariance, P, rtol=0, atol=1e-12 * np.abs(P).max())
        assert np.array_equal(kf.covariance, np.swapaxes(kf.covariance, 1, 2))  # symmetric, as update returns it
    assert statuses == {"ok", "predicted"}
