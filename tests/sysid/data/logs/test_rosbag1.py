"""ROS 1 bag: writer, reader, independent decoding with rosbags, bad input."""

from __future__ import annotations


import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from sysid.errors import InputError, LogFormatError
from sysid.data.frames import position_to_paper, quaternion_to_paper
from sysid.data.logs import rosbag1
from sysid.data import writers
from sysid.data.writers import rosbags_common
from helpers import flights as _flights
from helpers.rosbags_decode import assert_read_as_rosbags_decodes, decode_independently


make_flight = _flights.make_flight


@pytest.fixture
def flight(rng):
    return make_flight(rng)


def _tracked(flight):
    return np.all(np.isfinite(flight.position), axis=1)



@pytest.mark.parametrize("pose_type", ["PoseStamped", "TransformStamped", "Odometry"])
def test_round_trip_with_anyreader_and_reader(flight, tmp_path, pose_type):
    path = tmp_path / "flight.bag"
    writers.write("bag1", flight, path, pose_type=pose_type)
    ok = _tracked(flight)

    decoded = decode_independently(path, "/mocap/drone/pose")
    assert len(decoded) == int(ok.sum())
    get = {
        "PoseStamped": lambda m: m.pose.position,
        "TransformStamped": lambda m: m.transform.translation,
        "Odometry": lambda m: m.pose.pose.position,
    }[pose_type]
    pos = np.array([[get(m).x, get(m).y, get(m).z] for _, m in decoded])
    stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in decoded])
    np.testing.assert_array_equal(position_to_paper("enu", pos), flight.position[ok])
    np.testing.assert_array_equal(stamps, flight.t_ns[ok])
    np.testing.assert_array_equal([t for t, _ in decoded], flight.t_ns[ok] + rosbags_common.TRANSPORT_DELAY_NS)

    log = rosbag1.read(path)
    assert (log.format, log.frame, log.time_source) == ("bag1", "enu", "header")
    assert log.pose.type_name == rosbags_common.POSE_TYPE_NAMES[pose_type]
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[ok])
    np.testing.assert_array_equal(position_to_paper("enu", log.pose.position), flight.position[ok])
    q = quaternion_to_paper("enu", log.pose.quaternion)
    np.testing.assert_allclose(q * np.sign(np.sum(q * flight.quaternion[ok], 1))[:, None], flight.quaternion[ok], atol=1e-12)
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)
    np.testing.assert_allclose(position_to_paper("enu", log.reference.position), flight.ref_position, atol=1e-15)


def test_log_time_source(flight, tmp_path):
    path = tmp_path / "flight.bag"
    writers.write("bag1", flight, path)
    log = rosbag1.read(path, time_source="log")
    assert log.time_source == "log"
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[_tracked(flight)] + 2_000_000)


def test_list_channels(flight, tmp_path):
    path = tmp_path / "flight.bag"
    writers.write("bag1", flight, path)
    info = {c.name: c for c in rosbag1.list_channels(path)}
    assert set(info) == {"/mocap/drone/pose", "/reference", "/status"}
    pose, ref, status = info["/mocap/drone/pose"], info["/reference"], info["/status"]
    assert (pose.role, pose.count, pose.type_name) == ("pose", int(_tracked(flight).sum()), "geometry_msgs/msg/PoseStamped")
    assert (ref.role, ref.count) == ("reference", 3)
    assert (status.role, status.type_name) == ("", "std_msgs/msg/String")
    assert pose.rate_hz == pytest.approx(120.0, rel=0.01)
    assert status.rate_hz == pytest.approx(1.0)


def test_deterministic_and_hashed(flight, tmp_path):
    import hashlib

    a, b = tmp_path / "a.bag", tmp_path / "b.bag"
    writers.write("bag1", flight, a)
    writers.write("bag1", flight, b)
    assert a.read_bytes() == b.read_bytes()
    assert rosbag1.read(a).sha256 == hashlib.sha256(a.read_bytes()).hexdigest()


def _bag_without_reference(flight, path):
    store = get_typestore(Stores.ROS1_NOETIC)
    msgs = rosbags_common.flight_messages(flight, store, ros1=True)
    with Writer(path) as writer:
        conns = {}
        for m in msgs:
            if m.topic == "/reference":
                continue
            if m.topic not in conns:
                conns[m.topic] = writer.add_connection(m.topic, m.msgtype, typestore=store)
            writer.write(conns[m.topic], m.log_ns, store.serialize_ros1(m.msg, m.msgtype))


def test_no_reference_topic(flight, tmp_path):
    path = tmp_path / "noref.bag"
    _bag_without_reference(flight, path)
    with pytest.raises(LogFormatError) as err:
        rosbag1.read(path)
    assert str(err.value) == (
        f"{path}: no reference topic (expected a message of type geometry_msgs/msg/PointStamped, "
        "geometry_msgs/msg/PoseStamped, trajectory_msgs/msg/MultiDOFJointTrajectory, mavros_msgs/msg/PositionTarget, px4_msgs/msg/TrajectorySetpoint besides the pose topic '/mocap/drone/pose'); topics: "
        "/mocap/drone/pose (geometry_msgs/msg/PoseStamped), /status (std_msgs/msg/String); "
        "identification needs the commanded reference: name its topic with ref_topic=TOPIC, point at its x, y, z "
        "inside a topic of another type with ref_topic=TOPIC ref_field=FIELD, or give a side CSV with "
        "reference=FILE (columns time,ref_x,ref_y,ref_z; time on the log's clock)"
    )


def test_unknown_pose_topic(flight, tmp_path):
    path = tmp_path / "flight.bag"
    writers.write("bag1", flight, path)
    with pytest.raises(LogFormatError) as err:
        rosbag1.read(path, pose_topic="/vicon/drone")
    assert str(err.value) == (
        f"{path}: unknown topic '/vicon/drone' given by pose_topic; topics: /mocap/drone/pose "
        "(geometry_msgs/msg/PoseStamped), /reference (geometry_msgs/msg/PointStamped), /status (std_msgs/msg/String)"
    )


def test_wrong_type(flight, tmp_path):
    path = tmp_path / "flight.bag"
    writers.write("bag1", flight, path)
    with pytest.raises(LogFormatError) as err:
        rosbag1.read(path, pose_topic="/status")
    assert str(err.value) == (
        f"{path}: topic '/status' given by pose_topic has type std_msgs/msg/String, which cannot carry the pose "
        "(expected one of geometry_msgs/msg/PoseStamped, geometry_msgs/msg/TransformStamped, "
        "nav_msgs/msg/Odometry, mocap4r2_msgs/msg/RigidBodies, geometry_msgs/msg/PointStamped, "
        "geometry_msgs/msg/Vector3Stamped, tf2_msgs/msg/TFMessage, geometry_msgs/msg/PoseWithCovarianceStamped, "
        "geometry_msgs/msg/PoseArray, motion_capture_tracking_interfaces/msg/NamedPoseArray); "
        "if its messages hold it, name the field with pose_field=PATH"
    )


def test_empty_and_garbage_files(tmp_path):
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    with pytest.raises(LogFormatError) as err:
        rosbag1.read(empty)
    assert str(err.value) == f"{empty}: file is empty"
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    with pytest.raises(LogFormatError) as err:
        rosbag1.read(junk)
    assert str(err.value).startswith(f"{junk}: not a readable ROS 1 bag (")


def test_not_written_on_failure(flight, tmp_path):
    path = tmp_path / "flight.bag"
    with pytest.raises(InputError, match="pose_type"):
        writers.write("bag1", flight, path, pose_type="RigidBodies")  # not a ROS 1 type
    assert list(tmp_path.iterdir()) == []


def test_simulated_flight_round_trip_and_seeds(tmp_path):
    from sysid.sim.scenarios import simulate_scenario

    flights = [simulate_scenario("random-steps", seed=s, duration=4.0, dropout_probability=0.05) for s in (3, 3, 4)]
    paths = [tmp_path / f"{i}.bag" for i in range(3)]
    for f, p in zip(flights, paths):
        writers.write("bag1", f, p)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != paths[2].read_bytes()
    flight = flights[0]
    ok = _tracked(flight)
    assert not ok.all()
    decoded = decode_independently(paths[0], "/mocap/drone/pose")
    pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in decoded])
    np.testing.assert_array_equal(position_to_paper("enu", pos), flight.position[ok])
    log = rosbag1.read(paths[0])
    np.testing.assert_array_equal(position_to_paper("enu", log.pose.position), flight.position[ok])
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)


def test_truncated_bag(flight, tmp_path):
    path = tmp_path / "flight.bag"
    writers.write("bag1", flight, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # recording killed mid-write: no index
    with pytest.raises(LogFormatError) as err:
        rosbag1.read(path)
    message = str(err.value)
    assert message.startswith(f"{path}: not a readable ROS 1 bag (")  # one chunk of 1 MiB: nothing complete
    assert message.endswith("and no complete chunk to salvage before byte 4109 (recording stopped mid-write "
                            "before its first chunk was written?)")
    writers.write("bag1", flight, path, chunk_size=16 * 1024)  # small chunks: the complete ones are salvaged
    whole = rosbag1.read(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    part = rosbag1.read(path)
    (warning,) = part.warnings
    assert warning.startswith("file is truncated at byte ") and "complete chunk(s)" in warning
    n = part.pose.t_ns.size
    assert 0 < n < whole.pose.t_ns.size
    np.testing.assert_array_equal(part.pose.position, whole.pose.position[:n])


# -- damage (issue 26): stepped over, counted from the bag's own indexes, refused beyond the bound ----------
@pytest.fixture
def long_bag(tmp_path):
    from helpers.mcap_flight import make_flight as steps

    path = tmp_path / "long.bag"
    writers.write("bag1", steps(seed=2, duration=60.0, n_nan=0), path, chunk_size=16 * 1024)
    return path


def _count(path) -> int:
    with AnyReader([path]) as reader:
        return sum(c.msgcount for c in reader.connections)


def test_a_damaged_index_record_header_is_damage_not_a_cut_and_loses_nothing(long_bag, tmp_path):
    from sysid.data.logs import bag1_salvage

    data = bytearray(long_bag.read_bytes())
    at = data.index(b"op=\x04")  # the first index data record, after the first chunk
    data[at - 8] ^= 0x40  # its header length
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    found = bag1_salvage.walk(bad)
    assert found.cut_at is None and len(found.messages) == _count(long_bag)
    assert [loss.count for loss in found.losses] == [0]
    log, whole = rosbag1.read(bad), rosbag1.read(long_bag)
    (warning,) = log.warnings
    assert warning.startswith("damaged: bytes ") and "no message lost; dropped 0 of " in warning
    np.testing.assert_array_equal(log.pose.t_ns, whole.pose.t_ns)
    np.testing.assert_array_equal(log.pose.position, whole.pose.position)


def test_a_burst_of_flipped_bits_is_counted_exactly_and_refused_beyond_the_bound(long_bag, tmp_path):
    from sysid.data.logs import bag1_salvage
    from sysid.data.logs.salvage import MAX_FRACTION

    rng = np.random.default_rng(5)
    data = bytearray(long_bag.read_bytes())
    for k in rng.integers(len(data) // 3, len(data) // 3 + 60_000, 400):
        data[int(k)] ^= 1 << int(rng.integers(0, 8))
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    found = bag1_salvage.walk(bad)
    dropped = sum(loss.count for loss in found.losses)
    assert dropped == _count(long_bag) - len(found.messages) > MAX_FRACTION * _count(long_bag)  # from the indexes
    with pytest.raises(LogFormatError) as err:
        rosbag1.read(bad)
    message = str(err.value)
    assert message.startswith(f"{bad}: damaged: chunk at byte ") and "(log time)" in message
    assert f"more than the {100 * MAX_FRACTION:g} % a salvage drops without salvage=True" in message
    part, whole = rosbag1.read(bad, salvage=True), rosbag1.read(long_bag)
    assert part.warnings[0].startswith("damaged: chunk at byte ") and part.warnings[0].endswith("read the rest")
    kept = np.isin(part.pose.t_ns, whole.pose.t_ns)
    assert kept.mean() > 0.9  # a header stamp damaged beyond what the salvage can see is rare
    rows = np.searchsorted(whole.pose.t_ns, part.pose.t_ns[kept])
    good = np.all(np.abs(part.pose.position[kept] - whole.pose.position[rows]) < 1e-9, axis=1)
    assert good.mean() > 0.95  # payload bits flipped inside a kept message are not detectable in ROS 1


def test_a_truncated_bag_is_a_cut_and_says_what_its_cut_chunk_held(flight, tmp_path):
    path = tmp_path / "flight.bag"
    writers.write("bag1", flight, path, chunk_size=16 * 1024)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    (warning,) = rosbag1.read(path).warnings
    assert warning.startswith("file is truncated at byte ") and "complete chunk(s); the chunk cut at byte " in warning
    assert warning.endswith("(log time), dropped")


def test_a_damaged_index_position_in_the_bag_header_is_said_not_taken_for_a_cut(long_bag, tmp_path):
    # issue 26: rosbags refused it, and the salvage said "truncated at byte N of N"
    data = bytearray(long_bag.read_bytes())
    data[data.index(b"index_pos=") + 12] ^= 0x01
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    (warning,) = rosbag1.read(bad).warnings
    assert warning.startswith("damaged: bag header at byte 13 says the index starts at byte ")
    assert "(rebuilt from the chunks), no message lost; dropped 0 of " in warning and "truncated" not in warning
    np.testing.assert_array_equal(rosbag1.read(bad).pose.position, rosbag1.read(long_bag).pose.position)



@pytest.mark.parametrize("pose_type", ["PoseStamped", "PointStamped", "Vector3Stamped", "TransformStamped", "Odometry"])
def test_fixed_layout_poses_decoded_in_bulk_equal_rosbags_decode(rng, tmp_path, pose_type):
    """A pose of a fixed-layout type is decoded by numpy in bulk: the values rosbags decodes, bit for bit."""
    f = _flights.make_flight(rng)
    if pose_type in ("PointStamped", "Vector3Stamped"):
        f = _flights.dataclasses.replace(f, quaternion=np.full_like(f.quaternion, np.nan))
    path = tmp_path / "flight.bag"
    writers.write("bag1", f, path, pose_type=pose_type)
    assert_read_as_rosbags_decodes(rosbag1, path)


def test_bulk_decode_splits_rows_by_where_their_strings_end(rng, tmp_path):
    """TransformStamped with (frame id, child frame id) pairs of one total length split three ways, and an
    empty frame id: rows of one length whose values start at different bytes, each decoded in bulk."""
    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    path = tmp_path / "mixed.bag"
    n = 40
    p, q = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    names = (("world", "drone"), ("map", "drone_1"), ("w", "drone_abc"), ("", "d"))
    with Writer(path) as w:
        conn = w.add_connection("/mocap/drone/pose", "geometry_msgs/msg/TransformStamped", typestore=store)
        for k in range(n):
            parent, child = names[k % 4]
            header = T["std_msgs/msg/Header"](seq=k, stamp=T["builtin_interfaces/msg/Time"](sec=1_700_000_000 + k,
                                                                                          nanosec=k), frame_id=parent)
            V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
            tf = T["geometry_msgs/msg/Transform"](translation=V(x=p[k, 0], y=p[k, 1], z=p[k, 2]),
                                                  rotation=Q(x=q[k, 0], y=q[k, 1], z=q[k, 2], w=q[k, 3]))
            msg = T["geometry_msgs/msg/TransformStamped"](header=header, child_frame_id=child, transform=tf)
            w.write(conn, 1_700_000_000 * 10**9 + k * 10**9 + 5, store.serialize_ros1(msg, msg.__msgtype__))
        ref = w.add_connection("/reference", "geometry_msgs/msg/PointStamped", typestore=store)
        point = T["geometry_msgs/msg/PointStamped"](header=header, point=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.0))
        w.write(ref, 1_700_000_000 * 10**9 + n * 10**9, store.serialize_ros1(point, point.__msgtype__))
    log = assert_read_as_rosbags_decodes(rosbag1, path)
    np.testing.assert_array_equal(log.pose.position, p)
