"""MCAP logs of ROS 2 CDR messages (profile ``ros2``) of a flight, as
:mod:`sysid.data.logs.mcap_ros2` reads them.

The messages are serialized here (:mod:`sysid.data.logs.cdr`); the topics and the
deterministic file writing are those of :mod:`sysid.data.writers.mcap`, shared with the
JSON flavour (:mod:`sysid.data.writers.mcap_json`).  Written files are deterministic: no
wall-clock time anywhere, a fixed library string, fixed chunking and compression.
"""

from __future__ import annotations

import os

import numpy as np

from sysid.data.logs import cdr, rosmsg
from sysid.data.logs.mcap_ros2 import FORMAT
from sysid.data.logs.registry import DEFAULT_FRAME
from sysid.data.writers import mcap
from sysid.data.writers.mcap import BODY_NAME, FRAME_ID, SECOND_BODY, STATIC_CHILD, scene_columns, second_body


def _cdr_multi_dof(t: np.ndarray, p: np.ndarray, v, a) -> list:
    """Serialized ``MultiDOFJointTrajectory`` messages: one point each (position [, velocity] [, acceleration])."""
    w = cdr.CdrBatch(t.size).stamp(t).string(FRAME_ID).uint32(1).string(BODY_NAME).uint32(1)
    w.uint32(1).float64(p, 0.0, 0.0, 0.0, 1.0)
    for x in (v, a):
        if x is None:
            w.uint32(0)
        else:
            w.uint32(1).float64(x, 0.0, 0.0, 0.0)
    return w.int32(0).uint32(0).getvalue()


def _cdr_pose(type_name: str, t: np.ndarray, p: np.ndarray, q: np.ndarray, frame: str) -> list:
    """Serialized pose messages of ``type_name`` (list of bytes)."""
    if type_name == rosmsg.RIGID_BODIES:
        wp, wq = second_body(t.size, frame)
        w = cdr.CdrBatch(t.size).stamp(t).string(FRAME_ID).uint32(np.arange(t.size)).uint32(2)
        for name, pk, qk in ((BODY_NAME, p, q), (SECOND_BODY, wp, wq)):
            w.string(name).uint32(0).float64(pk, qk)
        return w.getvalue()
    if type_name in rosmsg.POSITION_ONLY_TYPES:
        values = p
    elif type_name == rosmsg.ODOMETRY:
        cov = np.diag([1e-6] * 3 + [1e-4] * 3).ravel()
        values = np.hstack([p, q, np.tile(cov, (t.size, 1)), np.zeros((t.size, 6 + 36))])
    else:
        values = np.hstack([p, q])
    rows = cdr.encode(type_name, t, values, frame_id=FRAME_ID, child_frame_id=BODY_NAME)
    return [r.tobytes() for r in rows]


GENERIC_POSE_TYPES = (rosmsg.TF_MESSAGE, rosmsg.POSE_ARRAY, rosmsg.POSE_WITH_COVARIANCE_STAMPED, rosmsg.NAMED_POSE_ARRAY)
"""Pose types the writers can write that readers decode message by message."""


def _cdr_generic_pose(type_name: str, t: np.ndarray, p: np.ndarray, q: np.ndarray, frame: str,
                      extra_bodies: bool) -> list:
    """Serialized TF / PoseArray / PoseWithCovarianceStamped / NamedPoseArray messages (every message of a
    batch has one structure: the same frames, bodies and names)."""
    wp, wq = second_body(t.size, frame)
    w = cdr.CdrBatch(t.size)
    if type_name == rosmsg.TF_MESSAGE:
        tree = scene_columns(p, q, frame, extra_bodies)
        w.uint32(len(tree))
        for parent, child, pk, qk in tree:
            w.stamp(t).string(parent).string(child).float64(pk, qk)
        return w.getvalue()
    cov = np.diag([1e-6] * 3 + [1e-4] * 3).ravel()
    w.stamp(t).string(FRAME_ID)
    if type_name == rosmsg.POSE_WITH_COVARIANCE_STAMPED:
        w.float64(p, q, *cov)
    elif type_name == rosmsg.POSE_ARRAY:
        w.uint32(1).float64(p, q)
    else:  # NamedPoseArray
        bodies = [(BODY_NAME, p, q)] + ([(SECOND_BODY, wp, wq)] if extra_bodies else [])
        w.uint32(len(bodies))
        for name, pk, qk in bodies:
            w.string(name).float64(pk, qk)
    return w.getvalue()


def _cdr_static(t: np.ndarray) -> list:
    w = cdr.CdrWriter().uint32(1).stamp(t[0]).string(BODY_NAME).string(STATIC_CHILD)
    return [w.float64(0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 1.0).getvalue()]


def _cdr_status(t: np.ndarray) -> list:
    return [cdr.CdrWriter().string(f"mode=position armed=true t={k}s").getvalue() for k in range(t.size)]


def _cdr_encode(type_name, t, p, q, v, a, frame, extra_bodies=True):
    if type_name == rosmsg.STRING:
        return _cdr_status(t)
    if type_name in GENERIC_POSE_TYPES:
        return _cdr_generic_pose(type_name, t, p, q, frame, extra_bodies)
    if type_name == rosmsg.MULTI_DOF_TRAJECTORY:
        return _cdr_multi_dof(t, p, v, a)
    return _cdr_pose(type_name, t, p, q, frame)


def write(
    flight,
    path: str | os.PathLike,
    *,
    frame: str = DEFAULT_FRAME[FORMAT],
    pose_topic: str | None = None,
    ref_topic: str = "/reference",
    pose_type: str | None = None,
    ref_type: str | None = None,
    extra_topics: bool = True,
    extra_bodies: bool = True,
    metadata: dict | None = None,
) -> None:
    """Write ``flight`` as an MCAP file of ROS 2 CDR messages (atomic, deterministic).

    Parameters
    ----------
    flight : sysid.sim.Flight, paper frame (z down)
    path : path of the ``.mcap`` file to create (replaced only once complete)
    frame : str, frame the positions are written in (ROS REP-103: ``enu``)
    pose_topic, ref_topic : str, topic names (pose: default ``/tf`` for TF, else ``/mocap/drone/pose``)
    pose_type : str, one of :data:`rosmsg.POSE_TYPES`; ``RigidBodies`` carries bodies
        ``drone`` (the flight) and ``wand`` (static); default :func:`mcap.default_types`
        (``PoseStamped``, or ``PointStamped`` for a position-only flight).  ``TFMessage``
        writes the tree of :func:`scene` (child frames ``drone``, ``wand``, ``drone/camera``)
        and, with ``extra_topics``, one ``/tf_static`` message; ``NamedPoseArray`` holds
        ``drone`` and ``wand``; ``PoseArray`` the flight's pose alone
    ref_type : str, one of :data:`mcap.WRITTEN_REFERENCE_TYPES`; default ``PointStamped``, or
        ``MultiDOFJointTrajectory`` (first point: position, velocity [, acceleration])
        when the flight carries a reference velocity
    extra_topics : bool, add a 1 Hz ``/status`` (``std_msgs/msg/String``) distractor
    extra_bodies : bool, write the distractor bodies of ``TFMessage`` and ``NamedPoseArray``
        (False: the flight's body alone)
    metadata : dict ``{name: {key: value}}``, more metadata records (values as strings) after
        the writer's ``sysid`` record

    Pose messages are stamped at ``flight.t_ns`` (occluded frames are not
    published) and logged :data:`mcap.TRANSPORT_DELAY_NS` later, in the flight's
    order (log times never decrease, so backwards stamps stay in the header);
    references likewise at ``flight.ref_t_ns``.
    """
    streams = mcap.outgoing(
        flight, frame, pose_topic, ref_topic, pose_type, ref_type, extra_topics,
        lambda ty, t, p, q, v, a: _cdr_encode(ty, t, p, q, v, a, frame, extra_bodies), _cdr_static,
    )
    mcap.write_streams(
        path, streams, profile="ros2", schema_encoding="ros2msg", message_encoding="cdr",
        schema_text=lambda ty: rosmsg.MSG_DEFINITIONS[ty].encode(), frame=frame, writer_name=__name__,
        metadata=metadata,
    )
