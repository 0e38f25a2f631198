"""ROS message knowledge shared by the MCAP and bag readers.

What lives here: the ROS 2 message definition texts the writers embed as
schemas, which message types can carry the pose and the reference, the type-name
normaliser (ROS 1 ``geometry_msgs/PoseStamped`` and ROS 2
``geometry_msgs/msg/PoseStamped`` are the same type), the topic-picking rule
every reader applies, and the choice between header stamps and log times.
"""

from __future__ import annotations

import os
import re
from dataclasses import replace

import numpy as np

from ..errors import InputError, LogFormatError
from .types import ChannelInfo

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
RIGID_BODIES = "mocap4r2_msgs/msg/RigidBodies"
STRING = "std_msgs/msg/String"

POSE_TYPES: tuple[str, ...] = (POSE_STAMPED, TRANSFORM_STAMPED, ODOMETRY, RIGID_BODIES)
"""Message types that can carry the measured pose (ROS 2 spelling)."""

REFERENCE_TYPES: tuple[str, ...] = (POINT_STAMPED, POSE_STAMPED)
"""Message types that can carry the commanded position reference (ROS 2 spelling)."""

TIME_SOURCES: tuple[str, ...] = ("header", "log")

_REFERENCE_HINT = re.compile(r"ref|setpoint|set_point|goal|target|command|cmd|desired", re.IGNORECASE)

# -- message definitions (ROS 2 .msg text, concatenated the way rosbag2 / mcap store them) --

_SEP = "=" * 80 + "\n"

_HEADER = """\
builtin_interfaces/Time stamp
string frame_id
"""
_TIME = """\
int32 sec
uint32 nanosec
"""
_POSE = """\
Point position
Quaternion orientation
"""
_POINT = """\
float64 x
float64 y
float64 z
"""
_QUATERNION = """\
float64 x 0
float64 y 0
float64 z 0
float64 w 1
"""
_VECTOR3 = _POINT
_TRANSFORM = """\
Vector3 translation
Quaternion rotation
"""
_POSE_COV = """\
Pose pose
float64[36] covariance
"""
_TWIST = """\
Vector3  linear
Vector3  angular
"""
_TWIST_COV = """\
Twist twist
float64[36] covariance
"""


def _defs(main: str, *deps: tuple[str, str]) -> str:
    return main + "".join(f"{_SEP}MSG: {name}\n{text}" for name, text in deps)


_STD_HEADER = ("std_msgs/Header", _HEADER)
_BUILTIN_TIME = ("builtin_interfaces/Time", _TIME)

MSG_DEFINITIONS: dict[str, str] = {
    POSE_STAMPED: _defs(
        "std_msgs/Header header\nPose pose\n",
        _STD_HEADER,
        _BUILTIN_TIME,
        ("geometry_msgs/Pose", _POSE),
        ("geometry_msgs/Point", _POINT),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
    POINT_STAMPED: _defs(
        "std_msgs/Header header\nPoint point\n",
        _STD_HEADER,
        _BUILTIN_TIME,
        ("geometry_msgs/Point", _POINT),
    ),
    TRANSFORM_STAMPED: _defs(
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n",
        _STD_HEADER,
        _BUILTIN_TIME,
        ("geometry_msgs/Transform", _TRANSFORM),
        ("geometry_msgs/Vector3", _VECTOR3),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
    ODOMETRY: _defs(
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        _STD_HEADER,
        _BUILTIN_TIME,
        ("geometry_msgs/PoseWithCovariance", _POSE_COV),
        ("geometry_msgs/Pose", _POSE),
        ("geometry_msgs/Point", _POINT),
        ("geometry_msgs/Quaternion", _QUATERNION),
        ("geometry_msgs/TwistWithCovariance", _TWIST_COV),
        ("geometry_msgs/Twist", _TWIST),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
    RIGID_BODIES: _defs(
        "std_msgs/Header header\nuint32 frame_number\nRigidBody[] rigidbodies\n",
        _STD_HEADER,
        _BUILTIN_TIME,
        ("mocap4r2_msgs/RigidBody", "string rigid_body_name\nMarker[] markers\ngeometry_msgs/Pose pose\n"),
        (
            "mocap4r2_msgs/Marker",
            "int8 USE_NAME=0\nint8 USE_INDEX=1\nint8 id_type\nint32 marker_index\n"
            "string marker_name\ngeometry_msgs/Point translation\n",
        ),
        ("geometry_msgs/Pose", _POSE),
        ("geometry_msgs/Point", _POINT),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
    STRING: "string data\n",
}
"""ROS 2 message definition text per type, as embedded in MCAP ``ros2msg`` schemas."""


def normalize_type(name: str) -> str:
    """ROS 2 spelling of a message type name.

    ``geometry_msgs/PoseStamped`` (ROS 1) and ``geometry_msgs/msg/PoseStamped``
    (ROS 2) both give ``geometry_msgs/msg/PoseStamped``; ``::`` (IDL) separators
    are accepted too.
    """
    parts = [p for p in str(name).strip().replace("::", "/").split("/") if p]
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return "/".join(parts)


def is_pose_type(name: str) -> bool:
    """Whether type ``name`` (either spelling) can carry the pose."""
    return normalize_type(name) in POSE_TYPES


def is_reference_type(name: str) -> bool:
    """Whether type ``name`` (either spelling) can carry the reference."""
    return normalize_type(name) in REFERENCE_TYPES


def _looks_like_reference(topic: str) -> bool:
    return bool(_REFERENCE_HINT.search(topic))


def _describe(channels: list[ChannelInfo]) -> str:
    if not channels:
        return "the log has no topics"
    return "topics: " + ", ".join(f"{c.name} ({c.type_name})" for c in channels)


def _check_named(path: str, channels: list[ChannelInfo], topic: str, flag: str, allowed: tuple[str, ...]) -> str:
    by_name = {c.name: c for c in channels}
    if topic not in by_name:
        raise LogFormatError(path, f"unknown topic {topic!r} given by {flag}; {_describe(channels)}")
    type_name = normalize_type(by_name[topic].type_name)
    if type_name not in allowed:
        role = "pose" if flag == "--pose-topic" else "reference"
        raise LogFormatError(
            path,
            f"topic {topic!r} given by {flag} has type {by_name[topic].type_name}, "
            f"which cannot carry the {role} (expected one of {', '.join(allowed)})",
        )
    return topic


def _choose(path: str, candidates: list[ChannelInfo], prefer_reference_names: bool, flag: str, role: str) -> str | None:
    """The single candidate, after the name preference; ``None`` if there is none."""
    if not candidates:
        return None
    if len(candidates) > 1:
        preferred = [c for c in candidates if _looks_like_reference(c.name) == prefer_reference_names]
        if preferred:
            candidates = preferred
    if len(candidates) > 1:
        names = ", ".join(c.name for c in candidates)
        raise LogFormatError(path, f"ambiguous {role} topic: {names} could all be the {role}; pass {flag}")
    return candidates[0].name


def pick_channels(
    path: str | os.PathLike,
    channels: list[ChannelInfo],
    pose_topic: str | None = None,
    ref_topic: str | None = None,
) -> tuple[str, str]:
    """Choose the pose and the reference topic of a log.

    Rule: a topic named by the user must exist and have a suitable type.
    Otherwise the pose is the one topic of a pose type (topics whose names look
    like a reference -- ``ref``, ``setpoint``, ``goal``, ``target``, ``cmd`` --
    are passed over when another candidate exists), and the reference is the one
    remaining topic of a reference type (names that look like a reference
    preferred).  Anything else is an error that says which flag to pass.

    Parameters
    ----------
    path : str or path-like, the log (named in error messages)
    channels : list of ChannelInfo, every topic of the log (``type_name`` in either spelling)
    pose_topic, ref_topic : str, optional, the user's ``--pose-topic`` / ``--ref-topic``

    Returns
    -------
    (pose_name, ref_name) : tuple of str

    Raises
    ------
    LogFormatError
        Unknown topic, wrong message type, no candidate, or an ambiguous choice.
    """
    path = str(path)
    channels = list(channels)
    if pose_topic is not None:
        pose = _check_named(path, channels, pose_topic, "--pose-topic", POSE_TYPES)
    else:
        cands = [c for c in channels if is_pose_type(c.type_name) and c.name != ref_topic and c.count > 0]
        pose = _choose(path, cands, False, "--pose-topic", "pose")
        if pose is None:
            raise LogFormatError(
                path,
                f"no pose topic (expected a message of type {', '.join(POSE_TYPES)}); "
                f"{_describe(channels)}; pass --pose-topic",
            )
    if ref_topic is not None:
        ref = _check_named(path, channels, ref_topic, "--ref-topic", REFERENCE_TYPES)
        if ref == pose:
            raise LogFormatError(path, f"topic {ref!r} cannot be both the pose and the reference")
    else:
        cands = [c for c in channels if is_reference_type(c.type_name) and c.name != pose and c.count > 0]
        ref = _choose(path, cands, True, "--ref-topic", "reference")
        if ref is None:
            raise LogFormatError(
                path,
                f"no reference topic (expected a message of type {', '.join(REFERENCE_TYPES)} "
                f"besides the pose topic {pose!r}); {_describe(channels)}; pass --ref-topic",
            )
    return pose, ref


def roles(channels: list[ChannelInfo], pose_topic: str | None = None, ref_topic: str | None = None) -> list[ChannelInfo]:
    """``channels`` with ``role`` filled in as :func:`pick_channels` would pick (never raises).

    When the pose is ambiguous no role is assigned; when only the reference is
    missing or ambiguous, the pose still gets its role.
    """
    try:
        pose, ref = pick_channels("", channels, pose_topic, ref_topic)
    except LogFormatError:
        ref = None
        try:
            if pose_topic is not None:
                pose = _check_named("", channels, pose_topic, "--pose-topic", POSE_TYPES)
            else:
                cands = [c for c in channels if is_pose_type(c.type_name) and c.name != ref_topic and c.count > 0]
                pose = _choose("", cands, False, "--pose-topic", "pose")
        except LogFormatError:
            pose = None
    return [replace(c, role="pose" if c.name == pose else "reference" if c.name == ref else "") for c in channels]


def median_rate(t_ns: np.ndarray) -> float:
    """Median message rate [Hz] of timestamps ``t_ns`` (n,) int64 [ns]; NaN below 2 messages."""
    t = np.sort(np.asarray(t_ns, dtype=np.int64))
    if t.size < 2:
        return float("nan")
    dt = np.diff(t)
    dt = dt[dt > 0]
    if dt.size == 0:
        return float("nan")
    return float(1e9 / np.median(dt))


def stamp_or_logtime(header_ns: np.ndarray, log_ns: np.ndarray, time_source: str = "header") -> tuple[np.ndarray, str]:
    """Timestamps to use for a stream: header stamps or log (receive) times.

    Parameters
    ----------
    header_ns : ndarray (n,), int64, header stamps [ns] (0 where the publisher left them unset)
    log_ns : ndarray (n,), int64, log times [ns]
    time_source : {'header', 'log'}
        ``header`` (default) uses the header stamps, falling back to the log
        times when every stamp is zero; ``log`` always uses the log times.

    Returns
    -------
    (t_ns, source_used) : ndarray (n,) int64, and ``'header'`` or ``'log'``
    """
    if time_source not in TIME_SOURCES:
        raise InputError("--time-source", f"unknown time source {time_source!r}; expected one of {', '.join(TIME_SOURCES)}")
    header_ns = np.asarray(header_ns, dtype=np.int64)
    log_ns = np.asarray(log_ns, dtype=np.int64)
    if header_ns.shape != log_ns.shape:
        raise ValueError(f"header_ns {header_ns.shape} and log_ns {log_ns.shape} differ in shape")
    if time_source == "header" and (header_ns.size == 0 or np.any(header_ns != 0)):
        return header_ns, "header"
    return log_ns, "log"
