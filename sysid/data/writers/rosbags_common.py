"""The messages of a ROS 1 or ROS 2 bag of a flight (:mod:`sysid.data.writers.rosbag1`,
:mod:`sysid.data.writers.rosbag2`), built with rosbags' typestores.

Written bags (ROS REP-103 world frame ``enu``) hold

``/mocap/drone/pose``  the pose, ``geometry_msgs/PoseStamped`` (or
                       ``TransformStamped``, ``nav_msgs/Odometry``, and in ROS 2
                       ``mocap4r2_msgs/RigidBodies``; ``PointStamped`` for a
                       position-only flight), one message per tracked frame
                       (none for occluded frames);
``/reference``         ``geometry_msgs/PointStamped``, one per publication
                       (``trajectory_msgs/MultiDOFJointTrajectory`` when the flight
                       carries a reference velocity: its first point holds the
                       position, velocity and, if any, acceleration);
``/status``            ``std_msgs/String`` at 1 Hz, a distractor.

Header stamps are the flight's times; the bag (log) time is the header stamp
plus a fixed transport delay of :data:`TRANSPORT_DELAY_NS`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid.errors import InputError
from sysid.data.frames import position_from_paper, quaternion_from_paper
from sysid.data.logs import rosmsg
from sysid.data.logs.rosbags_common import FRAME

TRANSPORT_DELAY_NS = 2_000_000
"""Bag time minus header stamp of every written message [ns]."""
POSE_TOPIC = "/mocap/drone/pose"
REF_TOPIC = "/reference"
STATUS_TOPIC = "/status"
WORLD_FRAME_ID = "world"
BODY_FRAME_ID = "drone"
POSE_TYPE_NAMES: dict[str, str] = {
    "PoseStamped": rosmsg.POSE_STAMPED,
    "TransformStamped": rosmsg.TRANSFORM_STAMPED,
    "Odometry": rosmsg.ODOMETRY,
    "RigidBodies": rosmsg.RIGID_BODIES,
    "PointStamped": rosmsg.POINT_STAMPED,
    "Vector3Stamped": rosmsg.VECTOR3_STAMPED,
    "TFMessage": rosmsg.TF_MESSAGE,
    "PoseArray": rosmsg.POSE_ARRAY,
    "PoseWithCovarianceStamped": rosmsg.POSE_WITH_COVARIANCE_STAMPED,
    "NamedPoseArray": rosmsg.NAMED_POSE_ARRAY,
}
"""Writer option ``pose_type`` -> ROS 2 message type name."""


@dataclass(frozen=True)
class OutMessage:
    """One message to write: topic, ROS 2 type name, bag time [ns], message object."""

    topic: str
    msgtype: str
    log_ns: int
    msg: object


#: The zero covariance of every Odometry message (shared, read-only: messages only serialize it).
_ZEROS36 = np.zeros(36, dtype=np.float64)
_ZEROS36.flags.writeable = False


def _time(T, ns: int):
    ns = int(ns)
    return T(sec=ns // 10**9, nanosec=ns % 10**9)


def _pose_message(T, pose_type: str, hdr, ns: int, k: int, pos_k, quat_k, extra_bodies: bool, ros1: bool):
    """The pose message of frame ``k`` (time ``ns``) of type ``pose_type`` (:data:`POSE_TYPE_NAMES`):
    header ``hdr``, position ``pos_k`` (3,) and orientation ``quat_k`` (4,, x y z w) in the bag's frame."""
    msgtype = POSE_TYPE_NAMES[pose_type]
    Pose = T["geometry_msgs/msg/Pose"]
    p = T["geometry_msgs/msg/Point"](x=float(pos_k[0]), y=float(pos_k[1]), z=float(pos_k[2]))
    q = T["geometry_msgs/msg/Quaternion"](x=float(quat_k[0]), y=float(quat_k[1]), z=float(quat_k[2]),
                                          w=float(quat_k[3]))
    if pose_type == "PoseStamped":
        return T[msgtype](header=hdr, pose=Pose(position=p, orientation=q))
    elif pose_type == "PointStamped":
        return T[msgtype](header=hdr, point=p)
    elif pose_type == "Vector3Stamped":
        return T[msgtype](header=hdr, vector=T["geometry_msgs/msg/Vector3"](x=p.x, y=p.y, z=p.z))
    elif pose_type == "TransformStamped":
        V = T["geometry_msgs/msg/Vector3"]
        tf = T["geometry_msgs/msg/Transform"](translation=V(x=p.x, y=p.y, z=p.z), rotation=q)
        return T[msgtype](header=hdr, child_frame_id=BODY_FRAME_ID, transform=tf)
    elif pose_type == "Odometry":
        V = T["geometry_msgs/msg/Vector3"]
        twist = T["geometry_msgs/msg/Twist"](linear=V(x=0.0, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0))
        return T[msgtype](
            header=hdr,
            child_frame_id=BODY_FRAME_ID,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=Pose(position=p, orientation=q), covariance=_ZEROS36),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=_ZEROS36),
        )
    elif pose_type == "RigidBodies":
        body = T["mocap4r2_msgs/msg/RigidBody"](
            rigid_body_name=BODY_FRAME_ID, markers=[], pose=Pose(position=p, orientation=q)
        )
        return T[msgtype](header=hdr, frame_number=int(k), rigidbodies=[body])
    else:
        return _generic_pose_message(T, msgtype, hdr, ns, pos_k, quat_k, extra_bodies, ros1)


def flight_messages(
    flight,
    typestore,
    *,
    ros1: bool,
    pose_type: str | None = None,
    pose_topic: str | None = None,
    ref_topic: str = REF_TOPIC,
    status: bool = True,
    extra_bodies: bool = True,
) -> list[OutMessage]:
    """The messages of a bag of ``flight``, sorted by bag time.

    Parameters
    ----------
    flight : sysid.sim.Flight (paper frame); written in ``enu``
    typestore : rosbags Typestore providing the message classes
    ros1 : bool, whether headers carry a ``seq`` field (ROS 1)
    pose_type : {'PoseStamped', 'TransformStamped', 'Odometry', 'RigidBodies', 'PointStamped', 'Vector3Stamped',
        'TFMessage', 'PoseArray', 'PoseWithCovarianceStamped', 'NamedPoseArray'}
        default ``PoseStamped``, or ``PointStamped`` for a position-only flight
        (``flight.has_orientation`` False; types with an orientation are refused then).
        ``TFMessage`` writes the tree of :func:`sysid.data.writers.mcap.scene` on ``/tf`` (child
        frames ``drone``, ``wand``, ``drone/camera``) and one ``/tf_static`` message;
        ``NamedPoseArray`` (motion_capture_tracking) holds ``drone`` and ``wand``
    pose_topic, ref_topic : str, topic names (pose: default ``/tf`` for TF, else ``/mocap/drone/pose``)
    status : bool, add the 1 Hz ``/status`` distractor
    extra_bodies : bool, write the distractor bodies of ``TFMessage`` and ``NamedPoseArray``

    The reference is ``PointStamped``, or ``MultiDOFJointTrajectory`` when the flight
    carries a reference velocity (``flight.ref_velocity``).
    """
    if pose_type is None:
        pose_type = "PoseStamped" if flight.has_orientation else "PointStamped"
    if pose_topic is None:
        pose_topic = "/tf" if pose_type == "TFMessage" else POSE_TOPIC
    if pose_type not in POSE_TYPE_NAMES or (ros1 and pose_type == "RigidBodies"):
        allowed = [k for k in POSE_TYPE_NAMES if not (ros1 and k == "RigidBodies")]
        raise InputError("pose_type", f"{pose_type!r}; expected one of {', '.join(allowed)}")
    if not flight.has_orientation and rosmsg.has_orientation(POSE_TYPE_NAMES[pose_type]):
        raise InputError("pose_type", f"{pose_type!r} carries an orientation, the flight has none; use PointStamped")
    T = typestore.types
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    Point = T["geometry_msgs/msg/Point"]
    seq = {"pose": 0, "ref": 0, "status": 0}

    def header(ns: int, key: str, frame_id: str = WORLD_FRAME_ID):
        if ros1:
            seq[key] += 1
            return Header(seq=seq[key] - 1, stamp=_time(Time, ns), frame_id=frame_id)
        return Header(stamp=_time(Time, ns), frame_id=frame_id)

    t_ns = np.asarray(flight.t_ns, dtype=np.int64)
    pos = position_from_paper(FRAME, flight.position)
    tracked = np.all(np.isfinite(pos), axis=1)
    if flight.has_orientation:
        quat = quaternion_from_paper(FRAME, flight.quaternion)
        tracked &= np.all(np.isfinite(quat), axis=1)
    else:
        quat = np.zeros((pos.shape[0], 4))
    msgtype = POSE_TYPE_NAMES[pose_type]
    out: list[tuple[int, int, OutMessage]] = []
    for k in np.flatnonzero(tracked):
        ns = int(t_ns[k])
        msg = _pose_message(T, pose_type, header(ns, "pose"), ns, int(k), pos[k], quat[k], extra_bodies, ros1)
        out.append((ns + TRANSPORT_DELAY_NS, 0, OutMessage(pose_topic, msgtype, ns + TRANSPORT_DELAY_NS, msg)))

    ref = position_from_paper(FRAME, flight.ref_position)
    ref_v, ref_a = (None if x is None else position_from_paper(FRAME, x) for x in (flight.ref_velocity, flight.ref_acceleration))
    PointStamped = T[rosmsg.POINT_STAMPED]
    ref_type = rosmsg.POINT_STAMPED if ref_v is None else rosmsg.MULTI_DOF_TRAJECTORY
    for k, ns in enumerate(np.asarray(flight.ref_t_ns, dtype=np.int64).tolist()):
        p = Point(x=float(ref[k, 0]), y=float(ref[k, 1]), z=float(ref[k, 2]))
        if ref_v is None:
            msg = PointStamped(header=header(ns, "ref"), point=p)
        else:
            msg = _trajectory_point(T, header(ns, "ref"), p, ref_v[k], None if ref_a is None else ref_a[k])
        out.append((ns + TRANSPORT_DELAY_NS, 1, OutMessage(ref_topic, ref_type, ns + TRANSPORT_DELAY_NS, msg)))

    if pose_type == "TFMessage" and status and np.any(tracked):
        ns = int(t_ns[np.flatnonzero(tracked)[0]])
        msg = _tf_message(T, [(BODY_FRAME_ID, "drone/imu", (0.0, 0.0, 0.01), (0.0, 0.0, 0.0, 1.0))], ns, ros1)
        out.append((ns + TRANSPORT_DELAY_NS, 3, OutMessage(rosmsg.TF_STATIC_TOPIC, msgtype, ns + TRANSPORT_DELAY_NS, msg)))

    if status and t_ns.size:
        String = T[rosmsg.STRING]
        for k, ns in enumerate(range(int(t_ns[0]), int(t_ns[-1]) + 1, 10**9)):
            msg = String(data=f"flying {k}")
            out.append((ns + TRANSPORT_DELAY_NS, 2, OutMessage(STATUS_TOPIC, rosmsg.STRING, ns + TRANSPORT_DELAY_NS, msg)))
    out.sort(key=lambda item: (item[0], item[1]))
    return [m for *_, m in out]


def _pose_obj(T, p, q):
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
        orientation=T["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )


def _tf_message(T, tree, ns: int, ros1: bool):
    """A ``TFMessage`` of transforms ``(parent, child, p (3,), q (4,))`` stamped ``ns``."""
    V = T["geometry_msgs/msg/Vector3"]
    Q = T["geometry_msgs/msg/Quaternion"]
    Time = T["builtin_interfaces/msg/Time"]
    Header = T["std_msgs/msg/Header"]
    transforms = []
    for parent, child, p, q in tree:
        hdr = Header(seq=0, stamp=_time(Time, ns), frame_id=parent) if ros1 else Header(stamp=_time(Time, ns), frame_id=parent)
        tf = T["geometry_msgs/msg/Transform"](
            translation=V(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            rotation=Q(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        )
        transforms.append(T[rosmsg.TRANSFORM_STAMPED](header=hdr, child_frame_id=child, transform=tf))
    return T[rosmsg.TF_MESSAGE](transforms=transforms)


def _generic_pose_message(T, msgtype, header, ns, p, q, extra_bodies, ros1):
    """A TF / PoseArray / PoseWithCovarianceStamped / NamedPoseArray message of pose ``p``, ``q``."""
    from sysid.data.writers.mcap import scene

    wand_p = position_from_paper(FRAME, np.array([[0.5, -0.5, 0.0]]))[0]
    wand_q = (0.0, 0.0, 0.0, 1.0)
    if msgtype == rosmsg.TF_MESSAGE:
        return _tf_message(T, scene(np.array([ns]), [p], [q], FRAME, extra_bodies)[0], ns, ros1)
    if msgtype == rosmsg.POSE_ARRAY:
        return T[msgtype](header=header, poses=[_pose_obj(T, p, q)])
    if msgtype == rosmsg.POSE_WITH_COVARIANCE_STAMPED:
        cov = np.diag([1e-6] * 3 + [1e-4] * 3).ravel()
        return T[msgtype](header=header, pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=_pose_obj(T, p, q), covariance=cov))
    named = T["motion_capture_tracking_interfaces/msg/NamedPose"]
    bodies = [named(name=BODY_FRAME_ID, pose=_pose_obj(T, p, q))]
    if extra_bodies:
        bodies.append(named(name="wand", pose=_pose_obj(T, wand_p, wand_q)))
    return T[msgtype](header=header, poses=bodies)


def _trajectory_point(T, header, p, v, a):
    """A ``MultiDOFJointTrajectory`` of one point: position ``p``, velocity ``v`` (3,) [, acceleration ``a``]."""
    V = T["geometry_msgs/msg/Vector3"]
    Twist = T["geometry_msgs/msg/Twist"]
    zero = V(x=0.0, y=0.0, z=0.0)

    def twist(x):
        return Twist(linear=V(x=float(x[0]), y=float(x[1]), z=float(x[2])), angular=zero)

    tf = T["geometry_msgs/msg/Transform"](
        translation=V(x=p.x, y=p.y, z=p.z), rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    )
    duration = T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0)
    point = T["trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"](
        transforms=[tf], velocities=[twist(v)], accelerations=[] if a is None else [twist(a)], time_from_start=duration
    )
    return T[rosmsg.MULTI_DOF_TRAJECTORY](header=header, joint_names=[BODY_FRAME_ID], points=[point])
