"""MCAP with ROS 1 messages (``ros1msg`` schemas, ``ros1`` message encoding), as ``mcap-ros1`` recorders write.

The fixture is written with the mcap library's own writer: the message definitions and
the serialized messages come from rosbags' ROS 1 Noetic typestore, the message stream
from the project's ROS 1 bag writer logic, so the same flight as a ROS 1 bag must read
back identically.
"""

from __future__ import annotations

import numpy as np
import pytest

from sysid.data.ingest import ingest
from sysid.data.logs import rosbag1, rosbags_common, mcap_ros2
from sysid.sim.scenarios import simulate_scenario
from sysid.data import writers
from sysid.data.writers import rosbags_common as rosbags_common_writer


@pytest.fixture(scope="module")
def flight():
    return simulate_scenario("paper-steps", 5, amplitudes=(0.5,), holds=(3.0,), takeoff_hold=4.0, landing_hold=4.0)


def write_ros1_mcap(flight, path, **options) -> None:
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    rosbags_common.register_extra_types(store)
    messages = rosbags_common_writer.flight_messages(flight, store, ros1=True, **options)
    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start(profile="ros1", library="test")
        channels = {}
        for m in messages:
            if m.topic not in channels:
                msgdef, _ = store.generate_msgdef(m.msgtype)
                ros1_name = m.msgtype.replace("/msg/", "/")
                schema = writer.register_schema(ros1_name, "ros1msg", msgdef.encode())
                channels[m.topic] = writer.register_channel(m.topic, "ros1", schema)
            writer.add_message(channels[m.topic], m.log_ns, store.serialize_ros1(m.msg, m.msgtype), m.log_ns)
        writer.finish()


def test_ros1msg_mcap_reads_like_the_ros1_bag_of_the_same_flight(flight, tmp_path):
    write_ros1_mcap(flight, tmp_path / "ros1.mcap")
    writers.write("bag1", flight, tmp_path / "ros1.bag")
    a = mcap_ros2.read(tmp_path / "ros1.mcap")
    b = rosbag1.read(tmp_path / "ros1.bag")
    assert a.pose.type_name == "geometry_msgs/msg/PoseStamped" and a.format == "mcap"
    np.testing.assert_array_equal(a.pose.t_ns, b.pose.t_ns)
    np.testing.assert_array_equal(a.pose.position, b.pose.position)
    np.testing.assert_array_equal(a.pose.quaternion, b.pose.quaternion)
    np.testing.assert_array_equal(a.reference.t_ns, b.reference.t_ns)
    np.testing.assert_array_equal(a.reference.position, b.reference.position)
    rows = {c.name: c for c in mcap_ros2.list_channels(tmp_path / "ros1.mcap")}
    assert rows["/mocap/drone/pose"].role == "pose" and rows["/reference"].role == "reference"
    da, db = ingest([tmp_path / "ros1.mcap"])[0], ingest([tmp_path / "ros1.bag"])[0]
    np.testing.assert_array_equal(da.position, db.position)
    np.testing.assert_array_equal(da.reference, db.reference)


def test_ros1msg_tf_with_several_children(flight, tmp_path):
    write_ros1_mcap(flight, tmp_path / "tf.mcap", pose_type="TFMessage")
    raw = mcap_ros2.read(tmp_path / "tf.mcap", child_frame="drone")
    assert (raw.pose.parent_frame, raw.pose.child_frame) == ("world", "drone")
    bag = tmp_path / "tf.bag"
    writers.write("bag1", flight, bag, pose_type="TFMessage")
    np.testing.assert_array_equal(raw.pose.position, rosbag1.read(bag, child_frame="drone").pose.position)
