"""Ingestion of RawLog streams into a Dataset (sysid.data.ingest), without any file format."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from helpers.ingest_flights import EPOCH_NS, make_rawlog, simulate, with_pose

from sysid.data import frames
from sysid.data.dataset import Dataset
from sysid.errors import InputError, LogFormatError, ParameterError
from sysid.data.ingest import ingest, ingest_raw, read_log
from sysid.data.logs.types import PoseStream, RawLog, ReferenceStream


@pytest.fixture(scope="module")
def truth():
    return simulate(jitter_ns=0)


@pytest.fixture(scope="module")
def truth_jitter():
    return simulate(jitter_ns=300_000, seed=3)


@pytest.fixture(scope="module")
def clean(truth):
    return ingest_raw(make_rawlog(truth))


def _zoh(t_ref, values, t):
    return values[np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, None)]


def _grid_ns(ds):
    return ds.metadata["t0_ns"] + np.rint(ds.t * 1e9).astype(np.int64)


def test_positions_recovered_to_noise_level_in_paper_frame(clean, truth):
    ds = clean
    assert ds.dt == pytest.approx(1 / 120, rel=1e-9)
    assert ds.t.size == truth["t_ns"].size
    err = ds.position - truth["position"]
    rmse = np.sqrt(np.mean(err**2, axis=0))
    print("position RMSE vs truth [mm]:", np.round(rmse * 1000, 3))
    assert np.all(rmse < 1.2e-3) and np.all(rmse > 0.8e-3)  # the 1 mm mocap noise, nothing more
    assert ds.valid.all() and not ds.interpolated.any() and not ds.outlier.any()
    np.testing.assert_allclose(ds.quaternion, np.tile([0, 0, 0, 1.0], (ds.t.size, 1)), atol=1e-12)
    assert ds.metadata["frame"]["source"] == "enu"
    assert ds.metadata["frame"]["matrix"] == frames.rotation("enu").tolist()


def test_reference_is_held_exactly_never_interpolated(truth_jitter):
    ds = ingest_raw(make_rawlog(truth_jitter))
    # grid sample k stands for mocap frame k: its reference is the one in force when the frame was taken
    n = ds.t.size  # the last frame may be stamped just before its grid time
    assert n >= truth_jitter["t_ns"].size - 1
    assert np.array_equal(ds.reference, truth_jitter["reference"][:n])
    # ... which is the published stream held by zero-order hold at the frame times
    frame_t = truth_jitter["t_ns"][:n]
    assert np.array_equal(ds.reference, _zoh(truth_jitter["ref_t_ns"], truth_jitter["ref_position"], frame_t))
    published = {tuple(r) for r in truth_jitter["ref_position"]}
    assert {tuple(r) for r in ds.reference} <= published
    # jittered frames: the grid is still uniform at the mocap rate
    assert 1 / ds.dt == pytest.approx(120.0, rel=1e-5)
    truth_on_grid = np.column_stack(
        [np.interp(_grid_ns(ds) - EPOCH_NS, truth_jitter["t_ns"] - EPOCH_NS, truth_jitter["position"][:, a]) for a in range(3)]
    )
    assert np.sqrt(np.mean((ds.position - truth_on_grid) ** 2)) < 1.2e-3


def test_segments_trim_ground_phase_and_know_their_axes(clean):
    ds = clean
    assert [s.name for s in ds.segments] == ["seg0"]
    seg = ds.segments[0]
    assert set(seg.axes) == {"x", "y", "z"}
    # take-off step at 1 s; segment starts 1 s after leaving 0.1 m, ends 1 s before going below it
    z = ds.position[:, 2]
    first_air = int(np.argmax(z < -0.1))
    last_air = int(np.flatnonzero(z < -0.1)[-1])
    assert seg.start == first_air + 120
    assert seg.stop == last_air + 1 - 120
    assert np.all(z[seg.start : seg.stop] < -0.1)
    steps = ds.metadata["segmentation"]["steps"]
    assert [(s["axis"], s["after"]) for s in steps] == [
        ("z", -1.2), ("x", 0.5), ("y", -0.4), ("x", 0.0), ("z", -0.8), ("z", 0.0)
    ]


def test_velocity_estimate_is_close_to_truth_and_smoother_beats_filter(truth):
    raw = make_rawlog(truth)
    s = ingest_raw(raw)
    f = ingest_raw(raw, velocity="filter")
    seg = s.segments[0]
    sl = slice(seg.start, seg.stop)
    v = truth["velocity"][sl]
    rs = np.sqrt(np.mean((s.velocity[sl] - v) ** 2))
    rf = np.sqrt(np.mean((f.velocity[sl] - v) ** 2))
    print(f"dataset velocity RMSE: smoother {rs * 1000:.1f} mm/s, filter {rf * 1000:.1f} mm/s")
    assert rs < 0.6 * rf and rf < 0.03
    assert s.metadata["velocity"]["method"] == "smoother" and f.metadata["velocity"]["method"] == "filter"
    assert s.metadata["velocity"]["R"] == 1e-6 and s.metadata["velocity"]["Q"] == 0.01


def test_short_gap_interpolated_long_gap_splits(truth):
    raw = make_rawlog(truth)
    keep = np.ones(truth["t_ns"].size, bool)
    keep[1200:1204] = False  # 4 frames (42 ms): interpolated
    keep[2400:2520] = False  # 1 s: never interpolated
    ds = ingest_raw(
        with_pose(raw, t_ns=raw.pose.t_ns[keep], position=raw.pose.position[keep], quaternion=raw.pose.quaternion[keep])
    )
    assert ds.t.size == truth["t_ns"].size  # the grid spans the gaps
    assert np.flatnonzero(ds.interpolated).tolist() == [1200, 1201, 1202, 1203]
    assert np.flatnonzero(~ds.valid).tolist() == list(range(2400, 2520))
    assert np.all(np.isnan(ds.position[~ds.valid])) and np.all(np.isnan(ds.velocity[~ds.valid]))
    assert np.all(np.isfinite(ds.velocity[ds.valid]))
    assert np.abs(ds.position[1200:1204] - truth["position"][1200:1204]).max() < 5e-3
    gaps = ds.metadata["gaps"]
    assert [(g["n_missing"], g["interpolated"]) for g in gaps] == [(4, True), (120, False)]
    assert gaps[1]["start_s"] == pytest.approx(2399 / 120) and gaps[1]["end_s"] == pytest.approx(2520 / 120)
    segs = ds.segments
    assert [s.name for s in segs] == ["seg0", "seg1"]
    assert segs[0].stop == 2400 and segs[1].start == 2520
    for s in segs:
        assert ds.valid[s.start : s.stop].all()


def test_missing_frames_as_nan_rows_equal_absent_frames(truth):
    raw = make_rawlog(truth)
    drop = np.zeros(truth["t_ns"].size, bool)
    drop[[500, 501, 1700]] = True
    drop[3000:3100] = True
    pos = raw.pose.position.copy()
    quat = raw.pose.quaternion.copy()
    pos[drop] = np.nan
    quat[drop] = np.nan
    a = ingest_raw(with_pose(raw, position=pos, quaternion=quat))
    b = ingest_raw(with_pose(raw, t_ns=raw.pose.t_ns[~drop], position=pos[~drop], quaternion=quat[~drop]))
    for name in ("position", "velocity"):  # float precision: the estimated period may differ in its last bits
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9)
    for name in ("reference", "valid", "interpolated"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.segments == b.segments
    assert a.metadata["n_missing_frames"] == 103 and b.metadata["n_missing_frames"] == 0


def test_spike_is_flagged_and_replaced(truth):
    raw = make_rawlog(truth)
    pos = raw.pose.position.copy()
    pos[2000] += [0.0, 0.0, 0.5]
    ds = ingest_raw(with_pose(raw, position=pos))
    assert np.flatnonzero(ds.outlier).tolist() == [2000]
    assert ds.interpolated[2000]
    assert np.abs(ds.position[2000] - truth["position"][2000]).max() < 5e-3
    assert ds.metadata["quality"]["outliers"]["count"] == 1


@pytest.mark.parametrize(
    "where,message",
    [
        ("pose", "synthetic.mcap: pose position x is NaN at sample index 7 while the rest of the frame is finite"),
        ("pose_inf", "synthetic.mcap: pose position z is +Inf at sample index 7"),
        ("ref", "synthetic.mcap: reference y is -Inf at reference sample index 3"),
    ],
)
def test_nan_inf_values_are_errors(truth, where, message):
    raw = make_rawlog(truth)
    if where == "ref":
        r = raw.reference.position.copy()
        r[3, 1] = -np.inf  # ENU y -> paper x; the check runs on the source values
        raw = replace(raw, reference=replace(raw.reference, position=r))
    else:
        p = raw.pose.position.copy()
        p[7, 0 if where == "pose" else 2] = np.nan if where == "pose" else np.inf
        raw = with_pose(raw, position=p)
    with pytest.raises(LogFormatError) as exc:
        ingest_raw(raw)
    assert str(exc.value).startswith(message)


def test_duplicate_timestamps_error_or_drop(truth):
    raw = make_rawlog(truth)
    t = raw.pose.t_ns.copy()
    t[100] = t[99]
    with pytest.raises(LogFormatError, match=r"^synthetic.mcap: duplicate pose timestamp at sample index 100 "):
        ingest_raw(with_pose(raw, t_ns=t))
    ds = ingest_raw(with_pose(raw, t_ns=t), drop_duplicates=True)
    assert ds.metadata["quality"]["duplicate_timestamps"] == 1
    assert ds.metadata["quality"]["duplicate_policy"] == "drop"
    assert any("duplicate timestamp" in w for w in ds.metadata["warnings"])
    t = raw.pose.t_ns.copy()
    t[200], t[201] = t[201], t[200]
    with pytest.raises(LogFormatError, match=r"^synthetic.mcap: pose timestamps go backwards at sample index 201 "):
        ingest_raw(with_pose(raw, t_ns=t), drop_duplicates=True)


def test_wrong_frame_is_reported_as_never_airborne(truth):
    raw = make_rawlog(truth, frame="enu")
    with pytest.raises(LogFormatError, match="never airborne .* after the 'ned' -> ned transform\\); check frame$"):
        ingest_raw(raw, frame="ned")


def test_frames_give_the_same_dataset(truth):
    a = ingest_raw(make_rawlog(truth, frame="enu"))
    for frame in ("nwu", "motive-yup", "ned"):
        b = ingest_raw(make_rawlog(truth, frame=frame))
        np.testing.assert_allclose(b.position, a.position, atol=1e-12)
        np.testing.assert_allclose(b.quaternion, a.quaternion, atol=1e-12)
        np.testing.assert_array_equal(b.reference, a.reference)
        assert b.segments == a.segments


def test_rate_option_and_too_short_flight(truth):
    raw = make_rawlog(truth)
    ds = ingest_raw(raw, rate=60.0)
    assert ds.dt == pytest.approx(1 / 60) and ds.metadata["rate_source"] == "the rate option"
    assert abs(ds.t.size - truth["t_ns"].size / 2) <= 1
    # off the mocap rate, the reference is held at the grid times themselves
    assert np.array_equal(ds.reference, _zoh(truth["ref_t_ns"], truth["ref_position"], _grid_ns(ds)))
    with pytest.raises(LogFormatError, match="no airborne stretch without a long gap lasts min_segment = 60 s"):
        ingest_raw(raw, min_segment=60.0)
    with pytest.raises(ParameterError, match="^rate: must be a positive rate"):
        ingest_raw(raw, rate=-1.0)
    with pytest.raises(ParameterError, match="^frame: unknown frame 'xyz'"):
        ingest_raw(raw, frame="xyz")
    with pytest.raises(ParameterError, match="^velocity: must be one of smoother, filter, got 'spline'$"):
        ingest_raw(raw, velocity="spline")


def test_metadata_is_complete_and_survives_save_load(clean, tmp_path):
    meta = clean.metadata
    for key in (
        "source", "sha256", "format", "topics", "types", "frame", "rate_hz", "time_source", "gaps",
        "segments", "quality", "warnings", "velocity", "sysid_version", "t0_ns",
    ):
        assert key in meta, key
    assert meta["topics"] == {"pose": "/mocap/pose", "reference": "/reference"}
    json.dumps(meta)  # plain JSON
    back = Dataset.load(clean.save(tmp_path / "ds"))
    np.testing.assert_array_equal(back.position, clean.position)
    np.testing.assert_array_equal(back.reference, clean.reference)
    assert back.segments == clean.segments and back.metadata == json.loads(json.dumps(meta))


def test_ingest_takes_a_list_of_paths():
    with pytest.raises(TypeError, match="list of paths"):
        ingest("flight.mcap")


def test_reader_option_of_another_format_is_refused(tmp_path):
    f = tmp_path / "f.csv"
    f.write_text("t,px\n")
    with pytest.raises(ParameterError, match=r"^rigid_body: does not apply to csv logs") as err:
        read_log(f, fmt="csv", rigid_body="drone")
    assert err.value.parameter == "rigid_body"
    with pytest.raises(InputError, match=r"^time_source: must be one of header, log"):
        read_log(f, time_source="wall")


def test_rate_change_is_reported_and_the_slow_part_interpolated(truth):
    raw = make_rawlog(truth)
    n = truth["t_ns"].size
    keep = np.ones(n, bool)
    keep[3001:4001:2] = False  # 120 Hz -> 60 Hz between frames 3000 and 4000
    ds = ingest_raw(
        with_pose(raw, t_ns=raw.pose.t_ns[keep], position=raw.pose.position[keep], quaternion=raw.pose.quaternion[keep])
    )
    assert 1 / ds.dt == pytest.approx(120.0, rel=1e-4)
    changes = ds.metadata["quality"]["rate_changes"]
    assert len(changes) == 1 and changes[0]["rate_hz"] == pytest.approx(60.0, rel=1e-3)
    assert 3000 / 120 - 1.0 <= changes[0]["start_s"] <= 3000 / 120 + 1.0
    assert any(w.startswith("mocap rate is 60.0 Hz from t = ") for w in ds.metadata["warnings"])
    assert np.array_equal(np.flatnonzero(ds.interpolated), np.arange(3001, 4001, 2))
    assert ds.valid.all()


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    drop=st.floats(0.0, 0.2),
    jitter=st.integers(0, 3_000_000),
    n_ref=st.integers(1, 30),
)
def test_grid_invariants_hold_for_any_log(seed, drop, jitter, n_ref):
    """Uniform grid; reference only ever a published value, held (never interpolated);
    interpolated samples only inside short gaps; segments only on valid samples."""
    rng = np.random.default_rng(seed)
    n = 600
    t = EPOCH_NS + np.rint(np.arange(n) * 1e9 / 120).astype(np.int64) + rng.integers(-jitter, jitter + 1, n)
    p = np.column_stack([np.cumsum(rng.normal(0, 1e-3, (n, 2)), axis=0), np.full(n, -1.0)])
    p[rng.random(n) < drop] = np.nan
    p[[0, -1]] = [0.0, 0.0, -1.0]
    q = np.where(np.isnan(p[:, :1]), np.nan, np.tile([0, 0, 0, 1.0], (n, 1)))
    ref_t = np.unique(rng.integers(t[0] - 10**8, t[-1], n_ref))
    ref_p = rng.uniform(-1, 1, (ref_t.size, 3))
    raw = RawLog("prop.mcap", "0" * 64, "mcap", PoseStream(t, p, q, "/p", "x"), ReferenceStream(ref_t, ref_p, "/r", "y"), "ned")
    ds = ingest_raw(raw, min_segment=0.1, settle_s=0.0, landing_margin_s=0.0)
    g = _grid_ns(ds)
    assert np.all(np.abs(np.diff(g) - ds.dt * 1e9) <= 1)
    assert {tuple(r) for r in ds.reference} <= {tuple(r) for r in ref_p}
    changes = np.flatnonzero(np.any(np.diff(ds.reference, axis=0) != 0, axis=1)).size
    assert changes <= n_ref - 1  # piecewise constant: at most one change per message
    assert not np.any(ds.interpolated & ~ds.valid)
    assert np.all(np.isfinite(ds.position[ds.valid])) and np.all(np.isnan(ds.position[~ds.valid]))
    for gap in ds.metadata["gaps"]:
        assert gap["interpolated"] == (gap["length_s"] <= 0.05 + 1e-12)
    for s in ds.segments:
        assert ds.valid[s.start : s.stop].all()


# -- real flights: position-only pose, frozen frames, reference velocity -------------------
def test_position_only_pose_gives_the_same_dataset_without_attitude(truth, clean):
    raw = make_rawlog(truth)
    ds = ingest_raw(with_pose(raw, quaternion=np.full_like(raw.pose.quaternion, np.nan)))
    assert ds.metadata["orientation"] is False and clean.metadata["orientation"] is True
    assert not ds.has_orientation and np.isnan(ds.quaternion).all()
    np.testing.assert_array_equal(ds.position, clean.position)
    np.testing.assert_array_equal(ds.velocity, clean.velocity)
    assert ds.segments == clean.segments
    # a mixed stream (attitude on some frames only) keeps every frame with a position
    q = raw.pose.quaternion.copy()
    q[::3] = np.nan
    mixed = ingest_raw(with_pose(raw, quaternion=q))
    np.testing.assert_array_equal(mixed.position, clean.position)
    assert mixed.metadata["orientation"] is True and mixed.metadata["n_missing_frames"] == 0


def test_frozen_frames_are_missing_frames_and_explain_the_jump(truth):
    raw = make_rawlog(truth)
    p = raw.pose.position.copy()
    p[171:241] = p[170]  # 70 frames (0.58 s, longer than gap_max) during the climb: split
    p[1021:1024] = p[1020]  # 3 frames during a step: interpolated
    raw = with_pose(raw, position=p)
    kept = ingest_raw(raw, freeze_max=0)
    assert any("jumps" in w for w in kept.metadata["warnings"])  # what a freeze looks like when taken as data
    assert kept.metadata["quality"]["frozen"] == dict(kept.metadata["quality"]["frozen"], runs=0, frames=0)
    ds = ingest_raw(raw)
    frozen = ds.metadata["quality"]["frozen"]
    assert (frozen["runs"], frozen["frames"], frozen["n_frames"]) == (2, 73, [70, 3])
    assert frozen["longest_s"] == pytest.approx(70 / 120)
    assert frozen["at_s"] == pytest.approx([171 / 120, 1021 / 120])
    assert not any("jumps" in w for w in ds.metadata["warnings"])
    assert any(w.startswith("2 frozen run(s) of the mocap (73 frame(s), longest 0.583 s)") for w in ds.metadata["warnings"])
    assert np.flatnonzero(ds.frozen).tolist() == list(range(171, 241)) + [1021, 1022, 1023]
    assert not ds.valid[171:241].any() and ds.interpolated[1021:1024].all() and ds.valid[1021:1024].all()
    assert np.abs(ds.position[1021:1024] - truth["position"][1021:1024]).max() < 5e-3
    assert not any(s.start < 241 and s.stop > 171 for s in ds.segments)


def _with_reference(raw, **fields):
    return replace(raw, reference=replace(raw.reference, **fields))


def test_reference_velocity_and_acceleration_held_on_the_grid_in_the_paper_frame(truth, tmp_path):
    raw = make_rawlog(truth, frame="enu")
    m = raw.reference.t_ns.size
    rng = np.random.default_rng(5)
    v_ned, a_ned = rng.normal(size=(m, 3)), rng.normal(size=(m, 3))
    ds = ingest_raw(_with_reference(raw, velocity=frames.position_from_paper("enu", v_ned),
                                    acceleration=frames.position_from_paper("enu", a_ned)))  # fmt: skip
    assert ds.metadata["reference_channels"] == ["position", "velocity", "acceleration"]
    k = np.clip(np.searchsorted(truth["ref_t_ns"], _grid_ns(ds), side="right") - 1, 0, None)
    np.testing.assert_allclose(ds.reference_velocity, v_ned[k], atol=1e-15)
    np.testing.assert_allclose(ds.reference_acceleration, a_ned[k], atol=1e-15)
    back = Dataset.load(ds.save(tmp_path / "ds"))
    np.testing.assert_array_equal(back.reference_velocity, ds.reference_velocity)
    np.testing.assert_array_equal(back.frozen, ds.frozen)
    assert back.inputs(("position", "velocity")).shape == (ds.t.size, 6)
    plain = ingest_raw(raw)
    assert plain.reference_velocity is None and plain.metadata["reference_channels"] == ["position"]


def test_reference_in_a_frame_of_its_own(truth):
    raw = make_rawlog(truth, frame="enu")
    ned = ingest_raw(raw)
    px4 = _with_reference(raw, position=truth["ref_position"].copy(), velocity=np.tile([1.0, 2.0, 3.0], (raw.reference.t_ns.size, 1)),
                          frame="ned")  # fmt: skip
    ds = ingest_raw(px4)
    np.testing.assert_allclose(ds.reference, ned.reference, atol=1e-15)
    np.testing.assert_array_equal(ds.reference_velocity[0], [1.0, 2.0, 3.0])


def test_non_finite_reference_velocity_is_an_error(truth):
    raw = make_rawlog(truth)
    v = np.zeros((raw.reference.t_ns.size, 3))
    v[4, 1] = np.nan
    with pytest.raises(LogFormatError, match=r"^synthetic.mcap: reference velocity y is NaN at reference sample index 4$"):
        ingest_raw(_with_reference(raw, velocity=v))
    with pytest.raises(ParameterError, match=r"^freeze_max: must be a duration >= 0 in seconds, got -1.0$"):
        ingest_raw(raw, freeze_max=-1.0)


def test_rates_are_written_for_people_and_the_grid_kept_exact(truth):
    """1 / 0.010000000000000004 is 99.99999999999996 Hz: dataset.json says 100.0 (and the mocap's own
    estimated rate to 6 digits), while the grid period dt stays the one asked for (issue 29)."""
    from sysid.data.dataset import shown_rate

    rate = 1.0 / 0.010000000000000004
    assert rate == 99.99999999999996 and shown_rate(rate) == 100.0 and shown_rate(119.88) == 119.88
    ds = ingest_raw(make_rawlog(truth), rate=rate)
    assert ds.metadata["rate_hz"] == 100.0 and ds.metadata["rate_source"] == "the rate option"
    assert ds.dt == 1.0 / rate
    mocap = ds.metadata["mocap_rate_hz"]
    assert mocap == float(f"{mocap:.6g}") and mocap == pytest.approx(120.0, rel=1e-4)
