"""Topics are what they claim (issue 25 item 2): a velocity, twist, acceleration or setpoint topic is
never picked as the pose, whatever its type, and the pick says why.

The defect: a ROS 1 bag of a DJI M100 held ``geometry_msgs/Vector3Stamped`` on
``/dji_sdk/velocity``; ``--list`` picked it as the pose and ingest wrote velocities as
positions.  The bags here are written by the project's own ROS 1 writer (rosbags), the
velocity topic holding the flight's velocity (finite differences of its positions).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from helpers.flights import takes_off_and_lands

from sysid.cli import main
from sysid.errors import LogFormatError
from sysid.data.logs import registry, rosmsg
from sysid.data.logs.types import ChannelInfo
from sysid.data import writers
from sysid.data.writers import rosbags_common
from sysid.data.writers.rosbag1 import register_extra_types

VELOCITY_TOPIC = "/dji_sdk/velocity"


@pytest.fixture(scope="module")
def flights():
    """A take-off-and-landing flight, and the same flight whose 'position' is its velocity [m/s]."""
    f = takes_off_and_lands()
    ok = np.all(np.isfinite(f.position), axis=1)
    v = np.full_like(f.position, np.nan)
    v[ok] = np.gradient(f.position[ok], f.t_ns[ok] * 1e-9, axis=0)
    return f, dataclasses.replace(f, position=v, quaternion=np.full_like(f.quaternion, np.nan))


def _bag_with_both(flight, velocity, path: Path) -> None:
    """A ROS 1 bag: PointStamped pose, Vector3Stamped velocity, PointStamped reference."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    register_extra_types(store)
    pose = rosbags_common.flight_messages(flight, store, ros1=True, pose_type="PointStamped",
                                          pose_topic="/mocap/drone/point")
    vel = [m for m in rosbags_common.flight_messages(velocity, store, ros1=True, pose_type="Vector3Stamped",
                                                     pose_topic=VELOCITY_TOPIC) if m.topic == VELOCITY_TOPIC]
    with Writer(path) as w:
        conns = {}
        for m in sorted(pose + vel, key=lambda m: m.log_ns):
            if m.topic not in conns:
                conns[m.topic] = w.add_connection(m.topic, m.msgtype, typestore=store)
            w.write(conns[m.topic], m.log_ns, store.serialize_ros1(m.msg, m.msgtype))


def test_a_velocity_topic_alone_is_never_the_pose(flights, tmp_path, capsys):
    path = tmp_path / "dji.bag"
    writers.write("bag1", flights[1], path, pose_type="Vector3Stamped", pose_topic=VELOCITY_TOPIC)
    roles = {c.name: c.role for c in registry.module("bag1").list_channels(path)}
    assert roles[VELOCITY_TOPIC] == ""
    with pytest.raises(LogFormatError) as err:
        registry.module("bag1").read(path)
    assert (f"passed over: {VELOCITY_TOPIC} (its name says 'velocity': a velocity or acceleration, not a position)"
            in str(err.value))
    assert main(["ingest", str(path), "--out", str(tmp_path / "out")]) == 2
    assert not (tmp_path / "out").exists()
    assert "pass --pose-topic TOPIC" in capsys.readouterr().err


def test_a_pose_beside_a_velocity_is_picked_and_says_why(flights, tmp_path, capsys):
    path = tmp_path / "both.bag"
    _bag_with_both(*flights, path)
    channels = {c.name: c for c in registry.module("bag1").list_channels(path)}
    assert channels["/mocap/drone/point"].role == "pose" and channels[VELOCITY_TOPIC].role == ""
    assert channels["/mocap/drone/point"].why == (
        "the only other topic of a pose type (geometry_msgs/msg/PointStamped); passed over "
        f"{VELOCITY_TOPIC} (its name says 'velocity': a velocity or acceleration, not a position); /reference "
        "(its name says 'ref': a setpoint, not the measured pose)"
    )
    raw = registry.module("bag1").read(path)
    assert raw.pose.source == "/mocap/drone/point"
    assert main(["ingest", "--list", str(path)]) == 0
    assert "  pose: /mocap/drone/point: the only other topic of a pose type" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["/dji_sdk/velocity", "/mavros/local_position/velocity_local", "/cmd_vel",
                                  "/imu/linear_acceleration", "/drone/twist", "/setpoint_position/local"])
def test_motion_and_setpoint_names_are_passed_over_whatever_the_type(name):
    channels = [ChannelInfo(name, rosmsg.POSE_STAMPED, 100, 100.0),
                ChannelInfo("/vrpn_client_node/cf1/pose", rosmsg.POINT_STAMPED, 100, 100.0)]
    pose, why = rosmsg.auto_pose_why("log", channels)
    assert pose == "/vrpn_client_node/cf1/pose" and f"passed over {name} (its name says" in why


@pytest.mark.parametrize("name", ["/vrpn_client_node/cf1/pose", "/mocap/drone/pose", "/qualisys/cf/odom",
                                  "/natnet/accurate_body/pose", "/velodyne_mount/pose"])
def test_ordinary_pose_names_are_not_taken_for_motion(name):
    assert rosmsg.looks_like_motion(name) is None
