"""Motion-capture sampling: noise levels, occlusion gaps, timestamp jitter."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.sim import EPOCH_NS, MocapParams, hover, simulate
from sysid.sim import mocap as mc


def _gaps(mask):
    """Lengths of the runs of True in ``mask``."""
    edges = np.diff(np.r_[0, mask.astype(int), 0])
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


@pytest.mark.parametrize("std", [1e-3, 4e-3])
def test_measured_position_noise_has_the_configured_std(std):
    flight = simulate(hover(duration=20.0), mocap=MocapParams(position_noise_std=std), seed=5)
    err = flight.position - flight.truth_position
    measured = np.std(err, axis=0)
    assert np.all(np.abs(measured / std - 1.0) < 0.10), measured


def test_measured_attitude_noise_has_the_configured_std():
    std = 3e-3
    flight = simulate(hover(duration=20.0), mocap=MocapParams(attitude_noise_std=std), seed=6)
    q, qt = flight.quaternion, flight.truth_quaternion
    cos_half = np.clip(np.abs(np.sum(q * qt, axis=1)), 0.0, 1.0)
    angle = 2.0 * np.arccos(cos_half)  # total rotation: E[angle^2] = 3 std^2
    assert abs(np.sqrt(np.mean(angle**2) / 3.0) / std - 1.0) < 0.10
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert np.all(q[:, 3] >= 0)


@pytest.mark.parametrize("rate,gap", [(0.02, 3.0), (0.10, 8.0), (0.05, 1.0)])
def test_dropouts_have_the_configured_rate_and_gap_length(rate, gap):
    params = MocapParams(dropout_probability=rate, dropout_mean_gap=gap)
    occluded = mc.draw(params, 200_000, np.random.SeedSequence(1)).occluded
    assert abs(occluded.mean() / rate - 1.0) < 0.15
    assert abs(_gaps(occluded).mean() / gap - 1.0) < 0.15


def test_no_dropouts_by_default():
    assert not mc.draw(MocapParams(), 10_000, np.random.SeedSequence(2)).occluded.any()


def test_occluded_frames_are_nan_rows_in_position_and_attitude_only():
    flight = simulate(hover(duration=20.0), mocap=MocapParams(dropout_probability=0.05), seed=7)
    miss_p = np.isnan(flight.position)
    miss_q = np.isnan(flight.quaternion)
    assert np.all(miss_p.all(axis=1) == miss_p.any(axis=1))  # whole rows
    assert np.array_equal(miss_p[:, 0], miss_q[:, 0])
    assert 0.02 < miss_p[:, 0].mean() < 0.10
    assert np.all(np.isfinite(flight.truth_position))
    assert np.all(np.isfinite(flight.truth_quaternion))
    assert flight.t_ns.size == flight.position.shape[0]  # occluded frames keep their stamp


def test_timestamps_are_strictly_increasing_with_the_configured_jitter():
    params = MocapParams(timestamp_jitter_std_ns=3e5)
    flight = simulate(hover(duration=20.0), mocap=params, seed=8)
    assert flight.t_ns.dtype == np.int64
    d = np.diff(flight.t_ns)
    assert np.all(d > 0)
    assert np.unique(d).size > 100  # really jittered
    nominal = np.arange(flight.n_samples) * 1e9 / params.rate_hz
    jitter = (flight.t_ns - EPOCH_NS) - nominal
    assert abs(np.std(jitter[1:]) / params.timestamp_jitter_std_ns - 1.0) < 0.10
    assert flight.t_ns[0] >= EPOCH_NS


def test_huge_jitter_is_clipped_to_keep_order():
    params = MocapParams(timestamp_jitter_std_ns=1e8)
    draws = mc.draw(params, 5000, np.random.SeedSequence(3))
    t = np.arange(5000) / params.rate_hz + draws.jitter_s
    assert np.all(np.diff(t) > 0)


def test_without_jitter_frames_are_exactly_periodic():
    flight = simulate(hover(duration=2.0), mocap=MocapParams(timestamp_jitter_std_ns=0.0))
    expected = EPOCH_NS + np.rint(np.arange(flight.n_samples) * 1e9 / 120.0).astype(np.int64)
    assert np.array_equal(flight.t_ns, expected)


def test_enabling_dropouts_does_not_change_the_noise():
    a = mc.draw(MocapParams(), 1000, np.random.SeedSequence(4))
    b = mc.draw(MocapParams(dropout_probability=0.1), 1000, np.random.SeedSequence(4))
    assert np.array_equal(a.position_noise, b.position_noise)
    assert np.array_equal(a.jitter_s, b.jitter_s)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"rate_hz": 0.0},
        {"position_noise_std": -1.0},
        {"dropout_probability": 1.0},
        {"dropout_mean_gap": 0.5},
        {"dropout_probability": 0.6, "dropout_mean_gap": 1.0},
    ],
)
def test_bad_mocap_parameters_are_refused(kwargs):
    with pytest.raises(ValueError, match="rate_hz|noise|dropout"):
        MocapParams(**kwargs)


def test_quaternion_helpers_compose_rotations():
    r = np.array([[0.1, -0.2, 0.3]])
    q = mc.rotvec_to_quat(r)
    # q * q is the rotation by 2 r about the same axis
    assert np.allclose(mc.quat_multiply(q, q), mc.rotvec_to_quat(2 * r))
    assert np.allclose(mc.rotvec_to_quat(np.zeros(3)), [0.0, 0.0, 0.0, 1.0])


def test_frame_measurer_agrees_with_the_vectorised_measure(rng):
    params = MocapParams(dropout_probability=0.2, attitude_noise_std=0.05)
    n = 500
    draws = mc.draw(params, n, np.random.SeedSequence(9))
    p = rng.normal(size=(n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)  # both signs of w
    vp, vq = mc.measure(p, q, draws)
    one = mc.FrameMeasurer(draws)
    fp, fq = zip(*(one(k, p[k].tolist(), q[k].tolist()) for k in range(n)))
    assert np.allclose(np.array(fp), vp, atol=1e-15, equal_nan=True)
    assert np.allclose(np.array(fq), vq, atol=1e-15, equal_nan=True)
    assert np.isnan(vp[:, 0]).any()
