"""Reference messages with velocity (and acceleration): the types of real setups, written by peer tools.

The logs here are written by mcap-ros2-support's own writer and by rosbags (not by
this project), with the message definitions embedded, as a recorder does.
"""

from __future__ import annotations

import numpy as np
import pytest
from mcap_ros2.writer import Writer as PeerWriter

from sysid.errors import LogFormatError, ParameterError
from sysid.data.logs import mcap_ros2, rosbag2, rosmsg, setpoint
from sysid.data.writers import rosbag2 as rosbag2_writer

N = 40
T0 = 1_000_000_000
PERIOD = 10_000_000


def _header(k):
    t = T0 + k * PERIOD
    return {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9}, "frame_id": "world"}


def _pose(k):
    return {"header": _header(k), "point": {"x": 0.01 * k, "y": 0.0, "z": 1.0}}


def _xyz(v):
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _truth():
    k = np.arange(N)
    p = np.column_stack([0.1 * k, -0.2 * k, 1.0 + 0 * k])
    v = np.column_stack([1.0 + 0 * k, -2.0 + 0 * k, 0.05 * k])
    a = np.column_stack([0 * k, 0.5 + 0 * k, -0.1 * k])
    return p, v, a


def _peer_mcap(path, ref_type, ref_message, definition=None, ref_topic="/cf/setpoint"):
    """Position-only pose (PointStamped) and ``N`` reference messages ``ref_message(k)``."""
    with open(path, "wb") as fh, PeerWriter(fh) as w:
        pose_schema = w.register_msgdef(rosmsg.POINT_STAMPED, rosmsg.MSG_DEFINITIONS[rosmsg.POINT_STAMPED])
        ref_schema = w.register_msgdef(ref_type, definition or rosmsg.MSG_DEFINITIONS[ref_type])
        for k in range(N):
            t = T0 + k * PERIOD
            w.write_message("/cf/position", pose_schema, _pose(k), log_time=t + 5, publish_time=t)
            w.write_message(ref_topic, ref_schema, ref_message(k), log_time=t + 7, publish_time=t)
    return path


def _multi_dof(k, with_velocity=True, with_acceleration=True):
    p, v, a = _truth()
    twist = lambda x: {"linear": _xyz(x), "angular": _xyz((0, 0, 0))}  # noqa: E731
    point = {
        "transforms": [{"translation": _xyz(p[k]), "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}],
        "velocities": [twist(v[k])] if with_velocity else [],
        "accelerations": [twist(a[k])] if with_acceleration else [],
        "time_from_start": {"sec": 0, "nanosec": 0},
    }
    return {"header": _header(k), "joint_names": ["cf"], "points": [point]}


def test_multi_dof_trajectory_first_point(tmp_path):
    log = mcap_ros2.read(_peer_mcap(tmp_path / "t.mcap", rosmsg.MULTI_DOF_TRAJECTORY, _multi_dof))
    p, v, a = _truth()
    assert log.pose.source == "/cf/position" and np.isnan(log.pose.quaternion).all()
    assert log.reference.source == "/cf/setpoint" and log.reference.channels == ("position", "velocity", "acceleration")
    np.testing.assert_array_equal(log.reference.position, p)
    np.testing.assert_array_equal(log.reference.velocity, v)
    np.testing.assert_array_equal(log.reference.acceleration, a)
    np.testing.assert_array_equal(log.reference.t_ns, T0 + np.arange(N) * PERIOD)


def test_multi_dof_without_accelerations_and_with_some_velocities_missing(tmp_path):
    path = _peer_mcap(tmp_path / "t.mcap", rosmsg.MULTI_DOF_TRAJECTORY,
                      lambda k: _multi_dof(k, with_velocity=k % 4 != 0, with_acceleration=False))  # fmt: skip
    log = mcap_ros2.read(path)
    assert log.reference.acceleration is None
    _, v, _ = _truth()
    want = np.where((np.arange(N) % 4 != 0)[:, None], v, 0.0)
    np.testing.assert_array_equal(log.reference.velocity, want)
    assert "10 of 40 reference message(s) on '/cf/setpoint' carry no velocity: held as zero feed-forward" in log.warnings


def _position_target(k):
    p, v, a = _truth()
    mask = 8 | 16 | 32 if k >= N // 2 else 0  # second half: velocity ignored
    mask |= 64 | 128 | 256
    return {"header": _header(k), "coordinate_frame": 1, "type_mask": mask, "position": _xyz(p[k]), "velocity": _xyz(v[k]),
            "acceleration_or_force": _xyz(a[k]), "yaw": 0.0, "yaw_rate": 0.0}  # fmt: skip


def test_mavros_position_target_honours_the_type_mask(tmp_path):
    log = mcap_ros2.read(_peer_mcap(tmp_path / "t.mcap", rosmsg.POSITION_TARGET, _position_target))
    p, v, _ = _truth()
    np.testing.assert_array_equal(log.reference.position, p)
    np.testing.assert_array_equal(log.reference.velocity[: N // 2], v[: N // 2])
    np.testing.assert_array_equal(log.reference.velocity[N // 2 :], 0.0)
    assert log.reference.acceleration is None  # ignored everywhere


def _odometry(k, child="cf_body"):
    p, v, _ = _truth()
    yaw = np.pi / 2  # body x = world y
    return {
        "header": _header(k), "child_frame_id": child,
        "pose": {"pose": {"position": _xyz(p[k]), "orientation": {"x": 0.0, "y": 0.0, "z": np.sin(yaw / 2), "w": np.cos(yaw / 2)}},
                 "covariance": [0.0] * 36},
        "twist": {"twist": {"linear": _xyz(v[k]), "angular": _xyz((0, 0, 0))}, "covariance": [0.0] * 36},
    }  # fmt: skip


def test_odometry_reference_must_be_named_and_its_twist_goes_to_the_header_frame(tmp_path):
    path = _peer_mcap(tmp_path / "t.mcap", rosmsg.ODOMETRY, _odometry, ref_topic="/cf/desired_odom")
    with pytest.raises(LogFormatError, match="no reference topic"):
        mcap_ros2.read(path, pose_topic="/cf/position")
    log = mcap_ros2.read(path, pose_topic="/cf/position", ref_topic="/cf/desired_odom")
    _, v, _ = _truth()
    body_to_world = np.column_stack([-v[:, 1], v[:, 0], v[:, 2]])  # yaw +90 degrees
    np.testing.assert_allclose(log.reference.velocity, body_to_world, atol=1e-12)
    same_frame = _peer_mcap(tmp_path / "w.mcap", rosmsg.ODOMETRY, lambda k: _odometry(k, child="world"), ref_topic="/odom_ref")
    np.testing.assert_array_equal(mcap_ros2.read(same_frame, pose_topic="/cf/position", ref_topic="/odom_ref").reference.velocity, v)


def _px4(k):
    p, v, a = _truth()
    nan_v = [float("nan")] * 3 if k == 3 else list(map(float, v[k]))
    return {"timestamp": 17 * k, "position": list(map(float, p[k])), "velocity": nan_v, "acceleration": list(map(float, a[k])),
            "jerk": [0.0] * 3, "yaw": 0.0, "yawspeed": 0.0}  # fmt: skip


def test_px4_trajectory_setpoint_from_its_embedded_definition_is_ned(tmp_path):
    log = mcap_ros2.read(_peer_mcap(tmp_path / "t.mcap", rosmsg.TRAJECTORY_SETPOINT, _px4, ref_topic="/fmu/in/trajectory_setpoint"))
    p, v, a = _truth()
    assert log.reference.frame == "ned" and log.frame == "enu"
    np.testing.assert_allclose(log.reference.position, p, rtol=1e-6)  # float32 on the wire
    want = v.copy()
    want[3] = 0.0  # NaN: uncontrolled, no feed-forward
    np.testing.assert_allclose(log.reference.velocity, want, rtol=1e-6)
    np.testing.assert_allclose(log.reference.acceleration, a, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(log.reference.t_ns, T0 + np.arange(N) * PERIOD + 7)  # no header: log time


_CUSTOM = "std_msgs/Header header\ngeometry_msgs/Point goal\nfloat64 vx\nfloat64 vy\nfloat64 vz\n" + "".join(
    part for part in rosmsg.MSG_DEFINITIONS[rosmsg.POINT_STAMPED].split("\n", 2)[2:]
)


def _custom(k):
    p, v, _ = _truth()
    return {"header": _header(k), "goal": _xyz(p[k]), "vx": float(v[k, 0]), "vy": float(v[k, 1]), "vz": float(v[k, 2])}


def test_any_embedded_type_with_field_paths(tmp_path):
    path = _peer_mcap(tmp_path / "t.mcap", "my_msgs/msg/Goal", _custom, definition=_CUSTOM, ref_topic="/goal")
    with pytest.raises(LogFormatError, match="cannot carry the reference"):
        mcap_ros2.read(path, ref_topic="/goal")
    with pytest.raises(ParameterError, match="^ref_velocity_field: needs ref_topic naming the topic it applies to$"):
        mcap_ros2.read(path, ref_velocity_field="vx,vy,vz")
    log = mcap_ros2.read(path, ref_topic="/goal", ref_field="goal", ref_velocity_field="vx,vy,vz")
    p, v, _ = _truth()
    np.testing.assert_array_equal(log.reference.position, p)
    np.testing.assert_array_equal(log.reference.velocity, v)
    with pytest.raises(LogFormatError, match=r"has no x, y, z field at 'twist' \(ref_velocity_field\)$"):
        mcap_ros2.read(path, ref_topic="/goal", ref_field="goal", ref_velocity_field="twist")


def test_bag2_with_an_embedded_px4_definition(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(rosmsg.MSG_DEFINITIONS[rosmsg.TRAJECTORY_SETPOINT], rosmsg.TRAJECTORY_SETPOINT))
    T = store.types
    p, v, a = _truth()
    with Writer(tmp_path / "bag", version=9) as w:
        pose = w.add_connection("/cf/position", rosmsg.POINT_STAMPED, typestore=store)
        ref = w.add_connection("/fmu/in/trajectory_setpoint", rosmsg.TRAJECTORY_SETPOINT, typestore=store)
        for k in range(N):
            t = T0 + k * PERIOD
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="world")
            msg = T[rosmsg.POINT_STAMPED](header=hdr, point=T["geometry_msgs/msg/Point"](x=0.01 * k, y=0.0, z=1.0))
            w.write(pose, t + 5, store.serialize_cdr(msg, rosmsg.POINT_STAMPED))
            sp = T[rosmsg.TRAJECTORY_SETPOINT](
                timestamp=k, position=p[k].astype(np.float32), velocity=v[k].astype(np.float32),
                acceleration=a[k].astype(np.float32), jerk=np.zeros(3, np.float32), yaw=0.0, yawspeed=0.0,
            )  # fmt: skip
            w.write(ref, t + 7, store.serialize_cdr(sp, rosmsg.TRAJECTORY_SETPOINT))
    log = rosbag2.read(tmp_path / "bag")
    assert log.reference.type_name == rosmsg.TRAJECTORY_SETPOINT and log.reference.frame == "ned"
    np.testing.assert_allclose(log.reference.velocity, v, rtol=1e-6)
    assert np.isnan(log.pose.quaternion).all()


@pytest.mark.parametrize(
    "path, want",
    [
        ("goal", (1.0, 2.0, 3.0)),
        ("points.0.velocities.0.linear", (4.0, 5.0, 6.0)),
        ("arr", (7.0, 8.0, 9.0)),
        ("vx,vy,vz", (10.0, 11.0, 12.0)),
        ("nested.vx,vy,vz", (13.0, 14.0, 15.0)),
    ],
)
def test_field_path_forms(path, want):
    msg = {
        "goal": {"x": 1, "y": 2, "z": 3},
        "points": [{"velocities": [{"linear": {"x": 4, "y": 5, "z": 6}}]}],
        "arr": [7, 8, 9],
        "vx": 10, "vy": 11, "vz": 12,
        "nested": {"vx": 13, "vy": 14, "vz": 15},
    }  # fmt: skip
    assert setpoint.vector(msg, path) == want


def test_carries_by_type():
    assert setpoint.carries("geometry_msgs/PointStamped") == ("position",)
    assert setpoint.carries(rosmsg.MULTI_DOF_TRAJECTORY) == ("position", "velocity", "acceleration")
    assert setpoint.carries("nav_msgs/Odometry") == ("position", "velocity")


def test_humble_bag_without_definitions_still_reads_mavros_position_targets(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from sysid.data.logs import rosbags_common

    store = get_typestore(Stores.ROS2_HUMBLE)
    rosbags_common.register_extra_types(store)  # what a mavros installation provides
    T = store.types
    p, v, _ = _truth()
    with Writer(tmp_path / "bag", version=9) as w:
        pose = w.add_connection("/mavros/local_position/pose", rosmsg.POSE_STAMPED, typestore=store)
        ref = w.add_connection("/mavros/setpoint_raw/local", rosmsg.POSITION_TARGET, typestore=store)
        for k in range(N):
            t = T0 + k * PERIOD
            hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9), frame_id="map")
            q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
            msg = T[rosmsg.POSE_STAMPED](header=hdr, pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.01 * k, y=0.0, z=1.0), orientation=q))  # fmt: skip
            w.write(pose, t + 5, store.serialize_cdr(msg, rosmsg.POSE_STAMPED))
            V = T["geometry_msgs/msg/Vector3"]
            sp = T[rosmsg.POSITION_TARGET](
                header=hdr, coordinate_frame=1, type_mask=64 | 128 | 256 | 1024 | 2048,
                position=T["geometry_msgs/msg/Point"](x=p[k, 0], y=p[k, 1], z=p[k, 2]), velocity=V(x=v[k, 0], y=v[k, 1], z=v[k, 2]),
                acceleration_or_force=V(x=0.0, y=0.0, z=0.0), yaw=0.0, yaw_rate=0.0,
            )  # fmt: skip
            w.write(ref, t + 7, store.serialize_cdr(sp, rosmsg.POSITION_TARGET))
    rosbag2_writer.strip_type_definitions(tmp_path / "bag")
    log = rosbag2.read(tmp_path / "bag")
    assert log.reference.source == "/mavros/setpoint_raw/local"
    np.testing.assert_array_equal(log.reference.position, p)
    np.testing.assert_array_equal(log.reference.velocity, v)
    assert log.reference.acceleration is None
