"""Prediction from a measured state (issue 23 item 7): ``model.predict(dataset, horizon=H, start="measured")``
and metrics.json ``prediction`` {H: mean position error [m]} from ``sysid validate``."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from helpers.paper import PAPER_A, PAPER_B, PAPER_C, PAPER_D
from helpers.validation_data import reference_steps, split_of

from sysid.data.dataset import Dataset, Segment
from sysid.identification.model import Matrices, StateSpaceModel
from sysid.identification.prediction import mean_position_error, predict_from_measured
from sysid.validation.validate import validate
from sysid.identification.realization import c2d_zoh

DT = 0.01


def _flight(seed, A=PAPER_A, B=PAPER_B, noise=0.0, seconds=60.0, vel_noise=0.0):
    """A flight of the linear model with its TRUE velocity as the estimate (plus optional noise)."""
    rng = np.random.default_rng(seed)
    n = int(seconds / DT)
    u = reference_steps(rng, n, DT)
    Ad, Bd = c2d_zoh(A, B, DT)
    x = np.zeros(6)
    p, v = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n):
        p[k] = PAPER_C @ x
        v[k] = PAPER_C @ (A @ x + B @ u[k])
        x = Ad @ x + Bd @ u[k]
    p = p + noise * rng.standard_normal(p.shape)
    v = v + vel_noise * rng.standard_normal(v.shape)
    half = n // 2
    return Dataset(dt=DT, t=np.arange(n) * DT, position=p, quaternion=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
                   reference=u, velocity=v, valid=np.ones(n, bool), interpolated=np.zeros(n, bool),
                   outlier=np.zeros(n, bool),
                   segments=(Segment("seg0", 0, half, ("x", "y", "z")), Segment("seg1", half, n, ("x", "y", "z"))),
                   metadata={"sha256": hashlib.sha256(f"pm-{seed}".encode()).hexdigest(), "source": "sim"})


def _model(datasets, A=PAPER_A, B=PAPER_B):
    Ad, Bd = c2d_zoh(A, B, DT)
    return StateSpaceModel(dt=DT, discrete=Matrices(Ad, Bd, PAPER_C, PAPER_D), continuous=Matrices(A, B, PAPER_C, PAPER_D),
                           structure="decoupled", state_basis="position-velocity (approximately)",
                           provenance={"datasets": [d.id for d in datasets], "split": split_of(datasets)})


def test_the_true_model_predicts_the_noise_free_flight_exactly_at_every_horizon():
    ds = _flight(1)
    model = _model([ds])
    for h in (1, 10, 50):
        p_hat = model.predict(ds, horizon=h, start="measured")
        assert p_hat.shape == ds.position.shape
        for s in ds.segments:
            assert np.isnan(p_hat[s.start : s.start + h]).all()  # no start inside the segment yet
        ok = np.isfinite(p_hat).all(axis=1)
        np.testing.assert_allclose(p_hat[ok], ds.position[ok], atol=1e-9)


def test_the_error_grows_with_the_horizon_and_a_wrong_model_errs_more():
    ds = _flight(2, noise=1e-3, vel_noise=0.01)
    good = _model([ds])
    wrong = _model([ds], A=1.5 * PAPER_A, B=1.5 * PAPER_B)  # dynamics 50 % too fast (same DC gain)
    segs = [(ds.reference[s.start:s.stop], ds.position[s.start:s.stop], ds.velocity[s.start:s.stop], None)
            for s in ds.segments]
    e_good = [mean_position_error(good, segs, h) for h in (1, 10, 50)]
    e_wrong = [mean_position_error(wrong, segs, h) for h in (1, 10, 50)]
    assert e_good[0] < e_good[1] < e_good[2] < 0.01
    assert e_wrong[2] > 2 * e_good[2]
    # unmeasured targets (and starts) are not counted: corrupting them changes nothing
    p = segs[0][1].copy()
    measured = np.ones(len(p), bool)
    measured[100:200] = False
    p[100:200] += 5.0
    corrupted = [(segs[0][0], p, segs[0][2], measured)]
    clean = [(segs[0][0], segs[0][1], segs[0][2], measured)]
    assert mean_position_error(good, corrupted, 10) == pytest.approx(mean_position_error(good, clean, 10), rel=1e-12)


def test_validate_reports_the_mean_error_per_horizon():
    train, held = _flight(3, noise=1e-3), _flight(4, noise=1e-3)
    metrics = validate(_model([train, held]), [train, held], predict_horizons=(1, 10, 50)).metrics()
    pred = metrics["prediction"]
    assert set(pred) == {"1", "10", "50"} and metrics["prediction_dt"] == DT
    # the true model: the error is the mocap noise of start and target (2 x 1 mm per axis), at any horizon
    assert all(0.0015 < pred[h] < 0.004 for h in pred)


def test_bad_horizons_and_starts_are_refused():
    ds = _flight(5, seconds=4.0)
    model = _model([ds])
    with pytest.raises(ValueError, match="start"):
        model.predict(ds, horizon=5, start="simulated")
    with pytest.raises(ValueError, match="horizon"):
        model.predict(ds, horizon=0, start="measured")
    with pytest.raises(ValueError, match="horizon"):
        predict_from_measured(model, ds.reference, ds.position, ds.velocity, 0)


def _lagged_model(delay=0):
    """Per axis p' = v, v' = w, w' = (6 (r - p) - 4 v - w) / 0.1: an attitude lag that [p; p_dot] does
    not measure (9 states); with ``delay`` samples of input delay as states (sysid.identification.delay)."""
    from sysid.identification.delay import augment

    I3, Z3 = np.eye(3), np.zeros((3, 3))
    A = np.block([[Z3, I3, Z3], [Z3, Z3, I3], [-60 * I3, -40 * I3, -10 * I3]])
    B = np.vstack([Z3, Z3, 60 * I3])
    C = np.hstack([I3, Z3, Z3])
    Ad, Bd = c2d_zoh(A, B, DT)
    Ad, Bd, A, B, C, D = augment(Ad, Bd, A, B, C, np.zeros((3, 3)), [delay] * 3, DT)
    kw = {"delay": {a: {"samples": delay, "seconds": delay * DT} for a in "xyz"}} if delay else {}
    return StateSpaceModel(dt=DT, discrete=Matrices(Ad, Bd, C, D), continuous=Matrices(A, B, C, D),
                           inputs=("ref_x", "ref_y", "ref_z"), **kw)


@pytest.mark.parametrize("delay", [0, 4])
def test_unmeasured_and_delay_states_come_from_the_record_so_the_true_model_predicts_exactly(delay):
    """The attitude lag is estimated by the model run on the record before t0 (the governor's observer)
    and the delay states are the recorded inputs: after the observer has converged, the true model
    predicts its own noise-free flight exactly at every horizon.  (The minimum-norm state, the lag at
    zero, errs by centimetres at 0.5 s.)"""
    model = _lagged_model(delay)
    rng = np.random.default_rng(7)
    n = 3000
    u = reference_steps(rng, n, DT)
    y = model.simulate(u)
    d = model.discrete
    # the true velocity: C A x of the continuous plant (the delayed input has no direct term on p_dot)
    x, v = np.zeros(model.order), np.zeros((n, 3))
    for k in range(n):
        v[k] = d.C @ model.continuous.A @ x
        x = d.A @ x + d.B @ u[k]
    for h in (1, 10, 50):
        p_hat = predict_from_measured(model, u, y, v, h)
        late = slice(300 + h, n)  # the lag's observer converges in a fraction of a second
        np.testing.assert_allclose(p_hat[late], y[late], atol=1e-8)
    # dropouts: a sample not measured starts no prediction, and its fill does not mislead the state
    measured = np.ones(n, bool)
    measured[1000:1030] = False
    y_fill = y.copy()
    y_fill[1000:1030] += 0.3
    p_hat = predict_from_measured(model, u, y_fill, v, 10, measured)
    assert np.isnan(p_hat[1010:1040]).all()
    np.testing.assert_allclose(p_hat[1040:], y[1040:], atol=1e-8)
