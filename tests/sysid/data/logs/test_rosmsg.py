"""Topic picking, type names and time-source choice shared by the log readers."""

from __future__ import annotations

import numpy as np
import pytest

from sysid.errors import InputError, LogFormatError
from sysid.data.logs import rosmsg
from sysid.data.logs.types import ChannelInfo

POSE = ChannelInfo("/mocap/drone/pose", rosmsg.POSE_STAMPED, 1200, 120.0)
REF = ChannelInfo("/reference", rosmsg.POINT_STAMPED, 20, 1.0)
STATUS = ChannelInfo("/status", rosmsg.STRING, 10, 1.0)


def test_normalize_type_accepts_ros1_ros2_and_idl_spellings():
    assert rosmsg.normalize_type("geometry_msgs/PoseStamped") == "geometry_msgs/msg/PoseStamped"
    assert rosmsg.normalize_type("geometry_msgs/msg/PoseStamped") == "geometry_msgs/msg/PoseStamped"
    assert rosmsg.normalize_type("geometry_msgs::msg::PoseStamped") == "geometry_msgs/msg/PoseStamped"
    assert rosmsg.is_pose_type("nav_msgs/Odometry")
    assert not rosmsg.is_pose_type("std_msgs/String")


def test_pick_unique_candidates():
    assert rosmsg.pick_channels("f.mcap", [STATUS, REF, POSE]) == ("/mocap/drone/pose", "/reference")


def test_pose_stamped_reference_is_recognised_by_its_name():
    ref = ChannelInfo("/reference", "geometry_msgs/PoseStamped", 20, 1.0)
    assert rosmsg.pick_channels("f.mcap", [ref, POSE]) == ("/mocap/drone/pose", "/reference")


def test_ambiguous_pose_says_which_flag():
    other = ChannelInfo("/mocap/wand/pose", rosmsg.POSE_STAMPED, 1200, 120.0)
    with pytest.raises(LogFormatError) as err:
        rosmsg.pick_channels("f.mcap", [POSE, other, REF])
    assert str(err.value) == (
        "f.mcap: ambiguous pose topic: /mocap/drone/pose, /mocap/wand/pose could all be the pose; pass pose_topic"
    )
    assert rosmsg.pick_channels("f.mcap", [POSE, other, REF], pose_topic="/mocap/wand/pose") == (
        "/mocap/wand/pose",
        "/reference",
    )


def test_unknown_and_wrong_type_topics():
    with pytest.raises(LogFormatError) as err:
        rosmsg.pick_channels("f.mcap", [POSE, REF], pose_topic="/nope")
    assert str(err.value) == (
        "f.mcap: unknown topic '/nope' given by pose_topic; topics: /mocap/drone/pose "
        "(geometry_msgs/msg/PoseStamped), /reference (geometry_msgs/msg/PointStamped)"
    )
    with pytest.raises(LogFormatError) as err:
        rosmsg.pick_channels("f.mcap", [POSE, REF, STATUS], ref_topic="/status")
    assert str(err.value) == (
        "f.mcap: topic '/status' given by ref_topic has type std_msgs/msg/String, which cannot carry the "
        "reference (expected one of geometry_msgs/msg/PointStamped, geometry_msgs/msg/PoseStamped, "
        "trajectory_msgs/msg/MultiDOFJointTrajectory, mavros_msgs/msg/PositionTarget, px4_msgs/msg/TrajectorySetpoint, "
        "nav_msgs/msg/Odometry); if its messages hold it, name the field with ref_field=PATH"
    )


def test_no_reference_topic():
    with pytest.raises(LogFormatError, match=r"^f.mcap: no reference topic .*identification needs the commanded "
                       r"reference: .*ref_topic=TOPIC.*ref_field=FIELD.*reference=FILE"):
        rosmsg.pick_channels("f.mcap", [POSE, STATUS])
    assert rosmsg.pick_channels("f.mcap", [POSE, STATUS], reference_given=True) == ("/mocap/drone/pose", None)


def test_roles_never_raise():
    other = ChannelInfo("/mocap/wand/pose", rosmsg.POSE_STAMPED, 1200, 120.0)
    assert [c.role for c in rosmsg.roles([POSE, REF, STATUS])] == ["pose", "reference", ""]
    assert [c.role for c in rosmsg.roles([POSE, other, REF])] == ["", "", ""]
    assert [c.role for c in rosmsg.roles([POSE, STATUS])] == ["pose", ""]


def test_stamp_or_logtime():
    header = np.array([5, 6, 7], dtype=np.int64)
    log = np.array([8, 9, 10], dtype=np.int64)
    t, used = rosmsg.stamp_or_logtime(header, log)
    assert used == "header" and np.array_equal(t, header)
    t, used = rosmsg.stamp_or_logtime(np.zeros(3, np.int64), log)
    assert used == "log" and np.array_equal(t, log)
    t, used = rosmsg.stamp_or_logtime(header, log, "log")
    assert used == "log" and np.array_equal(t, log)
    with pytest.raises(InputError, match=r"^time_source: must be one of header, log, got 'wall'$"):
        rosmsg.stamp_or_logtime(header, log, "wall")


def test_median_rate():
    t = np.arange(0, 10**9, 10**9 // 120, dtype=np.int64)
    assert rosmsg.median_rate(t) == pytest.approx(120.0, rel=1e-6)
    assert np.isnan(rosmsg.median_rate(t[:1]))


def test_position_only_pose_and_trajectory_references_are_picked():
    point_pose = ChannelInfo("/cf1/position", rosmsg.POINT_STAMPED, 6000, 100.0)
    traj = ChannelInfo("/cf1/cmd_full_state", rosmsg.MULTI_DOF_TRAJECTORY, 6000, 100.0)
    assert rosmsg.pick_channels("f.mcap", [point_pose, traj, STATUS]) == ("/cf1/position", "/cf1/cmd_full_state")
    vec = ChannelInfo("/vrpn/cf1", rosmsg.VECTOR3_STAMPED, 6000, 100.0)
    assert rosmsg.pick_channels("f.mcap", [vec, REF]) == ("/vrpn/cf1", "/reference")
    # unhinted names: the type with an orientation is the pose, the point the reference
    waypoint = ChannelInfo("/waypoint", rosmsg.POINT_STAMPED, 20, 1.0)
    assert rosmsg.pick_channels("f.mcap", [waypoint, POSE]) == ("/mocap/drone/pose", "/waypoint")
    # two position-only candidates without a hint: ambiguous
    other = ChannelInfo("/vrpn/cf2", rosmsg.POINT_STAMPED, 6000, 100.0)
    with pytest.raises(LogFormatError, match="ambiguous pose topic: /vrpn/cf1, /vrpn/cf2"):
        rosmsg.pick_channels("f.mcap", [vec, other, REF])


def test_odometry_is_a_reference_only_when_named():
    odom = ChannelInfo("/odom_setpoint", rosmsg.ODOMETRY, 100, 10.0)
    point_pose = ChannelInfo("/cf1/position", rosmsg.POINT_STAMPED, 6000, 100.0)
    with pytest.raises(LogFormatError, match="no reference topic"):
        rosmsg.pick_channels("f.mcap", [point_pose, odom], pose_topic="/cf1/position")
    assert rosmsg.pick_channels("f.mcap", [point_pose, odom], pose_topic="/cf1/position", ref_topic="/odom_setpoint") == (
        "/cf1/position", "/odom_setpoint",
    )  # fmt: skip


def test_roles_say_what_each_picked_topic_carries():
    traj = ChannelInfo("/cf1/trajectory", rosmsg.MULTI_DOF_TRAJECTORY, 100, 10.0)
    point_pose = ChannelInfo("/cf1/position", rosmsg.POINT_STAMPED, 6000, 100.0)
    got = {c.name: (c.role, c.carries) for c in rosmsg.roles([point_pose, traj, STATUS])}
    assert got == {
        "/cf1/position": ("pose", ("position",)),
        "/cf1/trajectory": ("reference", ("position", "velocity", "acceleration")),
        "/status": ("", ()),
    }
    assert rosmsg.roles([POSE, REF])[0].carries == ("position", "orientation")
