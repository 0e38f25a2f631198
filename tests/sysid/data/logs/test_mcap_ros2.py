"""MCAP / ROS 2 CDR logs: writer, reader, topic picking, bad input."""

from __future__ import annotations

import time

import numpy as np
import pytest
from helpers.mcap_flight import make_flight
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as PeerWriter

from sysid.data import frames
from sysid.errors import LogFormatError
from sysid.data.logs import mcap_ros2, mcap_scan, registry, rosmsg
from sysid.data import writers
from sysid.data.writers import mcap as mcap_writer

POSE_TYPES = [rosmsg.POSE_STAMPED, rosmsg.TRANSFORM_STAMPED, rosmsg.ODOMETRY, rosmsg.RIGID_BODIES]


@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=3)


def _valid(flight):
    return np.all(np.isfinite(flight.position), axis=1)


@pytest.mark.parametrize("pose_type", POSE_TYPES)
@pytest.mark.parametrize("ref_type", [rosmsg.POINT_STAMPED, rosmsg.POSE_STAMPED])
def test_round_trip_every_pose_and_reference_type(tmp_path, flight, pose_type, ref_type):
    path = tmp_path / "flight.mcap"
    writers.write("mcap", flight, path, pose_type=pose_type, ref_type=ref_type)
    log = mcap_ros2.read(path, rigid_body="drone" if pose_type == rosmsg.RIGID_BODIES else None)
    ok = _valid(flight)
    assert log.format == "mcap" and log.frame == "enu" and log.time_source == "header" and log.warnings == ()
    assert log.pose.type_name == pose_type and log.reference.type_name == ref_type
    assert log.pose.source == "/mocap/drone/pose" and log.reference.source == "/reference"
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[ok])
    np.testing.assert_array_equal(frames.position_to_paper(log.frame, log.pose.position), flight.position[ok])
    np.testing.assert_allclose(frames.quaternion_to_paper(log.frame, log.pose.quaternion), flight.quaternion[ok], atol=1e-12)
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)
    np.testing.assert_array_equal(frames.position_to_paper(log.frame, log.reference.position), flight.ref_position)


@pytest.mark.parametrize("pose_type", POSE_TYPES)
def test_peer_library_reads_what_we_write(tmp_path, flight, pose_type):
    path = tmp_path / "flight.mcap"
    writers.write("mcap", flight, path, pose_type=pose_type)
    ok = _valid(flight)
    expected = frames.position_from_paper("enu", flight.position[ok])
    got, stamps, topics = [], [], set()
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for _, channel, message, msg in reader.iter_decoded_messages():
            topics.add(channel.topic)
            if channel.topic != "/mocap/drone/pose":
                continue
            if pose_type == rosmsg.RIGID_BODIES:
                assert [b.rigid_body_name for b in msg.rigidbodies] == ["drone", "wand"]
                p = msg.rigidbodies[0].pose.position
            elif pose_type == rosmsg.TRANSFORM_STAMPED:
                p = msg.transform.translation
            elif pose_type == rosmsg.ODOMETRY:
                p = msg.pose.pose.position
            else:
                p = msg.pose.position
            got.append((p.x, p.y, p.z))
            stamps.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
            assert message.log_time == stamps[-1] + mcap_writer.TRANSPORT_DELAY_NS
    assert topics == {"/mocap/drone/pose", "/reference", "/status"}
    np.testing.assert_array_equal(np.array(got), expected)
    np.testing.assert_array_equal(stamps, flight.t_ns[ok])


def test_deterministic_and_free_of_wall_clock(tmp_path, flight, monkeypatch):
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    writers.write("mcap", flight, a)
    monkeypatch.setattr(time, "time", lambda: 4.0e9)
    monkeypatch.setattr(time, "time_ns", lambda: 4 * 10**18)
    writers.write("mcap", flight, b)
    assert a.read_bytes() == b.read_bytes()
    writers.write("mcap", make_flight(seed=4), c)
    assert a.read_bytes() != c.read_bytes()
    with open(a, "rb") as fh:
        header = make_reader(fh).get_header()
    assert header.library == mcap_writer.LIBRARY


def test_write_is_atomic(tmp_path, flight, monkeypatch):
    from mcap.writer import Writer

    path = tmp_path / "flight.mcap"
    path.write_bytes(b"previous content")

    def broken(self):
        raise RuntimeError("disk full")

    monkeypatch.setattr(Writer, "finish", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        writers.write("mcap", flight, path)
    assert path.read_bytes() == b"previous content"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight.mcap"]


def test_frame_is_recorded_and_honoured(tmp_path, flight):
    path = tmp_path / "nwu.mcap"
    writers.write("mcap", flight, path, frame="nwu")
    log = mcap_ros2.read(path)
    assert log.frame == "nwu"
    np.testing.assert_array_equal(frames.position_to_paper("nwu", log.pose.position), flight.position[_valid(flight)])


def test_log_time_source(tmp_path, flight):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    log = mcap_ros2.read(path, time_source="log")
    assert log.time_source == "log"
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[_valid(flight)] + mcap_writer.TRANSPORT_DELAY_NS)


def test_list_channels(tmp_path, flight):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    infos = {c.name: c for c in mcap_ros2.list_channels(path)}
    assert set(infos) == {"/mocap/drone/pose", "/reference", "/status"}
    pose, ref, status = infos["/mocap/drone/pose"], infos["/reference"], infos["/status"]
    assert (pose.role, ref.role, status.role) == ("pose", "reference", "")
    assert pose.type_name == rosmsg.POSE_STAMPED and status.type_name == rosmsg.STRING
    assert pose.count == int(_valid(flight).sum()) and ref.count == flight.ref_t_ns.size
    assert pose.rate_hz == pytest.approx(120.0, rel=0.01)
    assert status.rate_hz == pytest.approx(1.0)


def test_rigid_bodies_need_a_body_name(tmp_path, flight):
    path = tmp_path / "rb.mcap"
    writers.write("mcap", flight, path, pose_type=rosmsg.RIGID_BODIES)
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value) == f"{path}: ambiguous rigid body on topic '/mocap/drone/pose': drone, wand; pass rigid_body"
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path, rigid_body="cf1")
    assert str(err.value) == f"{path}: rigid body 'cf1' not found on topic '/mocap/drone/pose' (bodies: drone, wand)"
    wand = mcap_ros2.read(path, rigid_body="wand")
    np.testing.assert_allclose(frames.position_to_paper("enu", wand.pose.position), [[0.5, -0.5, 0.0]] * wand.pose.t_ns.size)


# -- files written by the peer library (mcap-ros2-support), not by us ----------------
def _peer_file(path, topics, *, zero_stamps=False, frame_ids=("world",), definition=None):
    """``topics``: list of (topic, type); PoseStamped/PointStamped messages, 50 per topic."""
    with open(path, "wb") as fh, PeerWriter(fh) as w:
        schemas = {}
        for k in range(50):
            for topic, ty in topics:
                if ty not in schemas:
                    text = definition if (definition and ty == rosmsg.POSE_STAMPED) else rosmsg.MSG_DEFINITIONS[ty]
                    schemas[ty] = w.register_msgdef(ty, text)
                t = 1_000_000_000 + k * 10_000_000
                stamp = {"sec": 0, "nanosec": 0} if zero_stamps else {"sec": t // 10**9, "nanosec": t % 10**9}
                header = {"stamp": stamp, "frame_id": frame_ids[k % len(frame_ids)]}
                if ty == rosmsg.POSE_STAMPED:
                    msg = {"header": header, "pose": {"position": {"x": k, "y": -k, "z": 0.5 * k},
                                                      "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}}
                    if definition:
                        msg["extra"] = 7.0
                else:
                    msg = {"header": header, "point": {"x": 1.0, "y": 2.0, "z": float(k // 10)}}
                w.write_message(topic, schemas[ty], msg, log_time=t + 5, publish_time=t)
    return path


def test_reads_peer_written_file_with_mixed_frame_ids(tmp_path):
    path = _peer_file(
        tmp_path / "peer.mcap",
        [("/vrpn/cf/pose", rosmsg.POSE_STAMPED), ("/cf/setpoint", rosmsg.POINT_STAMPED)],
        frame_ids=("world", "map", "odom_frame_long_name"),
    )
    log = mcap_ros2.read(path)
    k = np.arange(50)
    np.testing.assert_array_equal(log.pose.position, np.column_stack([k, -k, 0.5 * k]))
    np.testing.assert_array_equal(log.pose.t_ns, 1_000_000_000 + k * 10_000_000)
    np.testing.assert_array_equal(log.reference.position[:, 2], k // 10)


def test_zero_header_stamps_fall_back_to_log_time(tmp_path):
    path = _peer_file(
        tmp_path / "peer.mcap", [("/pose", rosmsg.POSE_STAMPED), ("/ref", rosmsg.POINT_STAMPED)], zero_stamps=True
    )
    log = mcap_ros2.read(path)
    assert log.time_source == "log"
    np.testing.assert_array_equal(log.pose.t_ns, 1_000_000_005 + np.arange(50) * 10_000_000)
    assert log.warnings == (
        "pose topic '/pose' has zero header stamps: using log times",
        "reference topic '/ref' has zero header stamps: using log times",
    )


def test_unusual_layout_goes_through_the_generic_decoder(tmp_path):
    definition = rosmsg.MSG_DEFINITIONS[rosmsg.POSE_STAMPED].replace("Pose pose\n", "Pose pose\nfloat64 extra\n", 1)
    path = _peer_file(
        tmp_path / "peer.mcap", [("/pose", rosmsg.POSE_STAMPED), ("/ref", rosmsg.POINT_STAMPED)], definition=definition
    )
    log = mcap_ros2.read(path)
    k = np.arange(50)
    np.testing.assert_array_equal(log.pose.position, np.column_stack([k, -k, 0.5 * k]))
    np.testing.assert_array_equal(log.pose.quaternion, np.tile([0.0, 0.0, 0.0, 1.0], (50, 1)))


# -- bad input -------------------------------------------------------------------------
def test_empty_file(tmp_path):
    path = tmp_path / "empty.mcap"
    path.write_bytes(b"")
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value) == f"{path}: file is empty"


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 40)
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value) == f"{path}: not an MCAP file (bad magic bytes)"


def test_truncated_recording_keeps_what_is_complete(tmp_path):
    flight = make_flight(seed=5, duration=120.0, n_nan=0)
    full = tmp_path / "full.mcap"
    writers.write("mcap", flight, full)
    with open(full, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    assert len(chunks) >= 2
    cut_at = chunks[1].chunk_start_offset
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[: cut_at + 300])
    log = mcap_ros2.read(cut)
    n = log.pose.t_ns.size
    assert log.warnings == (
        f"file is truncated at byte {cut_at} of {cut_at + 300} (recording stopped mid-write?): "
        f"read the {n} pose and {log.reference.t_ns.size} reference messages before it",
    )
    # everything up to the cut is there, and equal to what was written
    with open(full, "rb") as fh:
        before = sum(1 for _, ch, m in make_reader(fh).iter_messages(topics=["/mocap/drone/pose"])
                     if m.log_time <= chunks[0].message_end_time)
    assert 0 < before <= n < flight.n_samples
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[:n])
    np.testing.assert_array_equal(frames.position_to_paper("enu", log.pose.position), flight.position[:n])


def test_truncated_with_nothing_readable(tmp_path, flight):
    full = tmp_path / "full.mcap"
    writers.write("mcap", flight, full)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full.read_bytes()[:150])
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(cut)
    assert str(err.value) == f"{cut}: truncated MCAP file: no complete message could be read"


def test_missing_footer_only(tmp_path, flight):
    full = tmp_path / "full.mcap"
    writers.write("mcap", flight, full)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:-8])
    log = mcap_ros2.read(cut)
    assert log.pose.t_ns.size == int(_valid(flight).sum())
    assert log.warnings[0].startswith(f"file is truncated at byte {len(data) - 8 - 29} of {len(data) - 8} ")


def test_unknown_topic(tmp_path, flight):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path, pose_topic="/vicon/drone")
    assert str(err.value) == (
        f"{path}: unknown topic '/vicon/drone' given by pose_topic; topics: /mocap/drone/pose "
        "(geometry_msgs/msg/PoseStamped), /reference (geometry_msgs/msg/PointStamped), /status (std_msgs/msg/String)"
    )


def test_wrong_message_type(tmp_path, flight):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path, pose_topic="/status")
    assert str(err.value) == (
        f"{path}: topic '/status' given by pose_topic has type std_msgs/msg/String, which cannot carry the pose "
        "(expected one of geometry_msgs/msg/PoseStamped, geometry_msgs/msg/TransformStamped, nav_msgs/msg/Odometry, "
        "mocap4r2_msgs/msg/RigidBodies, geometry_msgs/msg/PointStamped, geometry_msgs/msg/Vector3Stamped, "
        "tf2_msgs/msg/TFMessage, geometry_msgs/msg/PoseWithCovarianceStamped, geometry_msgs/msg/PoseArray, "
        "motion_capture_tracking_interfaces/msg/NamedPoseArray); if its messages hold it, name the field with "
        "pose_field=PATH"
    )


def test_no_reference_topic(tmp_path):
    path = _peer_file(tmp_path / "peer.mcap", [("/pose", rosmsg.POSE_STAMPED)])
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value) == (
        f"{path}: no reference topic (expected a message of type geometry_msgs/msg/PointStamped, "
        "geometry_msgs/msg/PoseStamped, trajectory_msgs/msg/MultiDOFJointTrajectory, mavros_msgs/msg/PositionTarget, px4_msgs/msg/TrajectorySetpoint besides the pose topic '/pose'); topics: /pose "
        "(geometry_msgs/msg/PoseStamped); "
        "identification needs the commanded reference: name its topic with ref_topic=TOPIC, point at its x, y, z "
        "inside a topic of another type with ref_topic=TOPIC ref_field=FIELD, or give a side CSV with "
        "reference=FILE (columns time,ref_x,ref_y,ref_z; time on the log's clock)"
    )


def test_ambiguous_pose_topics(tmp_path):
    path = _peer_file(
        tmp_path / "peer.mcap",
        [("/cf1/pose", rosmsg.POSE_STAMPED), ("/cf2/pose", rosmsg.POSE_STAMPED), ("/reference", rosmsg.POINT_STAMPED)],
    )
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value) == f"{path}: ambiguous pose topic: /cf1/pose, /cf2/pose could all be the pose; pass pose_topic"
    log = mcap_ros2.read(path, pose_topic="/cf2/pose")
    assert log.pose.source == "/cf2/pose" and log.reference.source == "/reference"
    roles = {c.name: c.role for c in mcap_ros2.list_channels(path)}
    assert roles == {"/cf1/pose": "", "/cf2/pose": "", "/reference": ""}


def test_registry_finds_this_module(tmp_path, flight):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    assert registry.detect(path) == "mcap"
    assert registry.module("mcap") is mcap_ros2


def test_sha256_is_of_the_file(tmp_path, flight):
    import hashlib

    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    assert mcap_ros2.read(path).sha256 == hashlib.sha256(path.read_bytes()).hexdigest()


def _scalar_walk(buf: bytes) -> list[int]:
    import struct

    offs, off = [], 0
    while off + 9 <= len(buf):
        op, ln = struct.unpack_from("<BQ", buf, off)
        if off + 9 + ln > len(buf):
            break
        if op == 0x05:
            offs.append(off)
        off += 9 + ln
    return offs


@pytest.mark.parametrize("seed", range(6))
def test_record_walk_matches_a_scalar_walk(rng, seed):
    """The run-accelerated walk over chunk records finds exactly the message records."""
    import struct

    g = np.random.default_rng(seed)
    buf = bytearray()
    lengths = g.choice([22 + 60, 22 + 61, 22 + 200, 40], size=int(g.integers(5, 30)))
    for ln in lengths:
        for _ in range(int(g.integers(1, 300))):
            op = 0x05 if ln != 40 else 0x80  # 0x80: a record the walker must step over
            payload = g.integers(0, 256, int(ln), dtype=np.uint8).tobytes()
            if g.random() < 0.05:
                payload = struct.pack("<BQ", 0x05, int(ln)) * (int(ln) // 9) + payload[: int(ln) % 9]
            buf += struct.pack("<BQ", op, int(ln)) + payload
    buf += b"\x05\xff"  # a cut record at the end
    scanner = mcap_scan._Scanner("mem", lambda c, s: False)
    np.testing.assert_array_equal(scanner._walk(bytes(buf)), _scalar_walk(bytes(buf)))


def _custom_reference_file(path):
    """PoseStamped pose plus a reference of a custom type (no header) on /setpoint."""
    custom = "geometry_msgs/Point target\nfloat64 yaw\n" + "=" * 80 + "\nMSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    with open(path, "wb") as fh, PeerWriter(fh) as w:
        pose = w.register_msgdef(rosmsg.POSE_STAMPED, rosmsg.MSG_DEFINITIONS[rosmsg.POSE_STAMPED])
        ref = w.register_msgdef("px4_msgs/msg/Setpoint", custom)
        for k in range(20):
            t = 2_000_000_000 + k * 10_000_000
            w.write_message("/pose", pose, {"header": {"stamp": {"sec": 2, "nanosec": k * 10_000_000}, "frame_id": "w"},
                                            "pose": {"position": {"x": k, "y": 0, "z": 0},
                                                     "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}},
                            log_time=t, publish_time=t)
            if k % 5 == 0:
                w.write_message("/setpoint", ref, {"target": {"x": 1.0, "y": float(k), "z": -1.0}, "yaw": 0.0},
                                log_time=t + 1, publish_time=t + 1)
    return path


def test_reference_of_another_type_by_field_path(tmp_path):
    path = _custom_reference_file(tmp_path / "custom.mcap")
    with pytest.raises(LogFormatError, match="no reference topic"):
        mcap_ros2.read(path)
    log = mcap_ros2.read(path, ref_topic="/setpoint", ref_field="target")
    np.testing.assert_array_equal(log.reference.position, [[1.0, k, -1.0] for k in (0, 5, 10, 15)])
    np.testing.assert_array_equal(log.reference.t_ns, [2_000_000_001 + k * 10_000_000 for k in (0, 5, 10, 15)])
    assert log.reference.type_name == "px4_msgs/msg/Setpoint"
    assert log.warnings == ("reference topic '/setpoint' has zero header stamps: using log times",)
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path, ref_topic="/setpoint", ref_field="goal.position")
    assert str(err.value) == (
        f"{path}: topic '/setpoint' (px4_msgs/msg/Setpoint) has no x, y, z field at 'goal.position' (ref_field)"
    )


def test_ref_field_needs_ref_topic(tmp_path):
    from sysid.errors import InputError

    with pytest.raises(InputError) as err:
        mcap_ros2.read(tmp_path / "any.mcap", ref_field="target")
    assert str(err.value) == "ref_field: needs ref_topic naming the topic it applies to"


def _unchunked(path, topic=b"/pose"):
    """An MCAP without chunks (messages as top-level records), written with mcap's own Writer."""
    from mcap.writer import Writer

    from sysid.data.logs import cdr

    with open(path, "wb") as fh:
        w = Writer(fh, use_chunking=False)
        w.start(profile="ros2", library="test")
        ps = w.register_schema(rosmsg.POSE_STAMPED, "ros2msg", rosmsg.MSG_DEFINITIONS[rosmsg.POSE_STAMPED].encode())
        rs = w.register_schema(rosmsg.POINT_STAMPED, "ros2msg", rosmsg.MSG_DEFINITIONS[rosmsg.POINT_STAMPED].encode())
        pc = w.register_channel(topic.decode(), "cdr", ps)
        rc = w.register_channel("/ref", "cdr", rs)
        t = 10**9 + np.arange(30, dtype=np.int64) * 10**7
        rows = cdr.encode(rosmsg.POSE_STAMPED, t, np.column_stack([np.arange(30.0), np.zeros((30, 5)), np.ones(30)]))
        ref = cdr.encode(rosmsg.POINT_STAMPED, t[:1], np.array([[1.0, 2.0, 3.0]]))
        w.add_message(rc, int(t[0]), ref[0].tobytes(), int(t[0]))
        for k in range(30):
            w.add_message(pc, int(t[k]), rows[k].tobytes(), int(t[k]))
        w.finish()
    return path


def test_unchunked_file(tmp_path):
    log = mcap_ros2.read(_unchunked(tmp_path / "flat.mcap"))
    np.testing.assert_array_equal(log.pose.position[:, 0], np.arange(30.0))
    np.testing.assert_array_equal(log.reference.position, [[1.0, 2.0, 3.0]])
    assert log.warnings == ()


def test_corrupt_channel_record(tmp_path):
    path = _unchunked(tmp_path / "bad.mcap", topic=b"/pose_topic_marker")
    data = bytearray(path.read_bytes())
    at = data.index(b"/pose_topic_marker")
    data[at - 4 : at] = (10**6).to_bytes(4, "little")  # topic length runs past the record
    path.write_bytes(bytes(data))
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value).startswith(f"{path}: corrupt MCAP Channel record (")


def test_backwards_and_duplicate_stamps_survive_the_round_trip(tmp_path):
    from dataclasses import replace

    flight = make_flight(seed=9, duration=1.0, n_nan=0)
    t = flight.t_ns.copy()
    t[50] = t[48]  # duplicate stamp
    t[70], t[71] = t[71], t[70]  # backwards pair
    bad = replace(flight, t_ns=t)
    path = tmp_path / "bad.mcap"
    writers.write("mcap", bad, path)
    log = mcap_ros2.read(path)
    np.testing.assert_array_equal(log.pose.t_ns, t)
    np.testing.assert_array_equal(frames.position_to_paper("enu", log.pose.position), flight.position)
    assert np.all(np.diff(mcap_ros2.read(path, time_source="log").pose.t_ns) >= 0)


@pytest.mark.parametrize("compression", ["NONE", "LZ4", "ZSTD"])
def test_every_chunk_compression_reads_and_salvages(tmp_path, compression):
    from mcap.writer import CompressionType

    path = tmp_path / "c.mcap"
    n = 3000
    with open(path, "wb") as fh, PeerWriter(fh, chunk_size=32 * 1024, compression=CompressionType[compression]) as w:
        ps = w.register_msgdef(rosmsg.POSE_STAMPED, rosmsg.MSG_DEFINITIONS[rosmsg.POSE_STAMPED])
        rs = w.register_msgdef(rosmsg.POINT_STAMPED, rosmsg.MSG_DEFINITIONS[rosmsg.POINT_STAMPED])
        for k in range(n):
            t = 10**9 + k * 8_333_333
            hdr = {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "world"}
            w.write_message("/pose", ps, {"header": hdr, "pose": {"position": {"x": float(k), "y": 0.0, "z": 0.0},
                                                              "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}},
                            log_time=t, publish_time=t)
            if k % 100 == 0:
                w.write_message("/ref", rs, {"header": hdr, "point": {"x": 1.0, "y": 0.0, "z": 0.0}}, log_time=t, publish_time=t)
    log = mcap_ros2.read(path)
    np.testing.assert_array_equal(log.pose.position[:, 0], np.arange(n, dtype=float))
    assert log.warnings == ()
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: chunks[3].chunk_start_offset + chunks[3].chunk_length // 2])
    part = mcap_ros2.read(cut)
    kept = part.pose.t_ns.size
    assert log.pose.t_ns[kept - 1] >= chunks[2].message_end_time
    np.testing.assert_array_equal(part.pose.position[:, 0], np.arange(kept, dtype=float))
    assert part.warnings[0].startswith(f"file is truncated at byte {chunks[3].chunk_start_offset} ")


def test_missing_file(tmp_path):
    path = tmp_path / "nope.mcap"
    for fn in (mcap_ros2.read, mcap_ros2.list_channels):
        with pytest.raises(LogFormatError) as err:
            fn(path)
        assert str(err.value) == f"{path}: no such file"
