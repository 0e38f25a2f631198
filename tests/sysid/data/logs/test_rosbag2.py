"""ROS 2 bag directories (sqlite3 and mcap): writer, reader, bags without type definitions."""

from __future__ import annotations

import hashlib
import sqlite3

import numpy as np
import pytest
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from sysid.errors import LogFormatError
from sysid.data.frames import position_to_paper
from sysid.data.logs import rosbag2
from sysid.ownership import RECORD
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



@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_round_trip_with_anyreader_and_reader(flight, tmp_path, storage):
    path = tmp_path / f"flight_{storage}"
    writers.write("bag2", flight, path, storage=storage)
    ok = _tracked(flight)
    suffix = {"sqlite3": ".db3", "mcap": ".mcap"}[storage]
    assert sorted(p.name for p in path.iterdir()) == sorted([RECORD, "metadata.yaml", path.name + suffix])

    decoded = decode_independently(path, "/mocap/drone/pose")
    pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in decoded])
    np.testing.assert_array_equal(position_to_paper("enu", pos), flight.position[ok])
    np.testing.assert_array_equal([t for t, _ in decoded], flight.t_ns[ok] + rosbags_common.TRANSPORT_DELAY_NS)

    log = rosbag2.read(path)
    assert (log.format, log.frame) == ("bag2", "enu")
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[ok])
    np.testing.assert_array_equal(position_to_paper("enu", log.pose.position), flight.position[ok])
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)
    np.testing.assert_allclose(position_to_paper("enu", log.reference.position), flight.ref_position, atol=1e-15)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_deterministic_and_hashed_in_name_order(flight, tmp_path, storage):
    a, b = tmp_path / "a" / "flight", tmp_path / "b" / "flight"
    writers.write("bag2", flight, a, storage=storage)
    writers.write("bag2", flight, b, storage=storage)
    files = sorted(p.name for p in a.iterdir())
    for name in files:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    expected = hashlib.sha256(b"".join((a / name).read_bytes() for name in files)).hexdigest()
    assert rosbag2.read(a).sha256 == expected


def test_bag_without_type_definitions(flight, tmp_path):
    path = tmp_path / "humble"
    writers.write("bag2", flight, path, type_definitions=False)
    db = sqlite3.connect(path / "humble.db3")
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    db.close()
    assert "message_definitions" not in tables
    with pytest.raises(AnyReaderError, match="no type definitions"):
        with AnyReader([path]):
            pass
    humble = get_typestore(Stores.ROS2_HUMBLE)
    decoded = decode_independently(path, "/mocap/drone/pose", default_typestore=humble)
    pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in decoded])
    np.testing.assert_array_equal(position_to_paper("enu", pos), flight.position[_tracked(flight)])

    log = rosbag2.read(path)
    np.testing.assert_array_equal(position_to_paper("enu", log.pose.position), flight.position[_tracked(flight)])
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)
    assert {c.name: c.role for c in rosbag2.list_channels(path)}["/mocap/drone/pose"] == "pose"


@pytest.mark.parametrize("pose_type", ["TransformStamped", "Odometry", "RigidBodies"])
def test_other_pose_types(flight, tmp_path, pose_type):
    path = tmp_path / "flight"
    writers.write("bag2", flight, path, storage="mcap", pose_type=pose_type)
    log = rosbag2.read(path)
    assert log.pose.type_name == rosbags_common.POSE_TYPE_NAMES[pose_type]
    np.testing.assert_array_equal(position_to_paper("enu", log.pose.position), flight.position[_tracked(flight)])


def test_rigid_body_by_name(flight, tmp_path):
    path = tmp_path / "flight"
    writers.write("bag2", flight, path, pose_type="RigidBodies")
    log = rosbag2.read(path, rigid_body="drone")
    np.testing.assert_array_equal(position_to_paper("enu", log.pose.position), flight.position[_tracked(flight)])
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(path, rigid_body="wand")
    assert str(err.value) == f"{path}: no rigid body named 'wand' on '/mocap/drone/pose'; rigid bodies: drone"


def _custom_bag(flight, path, with_reference=True, vector_reference=False, zero_pose_stamps=False):
    """A bag written with rosbags directly: pose + status, optionally a reference."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    msgs = rosbags_common.flight_messages(flight, store, ros1=False)
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {}
        for m in msgs:
            topic, msgtype, msg = m.topic, m.msgtype, m.msg
            if zero_pose_stamps and topic == "/mocap/drone/pose":
                msg.header.stamp = store.types["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
            if topic == "/reference":
                if not with_reference:
                    continue
                if vector_reference:
                    topic, msgtype = "/setpoint", "geometry_msgs/msg/Vector3Stamped"
                    V = store.types["geometry_msgs/msg/Vector3"]
                    msg = store.types[msgtype](header=msg.header, vector=V(x=msg.point.x, y=msg.point.y, z=msg.point.z))
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], m.log_ns, store.serialize_cdr(msg, msgtype))


def test_reference_by_field_path(flight, tmp_path):
    path = tmp_path / "vector"
    _custom_bag(flight, path, vector_reference=True)
    with pytest.raises(LogFormatError, match="no reference topic"):
        rosbag2.read(path)
    log = rosbag2.read(path, ref_topic="/setpoint", ref_field="vector")
    assert log.reference.type_name == "geometry_msgs/msg/Vector3Stamped"
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)
    np.testing.assert_allclose(position_to_paper("enu", log.reference.position), flight.ref_position, atol=1e-15)


def test_no_reference_topic(flight, tmp_path):
    path = tmp_path / "noref"
    _custom_bag(flight, path, with_reference=False)
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(path)
    assert str(err.value) == (
        f"{path}: no reference topic (expected a message of type geometry_msgs/msg/PointStamped, "
        "geometry_msgs/msg/PoseStamped, trajectory_msgs/msg/MultiDOFJointTrajectory, mavros_msgs/msg/PositionTarget, px4_msgs/msg/TrajectorySetpoint besides the pose topic '/mocap/drone/pose'); topics: "
        "/mocap/drone/pose (geometry_msgs/msg/PoseStamped), /status (std_msgs/msg/String); "
        "identification needs the commanded reference: name its topic with ref_topic=TOPIC, point at its x, y, z "
        "inside a topic of another type with ref_topic=TOPIC ref_field=FIELD, or give a side CSV with "
        "reference=FILE (columns time,ref_x,ref_y,ref_z; time on the log's clock)"
    )


def test_unknown_topic_and_wrong_type(flight, tmp_path):
    path = tmp_path / "flight"
    writers.write("bag2", flight, path)
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(path, ref_topic="/goal")
    assert str(err.value) == (
        f"{path}: unknown topic '/goal' given by ref_topic; topics: /mocap/drone/pose (geometry_msgs/msg/PoseStamped), "
        "/reference (geometry_msgs/msg/PointStamped), /status (std_msgs/msg/String)"
    )
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(path, ref_topic="/status")
    assert str(err.value) == (
        f"{path}: topic '/status' given by ref_topic has type std_msgs/msg/String, which cannot carry the "
        "reference (expected one of geometry_msgs/msg/PointStamped, geometry_msgs/msg/PoseStamped, "
        "trajectory_msgs/msg/MultiDOFJointTrajectory, mavros_msgs/msg/PositionTarget, px4_msgs/msg/TrajectorySetpoint, "
        "nav_msgs/msg/Odometry); if its messages hold it, name the field with ref_field=PATH"
    )


def test_empty_directory_and_broken_metadata(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(empty)
    assert str(err.value) == f"{empty}: directory is not a ROS 2 bag (no metadata.yaml)"
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(broken)
    message = str(err.value)
    assert message.startswith(f"{broken}: not a readable ROS 2 bag (") and "relative_file_paths" in message


def test_overwrite_is_atomic(flight, tmp_path):
    path = tmp_path / "flight"
    writers.write("bag2", flight, path)
    before = rosbag2.read(path).sha256
    with pytest.raises(LogFormatError.__mro__[1]):  # InputError: bad option, nothing replaced
        writers.write("bag2", flight, path, storage="mcap", type_definitions=False)
    assert rosbag2.read(path).sha256 == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["flight"]


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_simulated_flight_round_trip_and_seeds(tmp_path, storage):
    from sysid.sim.scenarios import simulate_scenario

    flights = [simulate_scenario("random-steps", seed=s, duration=4.0, dropout_probability=0.05) for s in (3, 3, 4)]
    paths = [tmp_path / str(i) / "flight" for i in range(3)]
    for f, p in zip(flights, paths):
        writers.write("bag2", f, p, storage=storage)
    content = [[(q.name, q.read_bytes()) for q in sorted(p.iterdir())] for p in paths]
    assert content[0] == content[1]
    assert content[0] != content[2]
    flight = flights[0]
    ok = _tracked(flight)
    assert not ok.all()
    decoded = decode_independently(paths[0], "/mocap/drone/pose")
    pos = np.array([[m.pose.position.x, m.pose.position.y, m.pose.position.z] for _, m in decoded])
    np.testing.assert_array_equal(position_to_paper("enu", pos), flight.position[ok])
    log = rosbag2.read(paths[0])
    np.testing.assert_array_equal(position_to_paper("enu", log.pose.position), flight.position[ok])
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)


def test_corrupt_message(flight, tmp_path):
    path = tmp_path / "flight"
    writers.write("bag2", flight, path)
    db = sqlite3.connect(path / "flight.db3")
    pose_id = db.execute("SELECT id FROM topics WHERE name = '/mocap/drone/pose'").fetchone()[0]
    db.execute("UPDATE messages SET data = x'00010000dead' WHERE id = (SELECT MIN(id) FROM messages WHERE topic_id = ?)", (pose_id,))
    db.commit()
    db.close()
    with pytest.raises(LogFormatError) as err:
        rosbag2.read(path)
    assert str(err.value).startswith(
        f"{path}: cannot decode a geometry_msgs/msg/PoseStamped message on /mocap/drone/pose ("
    )


def test_zero_header_stamps_fall_back_to_log_time(flight, tmp_path):
    path = tmp_path / "unstamped"
    _custom_bag(flight, path, zero_pose_stamps=True)
    log = rosbag2.read(path)
    assert log.time_source == "log"
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns[_tracked(flight)] + rosbags_common.TRANSPORT_DELAY_NS)
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns + rosbags_common.TRANSPORT_DELAY_NS)
    assert log.warnings == (
        "pose topic '/mocap/drone/pose' has zero header stamps; using log times for pose and reference",
    )



@pytest.mark.parametrize("pose_type", ["PoseStamped", "PointStamped", "Vector3Stamped", "TransformStamped", "Odometry"])
def test_fixed_layout_poses_decoded_in_bulk_equal_rosbags_decode(rng, tmp_path, pose_type):
    """A pose of a fixed-layout type is decoded by numpy in bulk: the values rosbags decodes, bit for bit."""
    f = make_flight(rng)
    if pose_type in ("PointStamped", "Vector3Stamped"):
        f = _flights.dataclasses.replace(f, quaternion=np.full_like(f.quaternion, np.nan))
    path = tmp_path / "bag"
    writers.write("bag2", f, path, pose_type=pose_type)
    assert_read_as_rosbags_decodes(rosbag2, path)


def test_bulk_decode_takes_mixed_lengths_and_leaves_other_encodings_to_rosbags(rng, tmp_path):
    """Frame ids of three lengths (rows of three lengths, each decoded in bulk) and big-endian messages
    (off the little-endian layout: decoded by rosbags one by one), in one topic."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    path = tmp_path / "mixed"
    n = 40
    p, q = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
    with Writer(path, version=9) as w:
        conn = w.add_connection("/mocap/drone/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        for k in range(n):
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1_700_000_000 + k, nanosec=k),
                                              frame_id=("world", "map", "odometry_frame")[k % 3])
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[k, 0], y=p[k, 1], z=p[k, 2]),
                                               orientation=T["geometry_msgs/msg/Quaternion"](x=q[k, 0], y=q[k, 1],
                                                                                             z=q[k, 2], w=q[k, 3]))
            msg = T["geometry_msgs/msg/PoseStamped"](header=header, pose=pose)
            raw = store.serialize_cdr(msg, "geometry_msgs/msg/PoseStamped", little_endian=k % 7 != 3)
            w.write(conn, 1_700_000_000 * 10**9 + k * 10**9 + 5, raw)
        ref = w.add_connection("/reference", "geometry_msgs/msg/PointStamped", typestore=store)
        point = T["geometry_msgs/msg/PointStamped"](header=header, point=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=1.0))
        w.write(ref, 1_700_000_000 * 10**9 + n * 10**9, store.serialize_cdr(point, "geometry_msgs/msg/PointStamped"))
    log = assert_read_as_rosbags_decodes(rosbag2, path)
    np.testing.assert_array_equal(log.pose.position, p)
