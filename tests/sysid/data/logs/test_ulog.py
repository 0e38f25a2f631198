"""PX4 ULog: our writer read back by pyulog, the reader, ingest to segments, real logs, bad input.

The real ULogs come from ``../shared/real-logs/`` (see its SOURCES.md): PX4's
own pyulog sample log and the fixture of foxglove's ulog2mcap example.  Neither
holds a commanded position reference, so both must list and then fail ingest
with one line that says so.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from helpers.mcap_flight import make_flight
from pyulog import ULog

from sysid.cli import main
from sysid.data.dataset import Dataset
from sysid.errors import InputError, LogFormatError, ParameterError
from sysid.data.ingest import ingest
from sysid.data.logs import registry, ulog
from helpers.log_formats import short_step_flight
from sysid.data import writers
from sysid.data.writers import ulog as ulog_writer

REAL = Path(__file__).resolve().parents[4] / ".." / "shared" / "real-logs"
PYULOG_SAMPLE = REAL / "pyulog_sample_log_small.ulg"
FOXGLOVE = REAL / "foxglove_test_ulog.ulg"
F32 = np.finfo(np.float32).eps


@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=3)


@pytest.fixture(scope="module")
def step_flight():
    """A short identification flight of the simulator: take-off, one step per axis, landing."""
    return short_step_flight()


def _ok(flight):
    return np.all(np.isfinite(flight.position), axis=1)


def _with_feed_forward(flight):
    """``flight`` with a velocity and acceleration feed-forward on every setpoint but the first."""
    m = flight.ref_t_ns.size
    v = np.round(np.column_stack([0.1 * np.arange(m), -0.2 * np.ones(m), 0.05 * np.arange(m)]), 3)  # decimals
    a = np.column_stack([np.zeros(m), 0.3 * np.ones(m), -0.1 * np.ones(m)])
    v[0] = np.nan
    return dataclasses.replace(flight, ref_velocity=v, ref_acceleration=a)


def _one_line_exit_2(argv, capsys, out_dir=None):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    if out_dir is not None:
        assert not Path(out_dir).exists()
    return lines[0]


# ------------------------------------------------------------------ writer, through pyulog
def test_pyulog_reads_what_we_write(tmp_path, flight):
    path = tmp_path / "flight.ulg"
    writers.write("ulog", flight, path)
    assert path.read_bytes()[:7] == b"ULog\x01\x12\x35"
    log = ULog(str(path))
    assert not log.file_corruption
    assert {(d.name, d.multi_id) for d in log.data_list} == {
        ("vehicle_local_position", 0), ("trajectory_setpoint", 0), ("vehicle_attitude", 0)}
    assert log.msg_info_dict["sys_name"] == "PX4" and log.msg_info_dict["sysid_frame"] == "ned"
    assert json.loads(log.msg_info_dict["sysid_flight"]) == json.loads(json.dumps(flight.meta))
    assert log.initial_parameters["SDLOG_PROFILE"] == 1
    ok = _ok(flight)
    lp = log.get_dataset("vehicle_local_position").data
    origin = min(int(flight.t_ns.min()), int(flight.ref_t_ns.min()))
    expected_us = (flight.t_ns[ok] - origin + 500) // 1000 + ulog_writer.BOOT_US
    np.testing.assert_array_equal(lp["timestamp_sample"].astype(np.int64), expected_us)
    assert np.all(lp["timestamp"].astype(np.int64) - expected_us >= ulog_writer.PUBLISH_DELAY_US)
    for axis, name in enumerate("xyz"):
        np.testing.assert_array_equal(lp[name], flight.position[ok, axis].astype(np.float32))
    att = log.get_dataset("vehicle_attitude").data
    wxyz = np.column_stack([att[f"q[{i}]"] for i in range(4)])
    np.testing.assert_array_equal(wxyz, flight.quaternion[ok][:, [3, 0, 1, 2]].astype(np.float32))
    sp = log.get_dataset("trajectory_setpoint").data
    np.testing.assert_array_equal(np.column_stack([sp[f"position[{i}]"] for i in range(3)]),
                                  flight.ref_position.astype(np.float32))
    assert np.all(np.isnan([sp[f"velocity[{i}]"] for i in range(3)]))  # a step program has no feed-forward
    assert log.start_timestamp == min(int(lp["timestamp"][0]), int(sp["timestamp"][0]))


def test_writer_is_deterministic_and_follows_the_flight(tmp_path, flight):
    a, b, c = tmp_path / "a.ulg", tmp_path / "b.ulg", tmp_path / "c.ulg"
    writers.write("ulog", flight, a)
    writers.write("ulog", flight, b)
    writers.write("ulog", make_flight(seed=4), c)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()


@pytest.mark.parametrize("layout", list(ulog_writer.LAYOUTS))
@pytest.mark.parametrize("ref_topic", ulog.REFERENCE_TOPICS)
def test_feed_forward_round_trip_in_both_px4_layouts(tmp_path, flight, layout, ref_topic):
    ff = _with_feed_forward(flight)
    path = tmp_path / "ff.ulg"
    writers.write("ulog", ff, path, layout=layout, ref_topic=ref_topic)
    fields = ULog(str(path)).get_dataset(ref_topic).data
    assert ("position[0]" in fields) == (layout == "v1.14" and ref_topic == "trajectory_setpoint")
    log = ulog.read(path)
    assert log.reference.source == ref_topic and log.reference.type_name == ref_topic
    np.testing.assert_array_equal(log.reference.position, ff.ref_position)
    expected_v = np.where(np.isnan(ff.ref_velocity), 0.0, ff.ref_velocity)  # no feed-forward = zero
    np.testing.assert_allclose(log.reference.velocity, expected_v, rtol=0, atol=0)
    np.testing.assert_array_equal(log.reference.acceleration, ff.ref_acceleration)
    assert any("carry no velocity: held as zero feed-forward" in w for w in log.warnings)
    picked = {c.name: c for c in ulog.list_channels(path)}[ref_topic]
    assert picked.role == "reference" and picked.carries == ("position", "velocity", "acceleration")


# ------------------------------------------------------------------ reader
def test_reader_gives_exact_ns_times_and_ned_pose(tmp_path, flight):
    path = tmp_path / "flight.ulg"
    writers.write("ulog", flight, path, pose_topics=("vehicle_local_position", "vehicle_mocap_odometry"))
    ok = _ok(flight)
    expected_ns = ulog_writer.to_ulog_us(flight.t_ns[ok], ulog_writer.origin_ns(flight)).astype(np.int64) * 1000
    log = ulog.read(path)
    assert log.format == "ulog" and log.frame == "ned" and log.time_source == "header" and log.warnings == ()
    assert log.pose.source == "vehicle_mocap_odometry"  # the external mocap is preferred over the EKF estimate
    assert log.pose.t_ns.dtype == np.int64
    np.testing.assert_array_equal(log.pose.t_ns, expected_ns)
    np.testing.assert_allclose(log.pose.position, flight.position[ok], rtol=0, atol=4 * F32)
    np.testing.assert_allclose(log.pose.quaternion, flight.quaternion[ok], rtol=0, atol=2 * F32)
    np.testing.assert_array_equal(log.reference.t_ns, ulog_writer.to_ulog_us(flight.ref_t_ns, ulog_writer.origin_ns(flight)).astype(np.int64) * 1000)
    np.testing.assert_array_equal(log.reference.position, flight.ref_position)  # commanded decimals, exactly
    assert log.reference.velocity is None and log.reference.acceleration is None

    ekf = ulog.read(path, pose_topic="vehicle_local_position")
    assert np.all(np.isnan(ekf.pose.quaternion))  # vehicle_local_position carries no attitude
    np.testing.assert_array_equal(ekf.pose.position, log.pose.position)

    by_log_time = ulog.read(path, time_source="log")
    assert by_log_time.time_source == "log"
    np.testing.assert_array_equal(by_log_time.pose.t_ns,
                                  np.maximum.accumulate(expected_ns + ulog_writer.PUBLISH_DELAY_US * 1000))


def test_multi_instance_topics_are_named_and_never_guessed(tmp_path, flight, capsys):
    path = tmp_path / "two.ulg"
    writers.write("ulog", flight, path, pose_topics=("vehicle_local_position", "vehicle_visual_odometry",
                                          "vehicle_visual_odometry:1"))
    names = {c.name: c for c in ulog.list_channels(path)}
    assert {"vehicle_visual_odometry", "vehicle_visual_odometry:1"} <= set(names)
    assert names["vehicle_visual_odometry:1"].type_name == "vehicle_visual_odometry"
    assert names["vehicle_visual_odometry"].role == "" and names["vehicle_visual_odometry:1"].role == ""
    with pytest.raises(LogFormatError, match="ambiguous pose topic.*; pass pose_topic$"):
        ulog.read(path)
    line = _one_line_exit_2(["ingest", path, "--out", tmp_path / "ds"], capsys, tmp_path / "ds")
    assert str(path) in line and "vehicle_visual_odometry:1" in line
    one = ulog.read(path, pose_topic="vehicle_visual_odometry:1")
    assert one.pose.source == "vehicle_visual_odometry:1"
    zero = ulog.read(path, pose_topic="vehicle_visual_odometry:0")
    assert zero.pose.source == "vehicle_visual_odometry"
    np.testing.assert_array_equal(one.pose.position, zero.pose.position)


def test_setpoints_without_a_position_are_not_a_position_reference(tmp_path, flight):
    m = flight.ref_t_ns.size
    assert m == 4
    ref = flight.ref_position.copy()
    ref[2] = np.nan  # from 2.5 s to 4 s the drone was flown in velocity control
    vel = np.full((m, 3), np.nan)
    vel[2] = (0.2, 0.0, 0.0)
    mixed = dataclasses.replace(flight, ref_position=ref, ref_velocity=vel)
    path = tmp_path / "mixed.ulg"
    writers.write("ulog", mixed, path)
    log = ulog.read(path)
    np.testing.assert_array_equal(log.reference.position, flight.ref_position[[0, 1, 3]])
    assert log.reference.velocity is None  # no position setpoint carries a velocity
    t_ns = ulog_writer.to_ulog_us(flight.t_ns[_ok(flight)], ulog_writer.origin_ns(flight)).astype(np.int64) * 1000
    r_ns = ulog_writer.to_ulog_us(flight.ref_t_ns, ulog_writer.origin_ns(flight)).astype(np.int64) * 1000
    uncontrolled = (t_ns >= r_ns[2]) & (t_ns < r_ns[3])
    assert uncontrolled.sum() > 100
    assert np.all(np.isnan(log.pose.position[uncontrolled]))
    assert np.all(np.isfinite(log.pose.position[~uncontrolled]))
    assert any("commands no position: treated as missing frames" in w for w in log.warnings)
    assert any("1 of 4 message(s)" in w and "not position references" in w for w in log.warnings)

    velocity_only = dataclasses.replace(flight, ref_position=np.full((m, 3), np.nan), ref_velocity=vel)
    writers.write("ulog", velocity_only, path)
    with pytest.raises(LogFormatError, match="no usable position reference.*none with a finite position") as err:
        ulog.read(path)
    assert "\n" not in str(err.value)


def test_ref_field_reads_a_position_inside_another_topic(tmp_path, flight):
    path = tmp_path / "odo_ref.ulg"
    writers.write("ulog", flight, path, pose_topics=("vehicle_local_position", "vehicle_mocap_odometry"))
    log = ulog.read(path, pose_topic="vehicle_local_position", ref_topic="vehicle_mocap_odometry", ref_field="position")
    np.testing.assert_allclose(log.reference.position, flight.position[_ok(flight)], rtol=0, atol=4 * F32)
    assert log.reference.source == "vehicle_mocap_odometry (position)"
    same = ulog.read(path, pose_topic="vehicle_local_position", ref_topic="vehicle_mocap_odometry",
                     ref_field="position[0],position[1],position[2]")
    np.testing.assert_array_equal(same.reference.position, log.reference.position)
    with pytest.raises(LogFormatError, match=r"no position field at 'nowhere' \(ref_field\)$"):
        ulog.read(path, pose_topic="vehicle_local_position", ref_topic="vehicle_mocap_odometry", ref_field="nowhere")
    with pytest.raises(LogFormatError, match="vehicle_attitude.*no position field.*name its fields with ref_field$"):
        ulog.read(path, ref_topic="vehicle_attitude")
    with pytest.raises(ParameterError, match="^ref_field: needs ref_topic naming the topic it applies to$"):
        ulog.read(path, ref_field="position")
    # the feed-forward of another topic, named: the odometry's orientation q[1..3] stands in for a velocity
    named = ulog.read(path, pose_topic="vehicle_local_position", ref_topic="vehicle_mocap_odometry",
                      ref_field="position", ref_velocity_field="q[1],q[2],q[3]")
    np.testing.assert_allclose(named.reference.velocity, flight.quaternion[_ok(flight), :3], rtol=0, atol=2 * F32)
    with pytest.raises(LogFormatError, match=r"no x, y, z field at 'speed' \(ref_velocity_field\)$"):
        ulog.read(path, pose_topic="vehicle_local_position", ref_topic="vehicle_mocap_odometry",
                  ref_field="position", ref_velocity_field="speed")


def test_side_reference_csv(tmp_path, flight):
    path = tmp_path / "flight.ulg"
    writers.write("ulog", flight, path)
    side = tmp_path / "ref.csv"
    t_s = ulog_writer.to_ulog_us(flight.ref_t_ns, ulog_writer.origin_ns(flight)).astype(np.int64) / 1e6
    side.write_text("time,ref_x,ref_y,ref_z\n" + "".join(
        f"{t!r},{x!r},{y!r},{z!r}\n" for t, (x, y, z) in zip(t_s.tolist(), flight.ref_position.tolist())))
    log = ulog.read(path, reference=side)
    topic = ulog.read(path)
    np.testing.assert_array_equal(log.reference.t_ns, topic.reference.t_ns)
    np.testing.assert_array_equal(log.reference.position, topic.reference.position)
    assert log.reference.source == str(side)
    with pytest.raises(InputError, match=r"^reference: replaces the reference topic; do not combine it with ref_topic"):
        ulog.read(path, reference=side, ref_topic="trajectory_setpoint")


# ------------------------------------------------------------------ ingest, CLI
def test_ingest_cli_gives_identification_ready_segments_as_from_mcap(tmp_path, step_flight, capsys):
    ulg, mcap = tmp_path / "flight.ulg", tmp_path / "flight.mcap"
    writers.write("ulog", step_flight, ulg)
    writers.write("mcap", step_flight, mcap)
    assert registry.detect(ulg) == "ulog"
    assert main(["ingest", str(ulg), "--out", str(tmp_path / "ds")]) == 0
    out = capsys.readouterr().out
    assert "segments: seg0[" in out
    ds = Dataset.load(tmp_path / "ds")
    ref = ingest([mcap])[0]
    assert ds.metadata["format"] == "ulog" and ds.metadata["frame"]["source"] == "ned"
    assert ds.metadata["topics"] == {"pose": "vehicle_local_position", "reference": "trajectory_setpoint"}
    assert ds.t.size == ref.t.size and ds.dt == pytest.approx(ref.dt, rel=1e-9)
    np.testing.assert_allclose(ds.position, ref.position, rtol=0, atol=2e-6)  # float32 metres, us times
    np.testing.assert_array_equal(ds.reference, ref.reference)
    np.testing.assert_array_equal(ds.valid, ref.valid)
    assert ds.segments == ref.segments and ds.segments
    steps = {s["axis"] for s in ds.metadata["segmentation"]["steps"]}
    assert steps == {"x", "y", "z"} and all(seg.axes for seg in ds.segments)
    assert set().union(*(seg.axes for seg in ds.segments)) == {"x", "y", "z"}


def test_simulate_format_ulog_then_list(tmp_path, capsys):
    path = tmp_path / "hover.ulg"
    assert main(["simulate", "--out", str(path), "--format", "ulog", "--scenario", "hover", "--seed", "2",
                 "--duration", "10"]) == 0  # 10 s of the 30: the listing needs no more
    capsys.readouterr()
    assert main(["ingest", "--list", str(path)]) == 0
    out = capsys.readouterr().out
    header, *lines = out.splitlines()[1:]
    col = {name: i for i, name in enumerate(header.split())}
    rows = {line.split()[0]: line.split() for line in lines}
    assert rows["vehicle_local_position"][col["PICKED"]] == "pose"
    assert rows["trajectory_setpoint"][col["PICKED"]] == "reference"
    assert float(rows["vehicle_local_position"][col["RATE_HZ"]]) == pytest.approx(120.0, rel=0.01)
    assert float(rows["trajectory_setpoint"][col["RATE_HZ"]]) == pytest.approx(10.0, rel=1e-6)


def test_truncated_ulog_is_salvaged_up_to_the_cut(tmp_path, flight):
    path = tmp_path / "flight.ulg"
    writers.write("ulog", flight, path)
    data = path.read_bytes()
    full = ulog.read(path)
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: int(len(data) * 0.6) + 5])
    log = ulog.read(cut)
    n = log.pose.t_ns.size
    assert log.warnings[0].startswith("file is truncated at byte ")
    assert f"of {int(len(data) * 0.6) + 5} " in log.warnings[0] and f"read the {n} pose and" in log.warnings[0]
    assert 0.4 * full.pose.t_ns.size < n < 0.7 * full.pose.t_ns.size
    np.testing.assert_array_equal(log.pose.t_ns, full.pose.t_ns[:n])
    np.testing.assert_array_equal(log.pose.position, full.pose.position[:n])
    head = tmp_path / "head.ulg"
    head.write_bytes(data[:300])  # inside the definitions: no data at all
    with pytest.raises(LogFormatError, match="truncated ULog: no logged data before byte"):
        ulog.read(head)
    stub = tmp_path / "stub.ulg"
    stub.write_bytes(data[:10])
    with pytest.raises(LogFormatError, match="truncated ULog: the 16-byte header is cut at byte 10"):
        ulog.read(stub)


@pytest.mark.parametrize("content, problem", [
    (b"", "file is empty"),
    (b"t,px,py,pz\n0,1,2,3\n", "not a PX4 ULog file"),
    (b"ULog\x01\x12\x35\x01" + bytes(8), "no logged data"),
    (b"version https://git-lfs.github.com/spec/v1\noid sha256:ab\nsize 3\n", "run git lfs pull"),
])
def test_bad_files_fail_in_one_line_without_output(tmp_path, capsys, content, problem):
    path = tmp_path / "bad.ulg"
    path.write_bytes(content)
    line = _one_line_exit_2(["ingest", path, "--out", tmp_path / "ds"], capsys, tmp_path / "ds")
    assert str(path) in line and problem in line
    assert line.count(str(path)) == 1


def test_bad_topic_choices_fail_in_one_line(tmp_path, flight, capsys):
    path = tmp_path / "flight.ulg"
    writers.write("ulog", flight, path)
    out = tmp_path / "ds"
    line = _one_line_exit_2(["ingest", path, "--pose-topic", "vehicle_odometry", "--out", out], capsys, out)
    assert "unknown topic 'vehicle_odometry' given by --pose-topic" in line and "vehicle_local_position" in line
    line = _one_line_exit_2(["ingest", path, "--ref-topic", "vehicle_attitude", "--out", out], capsys, out)
    assert "--ref-field" in line
    line = _one_line_exit_2(["ingest", path, "--ref-topic", "vehicle_local_position", "--out", out], capsys, out)
    assert "cannot be both the pose and the reference" in line
    line = _one_line_exit_2(["ingest", path, "--rigid-body", "drone", "--out", out], capsys, out)
    assert "--rigid-body" in line and "ulog" in line


# ------------------------------------------------------------------ the real logs
@pytest.mark.parametrize("real", [PYULOG_SAMPLE, FOXGLOVE], ids=["pyulog-sample", "foxglove"])
def test_real_ulogs_list_every_topic_like_pyulog(real, capsys):
    peer = ULog(str(real))
    channels = ulog.list_channels(real)
    assert len(channels) == len(peer.data_list)
    counts = {c.name: c.count for c in channels}
    for d in peer.data_list:
        name = d.name if d.multi_id == 0 else f"{d.name}:{d.multi_id}"
        assert counts[name] == d.data["timestamp"].size
    roles = {c.name: c.role for c in channels if c.role}
    assert roles == {"vehicle_local_position": "pose"}  # neither log holds a usable reference
    lp = next(c for c in channels if c.name == "vehicle_local_position")
    t = peer.get_dataset("vehicle_local_position").data["timestamp"].astype(np.int64)
    assert lp.rate_hz == pytest.approx(1e6 / np.median(np.diff(t)[np.diff(t) > 0]), rel=1e-9)
    assert main(["ingest", "--list", str(real)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"{real} (ulog):" and "vehicle_local_position" in out


@pytest.mark.parametrize("real, why", [
    (PYULOG_SAMPLE, "trajectory_setpoint (format defined but never logged); "
                    "vehicle_local_position_setpoint (format defined but never logged)"),
    (FOXGLOVE, "vehicle_local_position_setpoint (1 message(s), 1 with a position; a reference needs at least 2)"),
], ids=["pyulog-sample", "foxglove"])
def test_real_ulogs_say_in_one_line_that_they_hold_no_reference(tmp_path, capsys, real, why):
    out = tmp_path / "ds"
    line = _one_line_exit_2(["ingest", real, "--out", out], capsys, out)
    assert line.count(str(real)) == 1
    assert "holds no usable position reference" in line and why in line
    assert "trajectory_setpoint" in line and "vehicle_local_position_setpoint" in line
    assert "identification needs the commanded reference" in line
    for way in ("--ref-topic", "--ref-field", "--reference"):
        assert way in line


def test_real_multi_ekf_instance_with_a_side_reference(tmp_path):
    """foxglove's log runs two EKF instances: ``estimator_local_position:1`` is the second one."""
    peer = ULog(str(FOXGLOVE)).get_dataset("estimator_local_position", 1).data
    side = tmp_path / "ref.csv"
    t0 = int(peer["timestamp"][0]) / 1e6
    side.write_text(f"time,ref_x,ref_y,ref_z\n{t0},0,0,-2\n{t0 + 2},1,0,-2\n")
    log = ulog.read(FOXGLOVE, pose_topic="estimator_local_position:1", reference=side)
    assert log.pose.source == "estimator_local_position:1" and log.pose.type_name == "estimator_local_position"
    np.testing.assert_array_equal(log.pose.t_ns, peer["timestamp_sample"].astype(np.int64) * 1000)
    expected = np.column_stack([peer[a] for a in "xyz"]).astype(np.float64)
    invalid = (peer["xy_valid"] == 0) | (peer["z_valid"] == 0)
    expected[invalid] = np.nan
    np.testing.assert_array_equal(log.pose.position, expected)
    other = ulog.read(FOXGLOVE, pose_topic="estimator_local_position", reference=side)
    assert not np.array_equal(other.pose.position, log.pose.position, equal_nan=True)
    np.testing.assert_array_equal(log.reference.position, [[0, 0, -2], [1, 0, -2]])
