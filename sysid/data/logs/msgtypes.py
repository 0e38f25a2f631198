"""ROS message type names (ROS 2 spelling) and the normaliser of their spellings: below every
module that reads ROS messages (:mod:`sysid.data.logs.rosmsg`, :mod:`sysid.data.logs.setpoint`)."""

from __future__ import annotations

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
RIGID_BODIES = "mocap4r2_msgs/msg/RigidBodies"
MULTI_DOF_TRAJECTORY = "trajectory_msgs/msg/MultiDOFJointTrajectory"
POSITION_TARGET = "mavros_msgs/msg/PositionTarget"
TRAJECTORY_SETPOINT = "px4_msgs/msg/TrajectorySetpoint"
STRING = "std_msgs/msg/String"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
NAMED_POSE_ARRAY = "motion_capture_tracking_interfaces/msg/NamedPoseArray"


def normalize_type(name: str) -> str:
    """ROS 2 spelling of a message type name.

    ``geometry_msgs/PoseStamped`` (ROS 1) and ``geometry_msgs/msg/PoseStamped``
    (ROS 2) both give ``geometry_msgs/msg/PoseStamped``; ``::`` (IDL) separators
    are accepted too.
    """
    parts = [p for p in str(name).strip().replace("::", "/").split("/") if p]
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    name = "/".join(parts)
    return TF_MESSAGE if name == "tf/msg/tfMessage" else name
