"""Motion-capture sampling: noise levels, occlusion gaps, timestamp jitter.

A noise level is measured on 10 s of hover (1,201 frames a channel: a 10 % bound is 5 standard errors of
the estimate; 20 s cost twice the CPU for 7)."""

from __future__ import annotations

import functools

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
    flight = simulate(hover(duration=10.0), mocap=MocapParams(position_noise_std=std), seed=5)
    err = flight.position - flight.truth_position
    measured = np.std(err, axis=0)
    assert np.all(np.abs(measured / std - 1.0) < 0.10), measured


def test_measured_attitude_noise_has_the_configured_std():
    std = 3e-3
    flight = simulate(hover(duration=10.0), mocap=MocapParams(attitude_noise_std=std), seed=6)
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
    flight = simulate(hover(duration=10.0), mocap=params, seed=8)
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


# --- frozen frames and position-only mocap -----------------------------------------


@functools.lru_cache(maxsize=None)
def _freeze_flight(orientation: bool = True):
    """30 s of hover on a 100 Hz mocap that freezes, simulated once per setting (the tests only read it)."""
    params = MocapParams(rate_hz=100.0, freeze_probability=0.01, freeze_frames=(3, 20), orientation=orientation)
    return simulate(hover(duration=30.0), mocap=params, seed=12)


def test_frozen_frames_repeat_the_last_position_bit_for_bit_then_the_truth_resumes():
    flight = _freeze_flight()
    mask = mc.freeze_mask(flight)
    p = flight.position
    assert mask.sum() == flight.meta["mocap"]["frozen_frames"] > 50
    assert not mask[0]
    k = np.flatnonzero(mask)
    assert np.array_equal(p[k], p[k - 1])  # bit for bit, and so for the whole run
    assert np.array_equal(flight.quaternion[k], flight.quaternion[k - 1])
    # outside the freezes no two consecutive frames agree (1 mm noise)
    fresh = np.flatnonzero(~mask[1:]) + 1
    assert not np.any(np.all(p[fresh] == p[fresh - 1], axis=1))
    # the frame after a freeze is the measured truth again: a jump back
    after = np.array([s + n for s, n in flight.meta["mocap"]["freezes"] if s + n < flight.n_samples])
    err = p[after] - flight.truth_position[after]
    assert np.all(np.abs(err) < 6e-3)
    assert np.all(np.isfinite(flight.truth_position))


@pytest.mark.parametrize("probability,lengths", [(0.002, (3, 20)), (0.01, (3, 30)), (0.005, (5, 5))])
def test_freezes_have_the_configured_rate_and_lengths(probability, lengths):
    params = MocapParams(freeze_probability=probability, freeze_frames=lengths)
    frozen = mc.draw(params, 300_000, np.random.SeedSequence(13)).frozen
    runs = np.array(mc.freeze_runs(frozen))
    starts, sizes = runs[:, 0], runs[:, 1]
    # a freeze may start at any tracked frame that is not frozen nor the frame right after one
    eligible = frozen.size - frozen.sum() - len(runs)
    assert abs(len(runs) / eligible / probability - 1.0) < 0.1
    assert sizes.min() >= lengths[0] and sizes.max() <= lengths[1]
    assert abs(sizes.mean() / (0.5 * (lengths[0] + lengths[1])) - 1.0) < 0.05
    assert set(np.unique(sizes)) == set(range(lengths[0], lengths[1] + 1))
    assert np.all(np.diff(starts) > sizes[:-1])  # runs are separated by a tracked frame
    assert np.array_equal(mc.freeze_runs(frozen), runs.tolist())


def test_freezes_do_not_change_the_other_draws_and_are_off_by_default():
    a = mc.draw(MocapParams(dropout_probability=0.05), 5000, np.random.SeedSequence(14))
    b = mc.draw(MocapParams(dropout_probability=0.05, freeze_probability=0.01), 5000, np.random.SeedSequence(14))
    for name in ("jitter_s", "position_noise", "attitude_noise", "occluded"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not a.frozen.any() and b.frozen.any()
    # a freeze holds the last tracked pose: it never starts right after an occluded frame
    starts = np.array([s for s, _ in mc.freeze_runs(b.frozen)])
    assert not b.occluded[starts - 1].any()


def test_position_only_mocap_reports_no_orientation():
    with_q = _freeze_flight()
    without = _freeze_flight(orientation=False)
    assert with_q.has_orientation and not without.has_orientation
    assert np.isnan(without.quaternion).all()
    assert without.meta["mocap"]["orientation"] is False and with_q.meta["mocap"]["orientation"] is True
    assert np.array_equal(without.position, with_q.position)
    assert np.array_equal(without.truth_quaternion, with_q.truth_quaternion)


def test_frame_measurer_freezes_like_the_vectorised_measure(rng):
    params = MocapParams(dropout_probability=0.1, freeze_probability=0.05, attitude_noise_std=0.05)
    n = 800
    draws = mc.draw(params, n, np.random.SeedSequence(15))
    assert draws.frozen.any() and draws.occluded.any()
    p = rng.normal(size=(n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for orientation in (True, False):
        vp, vq = mc.measure(p, q, draws, orientation=orientation)
        one = mc.FrameMeasurer(draws, orientation=orientation)
        fp, fq = zip(*(one(k, p[k].tolist(), q[k].tolist()) for k in range(n)))
        assert np.allclose(np.array(fp), vp, atol=1e-15, equal_nan=True)
        assert np.allclose(np.array(fq), vq, atol=1e-15, equal_nan=True)
        assert np.isnan(vq).all() != orientation


@pytest.mark.parametrize(
    "kwargs",
    [
        {"freeze_probability": 1.0},
        {"freeze_probability": -0.1},
        {"freeze_frames": (0, 3)},
        {"freeze_frames": (5, 3)},
        {"freeze_frames": (2.5, 3)},
        {"freeze_frames": 3},
        {"orientation": "no"},
    ],
)
def test_bad_freeze_and_orientation_settings_are_refused(kwargs):
    with pytest.raises(ValueError, match="freeze|orientation"):
        MocapParams(**kwargs)
