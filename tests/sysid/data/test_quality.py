"""Data-quality checks of raw streams (sysid.data.quality)."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.data import quality
from sysid.errors import LogFormatError

PERIOD = 1e9 / 120


def _times(n, jitter=0, rng=None):
    t = np.rint(np.arange(n) * PERIOD).astype(np.int64) + 10**18
    if jitter:
        t += rng.integers(-jitter, jitter + 1, n)
    return t


def test_whole_missing_frames_are_not_errors():
    p = np.zeros((5, 3))
    p[2] = np.nan
    q = np.tile([0, 0, 0, 1.0], (5, 1))
    q[2] = np.nan
    assert quality.missing_frames("f.mcap", p, q).tolist() == [False, False, True, False, False]


@pytest.mark.parametrize(
    "field,row,col,value,message",
    [
        ("p", 3, 1, np.nan, "f.mcap: pose position y is NaN at sample index 3 while the rest of the frame is finite"),
        ("p", 4, 2, np.inf, "f.mcap: pose position z is +Inf at sample index 4"),
        ("q", 1, 3, -np.inf, "f.mcap: pose quaternion w is -Inf at sample index 1"),
        ("q", 2, 0, np.nan, "f.mcap: pose quaternion x is NaN at sample index 2 while the rest"),
    ],
)
def test_nan_inf_inside_a_frame_is_an_error_naming_field_and_index(field, row, col, value, message):
    p = np.zeros((6, 3))
    q = np.tile([0, 0, 0, 1.0], (6, 1))
    (p if field == "p" else q)[row, col] = value
    with pytest.raises(LogFormatError) as exc:
        quality.missing_frames("f.mcap", p, q)
    assert str(exc.value).startswith(message)


def test_reference_nan_is_an_error():
    r = np.zeros((4, 3))
    r[2, 0] = np.nan
    with pytest.raises(LogFormatError, match=r"^f.csv: reference x is NaN at reference sample index 2$"):
        quality.check_reference_values("f.csv", r)


def test_duplicate_timestamp_is_an_error_by_default_and_dropped_on_request():
    t = _times(10)
    t[5] = t[4]
    with pytest.raises(LogFormatError) as exc:
        quality.check_pose_timestamps("f.bag", t)
    assert str(exc.value) == (
        f"f.bag: duplicate pose timestamp at sample index 5 ({t[5]} ns, same as sample 4); "
        "pass drop_duplicates=True to drop repeated frames"
    )
    keep, warnings = quality.check_pose_timestamps("f.bag", t, drop_duplicates=True)
    assert keep.tolist() == [True] * 5 + [False] + [True] * 4
    assert warnings == ["dropped 1 pose frame(s) with a duplicate timestamp (first at sample index 5)"]


def test_backwards_timestamp_is_always_an_error():
    t = _times(10)
    t[7] = t[5]
    for drop in (False, True):
        with pytest.raises(LogFormatError) as exc:
            quality.check_pose_timestamps("f.bag", t, drop_duplicates=drop)
        assert str(exc.value) == f"f.bag: pose timestamps go backwards at sample index 7 ({t[7]} ns after {t[6]} ns)"


def test_reference_duplicates_keep_the_last_message_and_backwards_fail():
    t = np.array([0, 10, 10, 20], dtype=np.int64)
    keep, n = quality.check_reference_timestamps("r", t)
    assert keep.tolist() == [True, False, True, True] and n == 1
    with pytest.raises(LogFormatError, match="reference timestamps go backwards at reference sample index 2"):
        quality.check_reference_timestamps("r", np.array([0, 10, 5]))


def test_nominal_period_averages_jitter_and_ignores_missing_frames(rng):
    t = _times(6000, jitter=300_000, rng=rng)
    keep = np.ones(t.size, bool)
    keep[rng.choice(t.size, 600, replace=False)] = False
    keep[[0, -1]] = True
    est = quality.nominal_period_ns(t[keep])
    assert abs(est - PERIOD) < 20  # ns; the median spacing alone is off by ~1000 ns
    assert abs(float(np.median(np.diff(t))) - PERIOD) > abs(est - PERIOD)


def test_rate_change_is_found():
    t1 = _times(1200)
    t2 = t1[-1] + np.rint(np.arange(1, 601) * 1e9 / 60).astype(np.int64)
    changes = quality.rate_changes(np.r_[t1, t2], PERIOD, window=120)
    assert len(changes) == 1
    assert abs(changes[0]["rate_hz"] - 60) < 0.1
    assert abs(changes[0]["start_ns"] - t1[-1]) <= 120 * PERIOD  # resolution: one window
    assert quality.rate_changes(t1, PERIOD) == []


def test_spike_is_flagged_and_real_motion_is_not(rng):
    n = 600
    t = _times(n)
    p = np.zeros((n, 3))
    p[:, 0] = 2.0 * np.sin(np.arange(n) / 120.0)  # up to 2 m/s: possible
    p += 1e-3 * rng.standard_normal(p.shape)
    p[300] += [0.0, 0.4, 0.0]  # a marker swap
    p[301] += [0.0, 0.4, 0.0]
    present = np.ones(n, bool)
    present[200] = False
    out, shifts = quality.find_outliers(t, p, present)
    assert np.flatnonzero(out).tolist() == [300, 301]
    assert shifts == []


def test_persistent_jump_is_a_level_shift_not_an_outlier():
    n = 300
    t = _times(n)
    p = np.zeros((n, 3))
    p[100:, 2] = -1.0
    out, shifts = quality.find_outliers(t, p, np.ones(n, bool), max_run=12)
    assert not out.any()
    assert len(shifts) == 1 and shifts[0]["t_ns"] == t[100] and shifts[0]["jump_m"] == pytest.approx(1.0)


def test_gaps_short_are_interpolated_long_are_not():
    t = _times(1000)
    keep = np.ones(1000, bool)
    keep[100:103] = False  # 3 missing frames: 33 ms
    keep[500:560] = False  # 0.5 s
    gaps = quality.find_gaps(t[keep], PERIOD, interpolate_max=0.05)
    assert [(g.n_missing, g.interpolated) for g in gaps] == [(3, True), (60, False)]
    assert gaps[0].start_ns == t[99] and gaps[0].end_ns == t[103]
    assert gaps[1].length_s == pytest.approx(61 / 120, abs=1e-9)
    d = gaps[1].to_dict(int(t[0]))
    assert d["start_s"] == pytest.approx(499 / 120, abs=1e-9) and d["interpolated"] is False


def test_positions_beyond_an_arena_are_not_metres():
    p = np.zeros((10, 3))
    p[4, 2] = -1200.0  # 1.2 m written in millimetres
    with pytest.raises(LogFormatError) as exc:
        quality.check_units("f.csv", "pose position", p)
    assert str(exc.value) == (
        "f.csv: pose position z reaches -1200 at sample index 4, beyond 50 m of the origin: "
        "not a drone arena, or not metres (convert a log in millimetres or centimetres to metres)"
    )
    p[4, 2] = -120.0
    with pytest.raises(LogFormatError, match="not a drone arena, or not metres"):
        quality.check_units("f.csv", "pose position", p)
    p[4, 2] = -12.0
    quality.check_units("f.csv", "pose position", p)  # a large hall, still metres


def test_a_bad_first_frame_is_the_outlier_not_a_shift():
    n = 100
    t = _times(n)
    p = np.zeros((n, 3))
    p[0] = [3.0, 0.0, 0.0]
    out, shifts = quality.find_outliers(t, p, np.ones(n, bool))
    assert np.flatnonzero(out).tolist() == [0] and shifts == []


# -- frozen frames ---------------------------------------------------------------------
RATE = 100.0


def _stream(rng, n, *, noise, resolution=0.0, motion=0.3, wander=0.0):
    """Positions (n, 3) [m] at 100 Hz: a smooth flight (``motion`` [m] amplitude) or a
    hover ``wander`` [m], white ``noise`` [m], rounded to ``resolution`` [m] (0: float64)."""
    s = np.arange(n) / RATE
    ph = rng.uniform(0, 2 * np.pi, (3, 3))
    f = rng.uniform(0.05, 0.4, (3, 3))
    path = np.stack([np.sin(2 * np.pi * f[a][:, None] * s + ph[a][:, None]).sum(0) for a in range(3)], 1)
    p = np.array([0.2, -0.4, -1.0]) + (motion + wander) * path / 3 + rng.normal(0.0, noise, (n, 3))
    return p if resolution == 0 else np.round(p / resolution) * resolution


def _freeze(p, runs):
    """Copy of ``p`` where frames k+1 .. k+L repeat frame k, for each (k, L); and the truth mask."""
    p = p.copy()
    mask = np.zeros(p.shape[0], dtype=bool)
    for k, length in runs:
        p[k + 1 : k + 1 + length] = p[k]
        mask[k + 1 : k + 1 + length] = True
    return p, mask


def _times100(n):
    return np.rint(np.arange(n) * 1e7).astype(np.int64) + 10**18


@pytest.mark.parametrize("resolution", [0.0, 1e-6, 1e-4])
def test_freezes_of_3_to_30_frames_are_found_exactly(rng, resolution):
    n = 6000
    p, truth = _freeze(_stream(rng, n, noise=1e-3, resolution=resolution), [(500, 3), (1500, 7), (2600, 12), (3800, 20), (5000, 30)])
    frozen, runs, long_runs = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool))
    np.testing.assert_array_equal(frozen, truth)
    assert [r.n_frames for r in runs] == [3, 7, 12, 20, 30] and not long_runs
    assert runs[0].start_ns == _times100(n)[501] and runs[-1].end_ns == _times100(n)[530 + 5000 - 500]
    assert runs[-1].length_s == pytest.approx(0.30, abs=1e-9)
    assert all(r.expected < 1e-3 for r in runs)


def test_neighbouring_freezes_do_not_hide_each_other(rng):
    n = 3000
    p, truth = _freeze(_stream(rng, n, noise=1e-3), [(1000, 19), (1080, 19), (1140, 4), (1200, 14)])
    frozen, runs, _ = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool))
    np.testing.assert_array_equal(frozen, truth)


@pytest.mark.parametrize("resolution", [0.0, 1e-6])
def test_no_false_positive_on_1mm_noise(rng, resolution):
    n = 20_000
    p = _stream(rng, n, noise=1e-3, resolution=resolution)
    frozen, runs, long_runs = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool))
    assert not frozen.any() and runs == [] and long_runs == []


@pytest.mark.parametrize(
    "noise, motion, wander",
    [
        (1e-5, 0.0, 0.0),  # at rest on the ground, noise far below the 0.1 mm resolution
        (3e-5, 0.0, 0.0),
        (1e-4, 0.0, 0.0),
        (3e-4, 0.0, 0.0),
        (5e-5, 0.0, 5e-3),  # hovering: a few mm of wander
        (1e-4, 0.0, 2e-2),
        (3e-4, 0.0, 5e-3),
        (1e-3, 0.0, 2e-2),
    ],
)
def test_no_false_positive_on_a_quantised_stream_at_rest_or_hovering(noise, motion, wander):
    n = 6000
    for seed in range(5):
        p = _stream(np.random.default_rng(seed), n, noise=noise, resolution=1e-4, motion=motion, wander=wander)
        repeats = np.all(p[1:] == p[:-1], axis=1).mean()
        frozen, runs, _ = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool))
        assert not frozen.any(), f"seed {seed}: {len(runs)} false run(s) where {repeats:.1%} of frames repeat"
        assert (p[1:] == p[:-1]).mean() > 0.02  # the trap is real: exact repeats are common there


def test_a_freeze_on_a_quantised_hover_is_found(rng):
    n = 4000
    p = _stream(rng, n, noise=3e-4, resolution=1e-4, motion=0.0, wander=2e-2)
    p, truth = _freeze(p, [(1000, 5), (2500, 15)])
    frozen, _, _ = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool))
    np.testing.assert_array_equal(frozen, truth)


def test_rest_before_take_off_is_judged_by_its_own_side(rng):
    n = 3000
    s = np.arange(n) / RATE
    climb = np.clip((s - 10) / 2, 0, 1)[:, None]
    p = np.array([0.3, -0.2, -0.05]) - climb * [0, 0, 1.0] + rng.normal(0.0, 2e-5, (n, 3)) * (0.2 + climb)
    p = np.round(p / 1e-4) * 1e-4
    frozen, runs, _ = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool))
    assert not frozen.any()


def test_long_constant_stretch_is_not_frozen_unless_allowed(rng):
    n = 3000
    p, truth = _freeze(_stream(rng, n, noise=1e-3), [(1000, 150)])  # 1.5 s
    frozen, runs, long_runs = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool))
    assert not frozen.any() and runs == [] and [r.n_frames for r in long_runs] == [150]
    frozen, runs, _ = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool), max_s=2.0)
    np.testing.assert_array_equal(frozen, truth)
    off, runs, long_runs = quality.find_frozen(_times100(n), p, np.ones(n, dtype=bool), max_s=0)
    assert not off.any() and runs == long_runs == []


def test_missing_frames_are_skipped_not_compared(rng):
    n = 2000
    p, truth = _freeze(_stream(rng, n, noise=1e-3), [(700, 6)])
    present = np.ones(n, dtype=bool)
    present[703] = False  # an occluded frame inside the freeze
    p[703] = np.nan
    present[1200:1205] = False  # a dropout alone is no freeze
    p[1200:1205] = np.nan
    frozen, runs, _ = quality.find_frozen(_times100(n), p, present)
    np.testing.assert_array_equal(frozen, truth & present)
    assert [r.n_frames for r in runs] == [5]
