"""Round trip: simulated flight -> every log format the simulator writes -> ingest -> the same dataset.

The flight is the simulator's identification program (shortened) with occlusion
dropouts and timestamp jitter; the truth is the simulator's own record.
"""

from __future__ import annotations

import numpy as np
import pytest

from sysid.data.ingest import ingest
from sysid.data.logs import registry, rosmsg
from helpers.log_formats import short_step_flight
from sysid.data import writers

NAMES = {
    "mcap": "flight.mcap",
    "mcap-json": "flight_json.mcap",
    "bag1": "flight.bag",
    "bag2": "flight_bag2",
    "motive-csv": "flight_motive.csv",
    "csv": "flight.csv",
}
ROUNDED = {"tum": "flight.txt", "qualisys-tsv": "flight_6D.tsv", "vicon-csv": "flight_nexus.csv",
           "c3d": "flight.c3d"}
"""Formats whose times are not the flight's to the ns: TUM's 4 decimals, QTM's 5, Vicon's and C3D's frame numbers
(nominal rate)."""
ONBOARD = {"dataflash": "flight.bin", "cf-usd": "log00"}
"""Flight controllers' logs (times in us since boot, float32 values), compared as :data:`ROUNDED`, in their frame."""
NOISE = 1e-3  # simulator default position noise [m]
MOTIVE_PRECISION = 0.5e-6  # Motive export: 6 decimals in metres
VARIANTS = (  # (name, format, file, writer options, ingest options): other message types and storages
    ("mcap-rigidbodies", "mcap", "rb.mcap", {"pose_type": rosmsg.RIGID_BODIES}, {"rigid_body": "drone"}),
    ("mcap-odometry", "mcap", "odom.mcap", {"pose_type": rosmsg.ODOMETRY, "ref_type": rosmsg.POSE_STAMPED}, {}),
    ("bag1-transform", "bag1", "tf.bag", {"pose_type": "TransformStamped"}, {}),
    ("bag2-mcap", "bag2", "bag2_mcap", {"storage": "mcap"}, {}),
    ("bag2-no-typedefs", "bag2", "bag2_humble", {"type_definitions": False}, {}),
    # /tf with several child frames (drone, wand, drone/camera) and a /tf_static
    ("mcap-tf", "mcap", "tf.mcap", {"pose_type": rosmsg.TF_MESSAGE}, {"child_frame": "drone"}),
    ("mcap-json-tf", "mcap-json", "tf_json.mcap", {"pose_type": rosmsg.TF_MESSAGE}, {"child_frame": "drone"}),
    ("bag1-tf", "bag1", "tfmessage.bag", {"pose_type": "TFMessage"}, {"child_frame": "drone"}),
    ("bag2-tf", "bag2", "bag2_tf", {"pose_type": "TFMessage", "storage": "mcap"}, {"child_frame": "drone"}),
    # other pose-carrying types, and a type read through --pose-field
    ("mcap-named", "mcap", "named.mcap", {"pose_type": rosmsg.NAMED_POSE_ARRAY}, {"rigid_body": "drone"}),
    ("bag2-named-field", "bag2", "bag2_named", {"pose_type": "NamedPoseArray"},
     {"pose_topic": "/mocap/drone/pose", "pose_field": "poses[name=drone].pose"}),
    ("bag2-posecov", "bag2", "bag2_posecov", {"pose_type": "PoseWithCovarianceStamped"}, {}),
    ("bag1-posearray", "bag1", "posearray.bag", {"pose_type": "PoseArray"}, {}),
    ("mcap-json-posearray", "mcap-json", "posearray_json.mcap", {"pose_type": rosmsg.POSE_ARRAY}, {}),
)


@pytest.fixture(scope="module")
def flight():
    return short_step_flight()  # simulated once per process, shared with the log-format tests


@pytest.fixture(scope="module")
def written(flight, tmp_path_factory):
    """The flight written in every format and variant, each ingested as soon as written (formats whose logs
    share a stem share their side reference file's name): ({name: path}, {name: Dataset})."""
    d = tmp_path_factory.mktemp("roundtrip")
    paths, out = {}, {}

    def one(name, fmt, path, write_options=None, read_options=None):
        writers.write(fmt, flight, d / path, **(write_options or {}))
        paths[name] = d / path
        out[name] = ingest([d / path], **(read_options or {}))[0]

    for fmt, name in {**NAMES, **ROUNDED, **ONBOARD}.items():
        one(fmt, fmt, name)
    one("ulog", "ulog", "flight.ulg")  # float32, us: compared in tests/sysid/data/logs/test_ulog.py
    one("motive-mm", "motive-csv", "flight_mm.csv", {"units": "Millimeters"})
    for name, fmt, path, write_options, read_options in VARIANTS:
        one(name, fmt, path, write_options, read_options)
    return paths, out


@pytest.fixture(scope="module")
def logs(written):
    """{name: path} of every log written: the tests that ingest the MCAP again with other options read it."""
    return written[0]


@pytest.fixture(scope="module")
def datasets(written):
    return written[1]


def _grid_ns(ds):
    return ds.metadata["t0_ns"] + np.rint(ds.t * 1e9).astype(np.int64)


def test_every_format_is_written_and_detected(datasets):
    assert set(registry.FORMATS) <= set(datasets)
    for fmt in registry.FORMATS:
        assert datasets[fmt].metadata["format"] == fmt


@pytest.mark.parametrize("fmt", list(NAMES))
def test_positions_recovered_to_noise_level_and_reference_exactly(datasets, flight, fmt):
    ds = datasets[fmt]
    assert 1 / ds.dt == pytest.approx(flight.meta["mocap"]["rate_hz"], rel=1e-5)
    n = ds.t.size
    assert n >= flight.n_samples - 1
    # grid sample k stands for frame k; compare with the truth at the grid time
    t_rel = (ds.t * 1e9).astype(float)
    f_rel = (flight.t_ns - flight.t_ns[0]).astype(float)
    if fmt != "csv":  # plain CSV stores time since the first frame; the others keep the epoch
        assert ds.metadata["t0_ns"] == flight.t_ns[0]
    truth = np.column_stack([np.interp(t_rel, f_rel, flight.truth_position[:, a]) for a in range(3)])
    ok = ds.valid & ~ds.interpolated
    rmse = np.sqrt(np.mean((ds.position[ok] - truth[ok]) ** 2, axis=0))
    print(f"{fmt}: position RMSE vs truth [mm] {np.round(rmse * 1000, 3)}")
    assert np.all(rmse > 0.85 * NOISE) and np.all(rmse < 1.15 * NOISE)
    # the reference in force at each frame, exactly
    assert np.array_equal(ds.reference, flight.truth_reference[:n])
    # occluded frames: interpolated or invalid, never passed off as measurements
    occluded = ~np.all(np.isfinite(flight.position[:n]), axis=1)
    assert occluded.sum() > 10
    assert np.all(ds.interpolated[occluded] | ~ds.valid[occluded])


@pytest.mark.parametrize("fmt", list(ROUNDED) + list(ONBOARD))
def test_formats_with_rounded_times_recover_the_flight_to_noise_level(datasets, flight, fmt):
    ds, a = datasets[fmt], datasets["mcap"]
    n = min(ds.t.size, a.t.size)  # the grids' last sample may differ: their rates are estimated from other times
    assert ds.metadata["frame"]["source"] == registry.DEFAULT_FRAME[fmt] and abs(ds.t.size - a.t.size) <= 1
    assert 1 / ds.dt == pytest.approx(flight.meta["mocap"]["rate_hz"], rel=1e-3)
    ok = (ds.valid & ~ds.interpolated)[:n]
    truth = flight.truth_position[:n]  # grid sample k stands for frame k
    rmse = np.sqrt(np.mean((ds.position[:n][ok] - truth[ok]) ** 2, axis=0))
    assert np.all(rmse > 0.85 * NOISE) and np.all(rmse < 1.15 * NOISE)
    # the uSD deck samples the setpoint at 100 Hz (steps up to 10 ms late); C3D frames are at the nominal rate
    late = 0.005 if fmt in ("cf-usd", "c3d") else 0.001
    assert np.mean(np.any(ds.reference[:n] != a.reference[:n], axis=1)) < late  # a step may fall a frame later
    occluded = ~np.all(np.isfinite(flight.position[:n]), axis=1)
    assert np.all(ds.interpolated[:n][occluded] | ~ds.valid[:n][occluded])


@pytest.mark.parametrize("fmt", [f for f in NAMES if f != "mcap"] + ["motive-mm"] + [v[0] for v in VARIANTS])
def test_same_flight_through_every_format_gives_the_same_dataset(datasets, fmt):
    a, b = datasets["mcap"], datasets[fmt]
    motive = fmt.startswith("motive")
    tol_p = 2 * MOTIVE_PRECISION if motive else 1e-12
    tol_v = 2e-5 if motive else 1e-9
    assert b.t.size == a.t.size and b.dt == pytest.approx(a.dt, rel=1e-9)
    np.testing.assert_allclose(b.t, a.t, rtol=0, atol=1e-6 if motive else 1e-9)
    np.testing.assert_allclose(b.position, a.position, rtol=0, atol=tol_p)
    np.testing.assert_allclose(b.velocity, a.velocity, rtol=0, atol=tol_v)
    np.testing.assert_allclose(b.quaternion, a.quaternion, rtol=0, atol=1e-5 if motive else 1e-12)
    np.testing.assert_array_equal(b.reference, a.reference)
    np.testing.assert_array_equal(b.valid, a.valid)
    np.testing.assert_array_equal(b.interpolated, a.interpolated)
    assert b.segments == a.segments
    assert [g["n_missing"] for g in b.metadata["gaps"]] == [g["n_missing"] for g in a.metadata["gaps"]]


@pytest.mark.parametrize("gap_max", [None, 0.05])
def test_segments_trim_take_off_and_landing_and_never_cross_a_long_gap(datasets, logs, flight, gap_max):
    if gap_max is None:  # the default: occlusions of a few frames are bridged inside their segment
        ds = datasets["mcap"]
        assert ds.metadata["gaps"] and all(g["interpolated"] for g in ds.metadata["gaps"])
        assert any(ds.interpolated[s.start : s.stop].any() for s in ds.segments)
    else:  # a gap_max below the occlusions' length: they split the flight
        ds = ingest([logs["mcap"]], gap_max=gap_max)[0]
        assert [g for g in ds.metadata["gaps"] if not g["interpolated"]], "the flight should have a long occlusion"
    assert len(ds.segments) >= 1
    assert [s.name for s in ds.segments] == [f"seg{i}" for i in range(len(ds.segments))]
    assert set().union(*(s.axes for s in ds.segments)) == {"x", "y", "z"}
    z = flight.truth_position[:, 2]
    takeoff = int(np.argmax(z < -0.1))
    landing = int(np.flatnonzero(z < -0.1)[-1])
    for s in ds.segments:
        assert ds.valid[s.start : s.stop].all()
        assert np.all(z[s.start : s.stop] < -0.1)
        assert s.start >= takeoff + int(0.9 / ds.dt) and s.stop <= landing - int(0.9 / ds.dt)
        assert len(s) * ds.dt >= 3.0


def test_velocity_against_simulator_truth_smoother_beats_filter(datasets, logs, flight):
    smooth = datasets["mcap"]
    filt = ingest([logs["mcap"]], velocity="filter")[0]
    n = smooth.t.size
    truth = flight.truth_velocity[:n]  # grid sample k ~ frame k (jitter 0.2 ms: ~0.2 mm/s at 1 m/s^2)
    sel = np.zeros(n, bool)
    for s in smooth.segments:
        sel[s.start : s.stop] = True
    rs = float(np.sqrt(np.mean((smooth.velocity[sel] - truth[sel]) ** 2)))
    rf = float(np.sqrt(np.mean((filt.velocity[sel] - truth[sel]) ** 2)))
    peak = float(np.abs(truth[sel]).max())
    print(f"simulator truth: velocity RMSE smoother {rs * 1000:.1f} mm/s, filter {rf * 1000:.1f} mm/s "
          f"(peak speed {peak:.2f} m/s, R = 1e-6, Q = 0.01)")
    assert rs < rf
    assert rs < 0.01 and rf < 0.03


def test_variants_really_use_other_message_types_and_storages(datasets):
    assert datasets["mcap-rigidbodies"].metadata["types"]["pose"] == rosmsg.RIGID_BODIES
    assert datasets["mcap-rigidbodies"].metadata["reader_options"] == {"rigid_body": "drone"}
    assert datasets["mcap-odometry"].metadata["types"] == {"pose": rosmsg.ODOMETRY, "reference": rosmsg.POSE_STAMPED}
    assert datasets["bag1-transform"].metadata["types"]["pose"].endswith("TransformStamped")
    assert datasets["bag2-mcap"].metadata["format"] == datasets["bag2-no-typedefs"].metadata["format"] == "bag2"
    assert datasets["bag2-mcap"].metadata["sha256"] != datasets["bag2"].metadata["sha256"]
    for name in ("mcap-tf", "mcap-json-tf", "bag1-tf", "bag2-tf"):
        meta = datasets[name].metadata
        assert rosmsg.normalize_type(meta["types"]["pose"]) == rosmsg.TF_MESSAGE
        assert meta["pose_frames"] == {"parent": "world", "child": "drone"}
        assert meta["topics"]["pose"] == "/tf"
    assert datasets["bag2-named-field"].metadata["pose_field"] == "poses[name=drone].pose"
    assert datasets["mcap-named"].metadata["pose_field"] == "poses[name=drone].pose"
    assert rosmsg.normalize_type(datasets["bag1-posearray"].metadata["types"]["pose"]) == rosmsg.POSE_ARRAY
    assert "pose_frames" not in datasets["mcap"].metadata and "pose_field" not in datasets["mcap"].metadata


def test_log_time_gives_the_same_dataset_shifted_by_the_transport_delay(datasets, logs):
    from sysid.data.writers.mcap import TRANSPORT_DELAY_NS

    a = datasets["mcap"]
    b = ingest([logs["mcap"]], time_source="log")[0]
    assert b.metadata["time_source"] == "log" and a.metadata["time_source"] == "header"
    assert b.metadata["t0_ns"] - a.metadata["t0_ns"] == TRANSPORT_DELAY_NS
    np.testing.assert_allclose(b.position, a.position, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(b.reference, a.reference)


# -- a real setup: position-only mocap that freezes, trajectory setpoints with feed-forward ---
FREEZES = ((900, 3), (1500, 9), (2100, 25))  # (frame, frames): interpolated, interpolated, split at 120 Hz


@pytest.fixture(scope="module")
def real_setup(flight, tmp_path_factory):
    import dataclasses

    pos = flight.position.copy()
    for k, length in FREEZES:
        assert np.isfinite(pos[k : k + length + 2]).all()
        pos[k + 1 : k + 1 + length] = pos[k]
    m = flight.ref_t_ns.size
    rng = np.random.default_rng(3)
    f = dataclasses.replace(flight, position=pos, quaternion=np.full_like(flight.quaternion, np.nan),
                            ref_velocity=rng.normal(0, 0.3, (m, 3)), ref_acceleration=rng.normal(0, 1.0, (m, 3)))  # fmt: skip
    d = tmp_path_factory.mktemp("real")
    out = {}
    for fmt, name in NAMES.items():
        writers.write(fmt, f, d / name)
        out[fmt] = ingest([d / name])[0]
    return f, out


@pytest.mark.parametrize("fmt", list(NAMES))
def test_real_setup_through_every_format(real_setup, fmt):
    f, datasets = real_setup
    ds, ref = datasets[fmt], datasets["mcap"]
    assert ds.metadata["orientation"] is False and np.isnan(ds.quaternion).all()
    frozen = ds.metadata["quality"]["frozen"]
    assert (frozen["runs"], frozen["n_frames"]) == (len(FREEZES), [n for _, n in FREEZES])
    want = np.zeros(ds.t.size, dtype=bool)
    for k, length in FREEZES:
        want[k + 1 : k + 1 + length] = True
    np.testing.assert_array_equal(ds.frozen, want)
    assert not (ds.valid & ~ds.interpolated & ds.frozen).any()  # never a measurement
    assert not any("jumps" in w for w in ds.metadata["warnings"])
    # the reference channels are held like the position reference, in the paper frame
    k = np.searchsorted(f.ref_t_ns, f.t_ns[: ds.t.size], side="right") - 1
    tol = 2 * MOTIVE_PRECISION if fmt == "motive-csv" else 1e-12
    assert ds.metadata["reference_channels"] == ["position", "velocity", "acceleration"]
    ok = (k >= 0) & np.all(np.isfinite(f.position[: ds.t.size]), axis=1)  # an occluded frame's sample holds at the grid time
    np.testing.assert_allclose(ds.reference_velocity[ok], f.ref_velocity[k[ok]], rtol=0, atol=tol)
    np.testing.assert_allclose(ds.reference_acceleration[ok], f.ref_acceleration[k[ok]], rtol=0, atol=tol)
    np.testing.assert_array_equal(ds.valid, ref.valid)
    assert ds.segments == ref.segments
