"""MCAP logs with ROS 2 CDR messages (profile ``ros2``): writer and reader.

Reading is built for large logs: :mod:`sysid.data.logs.mcap_scan` streams the file
(salvaging a truncated recording) and gathers the messages of the wanted topics
into ``(n, length)`` byte matrices; the hot stamped types are then decoded in
bulk by :mod:`sysid.data.logs.cdr`, anything else (``mocap4r2_msgs/msg/RigidBodies``,
unusual layouts) by mcap-ros2-support's generic decoder.  JSON channels
(:mod:`sysid.data.logs.mcap_json`) share the same scan and the same ``read_mcap``.

Written files are deterministic: no wall-clock time anywhere, a fixed library
string, fixed chunking and compression.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sysid import __version__

from sysid.data import frames
from sysid.atomic import atomic_file
from sysid.errors import LogFormatError
from sysid.data.logs import cdr, posefield, rosmsg, setpoint, sideref, tf
from sysid.data.logs.mcap_scan import CHUNK_SIZE, CdrSink, Scan, _Scanner, scan
from sysid.data.logs.registry import DEFAULT_FRAME
from sysid.data.logs.types import ChannelInfo, PoseStream, RawLog, ReferenceStream

FORMAT = "mcap"
LIBRARY = f"sysid-geofence/{__version__}"
"""Library string written into the MCAP header (no version of the mcap package, no time)."""
TRANSPORT_DELAY_NS = 2_000_000
"""Log time minus header stamp of every written message [ns] (a fixed, deterministic delay)."""
FRAME_ID = "world"
BODY_NAME = "drone"
SECOND_BODY = "wand"
STATUS_TOPIC = "/status"
METADATA_NAME = "sysid"



# ======================================================================== writing
@dataclass(frozen=True)
class _Outgoing:
    """One topic to write: every message already serialized."""

    topic: str
    type_name: str
    log_ns: np.ndarray
    publish_ns: np.ndarray
    data: list


def _flight_streams(flight, frame: str):
    """Pose (valid frames only) and reference of ``flight`` in ``frame``: (t, p, q), (t, r, v, a).

    A position-only flight (no orientation) has every frame with a position valid
    and an all-NaN ``q``; ``v`` and ``a`` are None when the flight carries none.
    """
    p = frames.position_from_paper(frame, flight.position)
    valid = np.all(np.isfinite(p), axis=1)
    if flight.has_orientation:
        q = frames.quaternion_from_paper(frame, flight.quaternion)
        valid &= np.all(np.isfinite(q), axis=1)
    else:
        q = np.full((p.shape[0], 4), np.nan)
    t = np.asarray(flight.t_ns, dtype=np.int64)[valid]
    ref_t = np.asarray(flight.ref_t_ns, dtype=np.int64)
    ref = frames.position_from_paper(frame, flight.ref_position)
    v, a = (None if x is None else frames.position_from_paper(frame, x) for x in (flight.ref_velocity, flight.ref_acceleration))
    return (t, p[valid], q[valid]), (ref_t, ref, v, a)


def default_types(flight, pose_type: str | None, ref_type: str | None) -> tuple[str, str]:
    """Message types a writer uses for ``flight`` when not given.

    Pose: ``PoseStamped``, or ``PointStamped`` for a position-only flight.  Reference:
    ``PointStamped``, or ``MultiDOFJointTrajectory`` when the flight carries a reference
    velocity (trajectory setpoints).  A pose type with an orientation is refused for a
    position-only flight (ValueError).
    """
    if pose_type is None:
        pose_type = rosmsg.POSE_STAMPED if flight.has_orientation else rosmsg.POINT_STAMPED
    if ref_type is None:
        ref_type = rosmsg.POINT_STAMPED if flight.ref_velocity is None else rosmsg.MULTI_DOF_TRAJECTORY
    pose_type, ref_type = _check_types(pose_type, ref_type)
    if not flight.has_orientation and rosmsg.has_orientation(pose_type):
        raise ValueError(
            f"pose_type {pose_type!r} carries an orientation, the flight has none; "
            f"use one of {', '.join(rosmsg.POSITION_ONLY_TYPES)}"
        )
    return pose_type, ref_type


def _status_times(flight) -> np.ndarray:
    t = np.concatenate([np.asarray(flight.t_ns, np.int64), np.asarray(flight.ref_t_ns, np.int64)])
    if t.size == 0:
        return t
    return np.arange(t.min(), t.max() + 1, 1_000_000_000, dtype=np.int64)


def _second_body(n: int, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """A static wand lying on the floor (the distractor body of RigidBodies messages)."""
    p = frames.position_from_paper(frame, np.tile([0.5, -0.5, 0.0], (n, 1)))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return p, q


def _cdr_multi_dof(t: np.ndarray, p: np.ndarray, v, a) -> list:
    """Serialized ``MultiDOFJointTrajectory`` messages: one point each (position [, velocity] [, acceleration])."""
    out = []
    for k in range(t.size):
        w = cdr.CdrWriter().stamp(t[k]).string(FRAME_ID).uint32(1).string(BODY_NAME).uint32(1)
        w.uint32(1).float64(*p[k], 0.0, 0.0, 0.0, 1.0)
        for x in (v, a):
            if x is None:
                w.uint32(0)
            else:
                w.uint32(1).float64(*x[k], 0.0, 0.0, 0.0)
        out.append(w.int32(0).uint32(0).getvalue())
    return out


def _cdr_pose(type_name: str, t: np.ndarray, p: np.ndarray, q: np.ndarray, frame: str) -> list:
    """Serialized pose messages of ``type_name`` (list of bytes)."""
    if type_name == rosmsg.RIGID_BODIES:
        wp, wq = _second_body(t.size, frame)
        out = []
        for k in range(t.size):
            w = cdr.CdrWriter().stamp(t[k]).string(FRAME_ID).uint32(k).uint32(2)
            for name, pk, qk in ((BODY_NAME, p[k], q[k]), (SECOND_BODY, wp[k], wq[k])):
                w.string(name).uint32(0).float64(*pk, *qk)
            out.append(w.getvalue())
        return out
    if type_name in rosmsg.POSITION_ONLY_TYPES:
        values = p
    elif type_name == rosmsg.ODOMETRY:
        cov = np.diag([1e-6] * 3 + [1e-4] * 3).ravel()
        values = np.hstack([p, q, np.tile(cov, (t.size, 1)), np.zeros((t.size, 6 + 36))])
    else:
        values = np.hstack([p, q])
    rows = cdr.encode(type_name, t, values, frame_id=FRAME_ID, child_frame_id=BODY_NAME)
    return [r.tobytes() for r in rows]


CAMERA_FRAME = "drone/camera"
CAMERA_OFFSET = (0.05, 0.0, -0.02)
"""Child frame of the body (a camera mount) written on ``/tf``, and its offset [m]."""
STATIC_CHILD = "drone/imu"


def scene(t: np.ndarray, p: np.ndarray, q: np.ndarray, frame: str, extra_bodies: bool) -> list:
    """Per message, the ``(parent, child, position (3,), quaternion (4,))`` transforms of a written TF
    tree: ``world -> drone`` (the flight), and with ``extra_bodies`` ``world -> wand`` (static on the
    floor) and ``drone -> drone/camera`` (a fixed mount)."""
    wp, wq = _second_body(t.size, frame)
    ident = (0.0, 0.0, 0.0, 1.0)
    out = []
    for k in range(t.size):
        tr = [(FRAME_ID, BODY_NAME, p[k], q[k])]
        if extra_bodies:
            tr += [(FRAME_ID, SECOND_BODY, wp[k], wq[k]), (BODY_NAME, CAMERA_FRAME, CAMERA_OFFSET, ident)]
        out.append(tr)
    return out


def _cdr_generic_pose(type_name: str, t: np.ndarray, p: np.ndarray, q: np.ndarray, frame: str,
                      extra_bodies: bool) -> list:
    """Serialized TF / PoseArray / PoseWithCovarianceStamped / NamedPoseArray messages."""
    out = []
    if type_name == rosmsg.TF_MESSAGE:
        for k, tr in enumerate(scene(t, p, q, frame, extra_bodies)):
            w = cdr.CdrWriter().uint32(len(tr))
            for parent, child, pk, qk in tr:
                w.stamp(t[k]).string(parent).string(child).float64(*pk, *qk)
            out.append(w.getvalue())
        return out
    wp, wq = _second_body(t.size, frame)
    cov = np.diag([1e-6] * 3 + [1e-4] * 3).ravel()
    for k in range(t.size):
        w = cdr.CdrWriter().stamp(t[k]).string(FRAME_ID)
        if type_name == rosmsg.POSE_WITH_COVARIANCE_STAMPED:
            w.float64(*p[k], *q[k], *cov)
        elif type_name == rosmsg.POSE_ARRAY:
            w.uint32(1).float64(*p[k], *q[k])
        else:  # NamedPoseArray
            bodies = [(BODY_NAME, p[k], q[k])] + ([(SECOND_BODY, wp[k], wq[k])] if extra_bodies else [])
            w.uint32(len(bodies))
            for name, pk, qk in bodies:
                w.string(name).float64(*pk, *qk)
        out.append(w.getvalue())
    return out


GENERIC_POSE_TYPES = (rosmsg.TF_MESSAGE, rosmsg.POSE_ARRAY, rosmsg.POSE_WITH_COVARIANCE_STAMPED, rosmsg.NAMED_POSE_ARRAY)
"""Pose types the writers can write that readers decode message by message."""


def _cdr_static(t: np.ndarray) -> list:
    w = cdr.CdrWriter().uint32(1).stamp(t[0]).string(BODY_NAME).string(STATIC_CHILD)
    return [w.float64(0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 1.0).getvalue()]


def _cdr_status(t: np.ndarray) -> list:
    return [cdr.CdrWriter().string(f"mode=position armed=true t={k}s").getvalue() for k in range(t.size)]


WRITTEN_REFERENCE_TYPES: tuple[str, ...] = (rosmsg.POINT_STAMPED, rosmsg.POSE_STAMPED, rosmsg.MULTI_DOF_TRAJECTORY)
"""Reference types the MCAP writers can write."""


def _check_types(pose_type: str, ref_type: str) -> tuple[str, str]:
    pose_type, ref_type = rosmsg.normalize_type(pose_type), rosmsg.normalize_type(ref_type)
    if pose_type not in rosmsg.POSE_TYPES:
        raise ValueError(f"pose_type {pose_type!r} is not one of {', '.join(rosmsg.POSE_TYPES)}")
    if ref_type not in WRITTEN_REFERENCE_TYPES:
        raise ValueError(f"ref_type {ref_type!r} is not one of {', '.join(WRITTEN_REFERENCE_TYPES)}")
    return pose_type, ref_type


def _log_times(stamp_ns: np.ndarray) -> np.ndarray:
    """Receive times of messages published in order with header stamps ``stamp_ns`` (n,) [ns].

    A recorder logs in arrival order, so log times never decrease even where
    the stamps do (a backwards or duplicate stamp stays visible in the header).
    """
    if stamp_ns.size == 0:
        return stamp_ns.copy()
    return np.maximum.accumulate(stamp_ns + TRANSPORT_DELAY_NS)


POSE_TOPIC = "/mocap/drone/pose"
TF_TOPIC = "/tf"


def outgoing(flight, frame: str, pose_topic: str | None, ref_topic: str, pose_type: str | None, ref_type: str | None,
             extra_topics: bool, encode, encode_static=None):
    """The topics of a written log, serialized by ``encode(type_name, t, p, q, v, a) -> list[bytes]``
    (``v``, ``a``: reference velocity and acceleration, None when absent or not a reference).

    ``pose_topic`` None: ``/tf`` for a TF pose, else :data:`POSE_TOPIC`.  A TF pose comes with
    one ``/tf_static`` message (``encode_static(t) -> list[bytes]``) when ``extra_topics``.
    """
    pose_type, ref_type = default_types(flight, pose_type, ref_type)
    frames.rotation(frame)
    if pose_topic is None:
        pose_topic = TF_TOPIC if pose_type == rosmsg.TF_MESSAGE else POSE_TOPIC
    (t, p, q), (rt, r, rv, ra) = _flight_streams(flight, frame)
    rq = np.tile([0.0, 0.0, 0.0, 1.0], (rt.size, 1))
    streams = [
        _Outgoing(pose_topic, pose_type, _log_times(t), t, encode(pose_type, t, p, q, None, None)),
        _Outgoing(ref_topic, ref_type, _log_times(rt), rt, encode(ref_type, rt, r, rq, rv, ra)),
    ]
    if pose_type == rosmsg.TF_MESSAGE and extra_topics and encode_static is not None and t.size:
        st = t[:1]
        streams.append(_Outgoing(rosmsg.TF_STATIC_TOPIC, rosmsg.TF_MESSAGE, st, st, encode_static(st)))
    if extra_topics:
        st = _status_times(flight)
        streams.append(_Outgoing(STATUS_TOPIC, rosmsg.STRING, st, st, encode(rosmsg.STRING, st, None, None, None, None)))
    return streams


def write_streams(path, streams: list[_Outgoing], *, profile: str, schema_encoding: str, message_encoding: str,
                  schema_text, frame: str, writer_name: str) -> None:
    """Write serialized topics to an MCAP file atomically, messages interleaved by log time.

    ``schema_text(type_name) -> bytes`` gives each topic's schema data.
    """
    from mcap.writer import CompressionType, Writer

    log = np.concatenate([s.log_ns for s in streams])
    which = np.concatenate([np.full(s.log_ns.size, i) for i, s in enumerate(streams)])
    index = np.concatenate([np.arange(s.log_ns.size) for s in streams])
    order = np.lexsort((which, log))
    with atomic_file(path, "wb") as fh:
        writer = Writer(fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        writer.start(profile=profile, library=LIBRARY)
        writer.add_metadata(
            METADATA_NAME,
            {
                "frame": frame,
                "writer": writer_name,
                "message_encoding": message_encoding,
                "schema_encoding": schema_encoding,
            },
        )
        schema_ids: dict[str, int] = {}
        channel_ids = []
        for s in streams:
            if s.type_name not in schema_ids:
                schema_ids[s.type_name] = writer.register_schema(s.type_name, schema_encoding, schema_text(s.type_name))
            channel_ids.append(writer.register_channel(s.topic, message_encoding, schema_ids[s.type_name]))
        seq = [0] * len(streams)
        for i, k in zip(which[order].tolist(), index[order].tolist()):
            s = streams[i]
            writer.add_message(channel_ids[i], int(s.log_ns[k]), s.data[k], int(s.publish_ns[k]), seq[i])
            seq[i] += 1
        writer.finish()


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
) -> None:
    """Write ``flight`` as an MCAP file of ROS 2 CDR messages (atomic, deterministic).

    Parameters
    ----------
    flight : sysid.sim.Flight, paper frame (z down)
    path : path of the ``.mcap`` file to create (replaced only once complete)
    frame : str, frame the positions are written in (ROS REP-103: ``enu``)
    pose_topic, ref_topic : str, topic names (pose: default ``/tf`` for TF, else ``/mocap/drone/pose``)
    pose_type : str, one of :data:`rosmsg.POSE_TYPES`; ``RigidBodies`` carries bodies
        ``drone`` (the flight) and ``wand`` (static); default :func:`default_types`
        (``PoseStamped``, or ``PointStamped`` for a position-only flight).  ``TFMessage``
        writes the tree of :func:`scene` (child frames ``drone``, ``wand``, ``drone/camera``)
        and, with ``extra_topics``, one ``/tf_static`` message; ``NamedPoseArray`` holds
        ``drone`` and ``wand``; ``PoseArray`` the flight's pose alone
    ref_type : str, one of :data:`WRITTEN_REFERENCE_TYPES`; default ``PointStamped``, or
        ``MultiDOFJointTrajectory`` (first point: position, velocity [, acceleration])
        when the flight carries a reference velocity
    extra_topics : bool, add a 1 Hz ``/status`` (``std_msgs/msg/String``) distractor
    extra_bodies : bool, write the distractor bodies of ``TFMessage`` and ``NamedPoseArray``
        (False: the flight's body alone)

    Pose messages are stamped at ``flight.t_ns`` (occluded frames are not
    published) and logged :data:`TRANSPORT_DELAY_NS` later, in the flight's
    order (log times never decrease, so backwards stamps stay in the header);
    references likewise at ``flight.ref_t_ns``.
    """
    streams = outgoing(
        flight, frame, pose_topic, ref_topic, pose_type, ref_type, extra_topics,
        lambda ty, t, p, q, v, a: _cdr_encode(ty, t, p, q, v, a, frame, extra_bodies), _cdr_static,
    )
    write_streams(
        path, streams, profile="ros2", schema_encoding="ros2msg", message_encoding="cdr",
        schema_text=lambda ty: rosmsg.MSG_DEFINITIONS[ty].encode(), frame=frame, writer_name=__name__,
    )


# ======================================================================== decoding
@dataclass(frozen=True)
class Messages:
    """Decoded pose-like content of one topic, in log-time order.

    Attributes
    ----------
    log_ns, stamp_ns : ndarray (n,), int64 [ns]
    position : ndarray (n, 3) [m]; quaternion : ndarray (n, 4) [x, y, z, w] (NaN when the type has none)
    """

    log_ns: np.ndarray
    stamp_ns: np.ndarray
    position: np.ndarray
    quaternion: np.ndarray


def _body_choice(path: str, topic: str, names: set, rigid_body: str | None) -> str:
    if rigid_body is not None:
        if rigid_body not in names:
            raise LogFormatError(
                path, f"rigid body {rigid_body!r} not found on topic {topic!r} (bodies: {', '.join(sorted(names)) or 'none'})"
            )
        return rigid_body
    if len(names) == 1:
        return next(iter(names))
    if not names:
        raise LogFormatError(path, f"topic {topic!r} holds no rigid bodies")
    raise LogFormatError(
        path, f"ambiguous rigid body on topic {topic!r}: {', '.join(sorted(names))}; pass --rigid-body"
    )


def rigid_body_pose(path: str, topic: str, bodies: list, rigid_body: str | None) -> tuple[np.ndarray, np.ndarray]:
    """Position (n, 3) and quaternion (n, 4) of one body from per-message lists of
    ``(name, [x, y, z], [qx, qy, qz, qw])``; NaN rows where the body is absent."""
    names = {b[0] for msg in bodies for b in msg}
    name = _body_choice(path, topic, names, rigid_body)
    n = len(bodies)
    p = np.full((n, 3), np.nan)
    q = np.full((n, 4), np.nan)
    for k, msg in enumerate(bodies):
        for b in msg:
            if b[0] == name:
                p[k], q[k] = b[1], b[2]
                break
    return p, q


def _generic(scan: Scan, channel_id: int):
    """A ``decode(bytes) -> message`` for one channel from its embedded schema (None if there is none):
    mcap-ros2-support for ``cdr`` / ``ros2msg``, rosbags for ``ros1`` / ``ros1msg``."""
    from mcap_ros2.decoder import DecoderFactory

    ch = scan.channels[channel_id]
    schema = scan.schemas.get(ch.schema_id)
    if schema is None:
        return None
    if ch.message_encoding == "ros1":
        return _ros1_decoder(schema)
    return DecoderFactory().decoder_for(ch.message_encoding, schema)


def _ros1_decoder(schema):
    """rosbags' ROS 1 deserializer for a ``ros1msg`` schema (the concatenated ``.msg`` definitions)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    name = rosmsg.normalize_type(schema.name)
    parts = schema.data.decode("utf-8").split(rosmsg._SEP)
    types = dict(get_types_from_msg(parts[0], name))
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        types.update(get_types_from_msg(body, rosmsg.normalize_type(head.removeprefix("MSG: ").strip())))
    store.register(types)
    return lambda raw: store.deserialize_ros1(raw, name)


def _pose_of(msg, type_name: str):
    """(stamp_ns, position, quaternion) of one generically decoded message of a fixed type."""
    stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    if type_name in rosmsg.POSITION_ONLY_TYPES:
        pt = msg.point if type_name == rosmsg.POINT_STAMPED else msg.vector
        return stamp, (pt.x, pt.y, pt.z), (np.nan,) * 4
    if type_name == rosmsg.TRANSFORM_STAMPED:
        pos, ori = msg.transform.translation, msg.transform.rotation
    elif type_name == rosmsg.ODOMETRY:
        pos, ori = msg.pose.pose.position, msg.pose.pose.orientation
    else:
        pos, ori = msg.pose.position, msg.pose.orientation
    return stamp, (pos.x, pos.y, pos.z), (ori.x, ori.y, ori.z, ori.w)


def decode_cdr(path: str, scan: Scan, channel_id: int, rigid_body: str | None = None) -> Messages:
    """Decode the gathered CDR messages of one channel."""
    ch = scan.channels[channel_id]
    type_name = rosmsg.normalize_type(scan.type_name(channel_id))
    blocks = scan.rows.get(channel_id, [])
    decoder = None

    def generic():
        nonlocal decoder
        if decoder is None:
            decoder = _generic(scan, channel_id)
            if decoder is None:
                raise LogFormatError(path, f"topic {ch.topic!r}: cannot decode {ch.message_encoding!r} messages of type {type_name!r}")
        return decoder

    def undecodable(exc):
        return LogFormatError(path, f"topic {ch.topic!r}: cannot decode a {type_name} message ({exc})")

    if isinstance(blocks, CdrSink):  # decoded during the scan
        log, stamp, pos, quat = blocks.arrays()
        for i, raw in blocks.left:
            try:
                stamp[i], pos[i], quat[i] = _pose_of(generic()(raw), type_name)
            except LogFormatError:
                raise
            except Exception as exc:
                raise undecodable(exc) from None
        blocks = []
    else:
        log = np.concatenate([b[0] for b in blocks]) if blocks else np.zeros(0, np.int64)
        n = log.size
        stamp = np.zeros(n, np.int64)
        pos = np.full((n, 3), np.nan)
        quat = np.full((n, 4), np.nan)
    if type_name == rosmsg.RIGID_BODIES:
        bodies = []
        for _, rows in blocks:
            for r in rows:
                try:
                    msg = generic()(r.tobytes())
                except LogFormatError:
                    raise
                except Exception as exc:
                    raise undecodable(exc) from None
                bodies.append(
                    [
                        (b.rigid_body_name, (b.pose.position.x, b.pose.position.y, b.pose.position.z),
                         (b.pose.orientation.x, b.pose.orientation.y, b.pose.orientation.z, b.pose.orientation.w))
                        for b in msg.rigidbodies
                    ]
                )
                stamp[len(bodies) - 1] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        pos, quat = rigid_body_pose(path, ch.topic, bodies, rigid_body)
    else:
        layout = cdr.LAYOUTS.get(type_name)
        at = 0
        for _, rows in blocks:
            k = rows.shape[0]
            sl = slice(at, at + k)
            if layout is not None:
                d = cdr.decode(type_name, rows)
                stamp[sl] = d.stamp_ns
                pos[sl] = d.field("position", layout)
                if "quaternion" in layout.fields:
                    quat[sl] = d.field("quaternion", layout)
                left = np.flatnonzero(~d.ok)
            else:
                left = np.arange(k)
            for i in left.tolist():
                try:
                    s, p, q = _pose_of(generic()(rows[i].tobytes()), type_name)
                except LogFormatError:
                    raise
                except Exception as exc:
                    raise undecodable(exc) from None
                stamp[at + i], pos[at + i], quat[at + i] = s, p, q
            at += k
    if np.all(log[1:] >= log[:-1]):  # in log-time order already (a stable sort would keep it)
        return Messages(log, stamp, pos, quat)
    order = np.argsort(log, kind="stable")
    return Messages(log[order], stamp[order], pos[order], quat[order])


def decoded_messages(path: str, scan: Scan, channel_id: int) -> tuple[np.ndarray, list]:
    """Log times (n,) [ns] and the messages of one gathered channel decoded one by one
    (CDR and ros1msg by mcap-ros2-support / rosbags from the embedded schema, JSON by ``json.loads``),
    in file order."""
    import json

    ch = scan.channels[channel_id]
    blocks = scan.rows.get(channel_id, [])
    log = np.concatenate([b[0] for b in blocks]) if blocks else np.zeros(0, np.int64)
    if ch.message_encoding == "json":
        decode = json.loads
        items = [r for _, rows in blocks for r in rows]
    else:
        decode = _generic(scan, channel_id)
        if decode is None:
            raise LogFormatError(path, f"topic {ch.topic!r}: cannot decode {ch.message_encoding!r} messages")
        items = [bytes(r) for _, rows in blocks for r in rows]
    decoded = []
    for k, raw in enumerate(items):
        try:
            decoded.append(decode(raw))
        except Exception as exc:
            raise LogFormatError(path, f"topic {ch.topic!r}: cannot decode message {k} ({exc})") from None
    return log, decoded


def decode_generic_pose(path: str, scan: Scan, channel_id: int, *, pose_field=None, child_frame=None,
                        rigid_body=None) -> "posefield.PoseRows":
    """The pose of one channel of a type read generically (TF, PoseArray, named arrays, ``--pose-field``)."""
    ch = scan.channels[channel_id]
    type_name = rosmsg.normalize_type(scan.type_name(channel_id))
    log, decoded = decoded_messages(path, scan, channel_id)
    if tf.is_tf(type_name) and pose_field is None:
        return tf.pose_rows(path, ch.topic, decoded, log, child_frame)
    rows = posefield.extract(path, ch.topic, type_name, decoded, log, pose_field=pose_field, rigid_body=rigid_body)
    order = np.argsort(rows.log_ns, kind="stable")
    return replace(rows, log_ns=rows.log_ns[order], stamp_ns=rows.stamp_ns[order], position=rows.position[order],
                   quaternion=rows.quaternion[order])


def generic_pose(type_name: str, pose_field) -> bool:
    """Whether the pose of ``type_name`` is read by :func:`decode_generic_pose`."""
    return pose_field is not None or tf.is_tf(type_name) or posefield.default_field(type_name)


def decode_reference(
    path: str,
    scan: Scan,
    channel_id: int,
    *,
    ref_field: str | None = None,
    velocity_field: str | None = None,
    acceleration_field: str | None = None,
) -> tuple[Messages, "setpoint.Setpoints"]:
    """Decode the reference messages of one channel: log and header times, and their setpoints.

    ``PointStamped`` / ``PoseStamped`` references without field options take the bulk
    path of the pose; any other type (and any field path) is decoded message by
    message (CDR by mcap-ros2-support from the embedded schema, JSON by
    ``json.loads``) and read by :func:`sysid.data.logs.setpoint.extract`.  The header stamp
    is used when the message has one (else 0, so the log time is taken).
    """
    ch = scan.channels[channel_id]
    type_name = rosmsg.normalize_type(scan.type_name(channel_id))
    if ref_field is None and velocity_field is None and acceleration_field is None and type_name in (
        rosmsg.POINT_STAMPED, rosmsg.POSE_STAMPED,
    ):
        msgs = _decode(path, scan, channel_id, None)
        return msgs, setpoint.Setpoints(msgs.position, None, None, None)
    log, decoded = decoded_messages(path, scan, channel_id)
    sp = setpoint.extract(path, ch.topic, type_name, decoded, ref_field=ref_field,
                          velocity_field=velocity_field, acceleration_field=acceleration_field)
    stamp = np.array([setpoint.stamp_ns(m) for m in decoded], dtype=np.int64).reshape(-1)
    order = np.argsort(log, kind="stable")

    def ordered(x):
        return None if x is None else x[order]

    msgs = Messages(log[order], stamp[order], sp.position[order], np.full((log.size, 4), np.nan))
    return msgs, setpoint.Setpoints(sp.position[order], ordered(sp.velocity), ordered(sp.acceleration), sp.frame, sp.warnings)


# ======================================================================== reading
def sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _candidate(channel, schema) -> bool:
    return schema is not None and (rosmsg.is_pose_type(schema.name) or rosmsg.is_reference_type(schema.name))


_BULK_TYPES = (rosmsg.POINT_STAMPED, rosmsg.POSE_STAMPED)
"""Types :func:`decode_reference` reads in bulk as well (without field paths)."""


def _decoding(wanted):
    """``wanted`` that hands out a :class:`CdrSink` for CDR channels of a fixed-layout type that
    every role decodes in bulk (:func:`decode_cdr`; no field paths given), so that their messages
    are decoded chunk by chunk during the scan.  A type that may be a reference read message
    by message (``Odometry``: :func:`decode_reference`) keeps its bytes."""

    def gather(channel, schema):
        keep = wanted(channel, schema)
        if keep and channel.message_encoding == "cdr" and schema is not None:
            type_name = rosmsg.normalize_type(schema.name)
            if type_name in _BULK_TYPES or (type_name in cdr.LAYOUTS and not rosmsg.is_reference_type(type_name)):
                return CdrSink(type_name)
        return keep

    return gather


def _infos(scan: Scan) -> list[ChannelInfo]:
    out = []
    for cid in sorted(scan.channels):
        t = scan.times(cid)
        out.append(ChannelInfo(scan.channels[cid].topic, scan.type_name(cid), int(t.size), rosmsg.median_rate(t)))
    return out


def _decode(path: str, scan: Scan, channel_id: int, rigid_body) -> Messages:
    enc = scan.channels[channel_id].message_encoding
    if enc == "ros1":
        r = decode_generic_pose(path, scan, channel_id, rigid_body=rigid_body)
        return Messages(r.log_ns, r.stamp_ns, r.position, r.quaternion)
    if enc == "cdr":
        return decode_cdr(path, scan, channel_id, rigid_body)
    if enc == "json":
        from sysid.data.logs import mcap_json

        return mcap_json.decode_json(path, scan, channel_id, rigid_body)
    raise LogFormatError(path, f"topic {scan.channels[channel_id].topic!r}: unsupported message encoding {enc!r}")


def _path_str(path) -> str:
    return str(Path(path))


def _check_file(path_s: str) -> None:
    if os.path.isdir(path_s):
        raise LogFormatError(path_s, "is a directory, not an MCAP file (a ROS 2 bag directory: pass --format bag2)")
    if not os.path.isfile(path_s):
        raise LogFormatError(path_s, "no such file")


def result_topic_id(result: Scan, topic: str) -> int:
    """Channel id of ``topic`` in a scan."""
    return next(cid for cid, ch in result.channels.items() if ch.topic == topic)


def pose_extras(rows) -> dict:
    """``PoseStream`` keyword arguments recording how a generic pose was read (none for the bulk types)."""
    if rows is None:
        return {}
    return {"field": rows.field, "parent_frame": rows.parent, "child_frame": rows.child}


def read_mcap(
    path: str | os.PathLike,
    fmt: str,
    *,
    pose_topic: str | None = None,
    ref_topic: str | None = None,
    time_source: str = "header",
    rigid_body: str | None = None,
    ref_field: str | None = None,
    ref_velocity_field: str | None = None,
    ref_acceleration_field: str | None = None,
    pose_field: str | None = None,
    child_frame: str | None = None,
    reference: str | os.PathLike | None = None,
    progress=None,
) -> RawLog:
    """Read pose and reference from an MCAP file of CDR or JSON messages (see :func:`read`)."""
    path_s = _path_str(path)
    if time_source not in rosmsg.TIME_SOURCES:
        rosmsg.stamp_or_logtime(np.zeros(0), np.zeros(0), time_source)
    rosmsg.check_field_options(ref_topic, ref_field, ref_velocity_field, ref_acceleration_field, pose_topic, pose_field)
    sideref.check_exclusive(reference, ref_topic, ref_field, ref_velocity_field, ref_acceleration_field)
    _check_file(path_s)
    named = {t for t, f in ((ref_topic, ref_field), (pose_topic, pose_field)) if f is not None}
    wanted = _candidate if not named else (lambda c, s: _candidate(c, s) or c.topic in named)
    if not any(f is not None for f in (ref_field, ref_velocity_field, ref_acceleration_field, pose_field)):
        wanted = _decoding(wanted)
    result = _Scanner(path_s, wanted, progress).run()
    if result.n_messages == 0:
        if result.truncated_at is not None:
            raise LogFormatError(path_s, "truncated MCAP file: no complete message could be read")
        raise LogFormatError(path_s, "MCAP file holds no messages")
    infos = _infos(result)
    pose_name, ref_name = rosmsg.pick_channels(  # any type will do for a topic whose field is named
        path_s, infos, pose_topic, ref_topic, child_frame, reference_given=reference is not None,
        pose_any_type=pose_field is not None, ref_any_type=ref_field is not None,
    )
    if child_frame is not None and not tf.is_tf(result.type_name(result_topic_id(result, pose_name))):
        raise LogFormatError(path_s, f"--child-frame applies to a TF topic; pose topic {pose_name!r} is "
                             f"{result.type_name(result_topic_id(result, pose_name))}")
    by_topic = {ch.topic: cid for cid, ch in result.channels.items()}
    warnings = list(result.warnings)
    streams = {}
    used = {}
    pose_rows = None
    for role, topic in (("pose", pose_name), ("reference", ref_name)):
        if topic is None:  # a side reference file
            continue
        cid = by_topic[topic]
        if role == "reference":
            msgs, sp = decode_reference(path_s, result, cid, ref_field=ref_field, velocity_field=ref_velocity_field,
                                        acceleration_field=ref_acceleration_field)
            warnings += list(sp.warnings)
        elif generic_pose(result.type_name(cid), pose_field):
            pose_rows = decode_generic_pose(path_s, result, cid, pose_field=pose_field, child_frame=child_frame,
                                            rigid_body=rigid_body)
            msgs = Messages(pose_rows.log_ns, pose_rows.stamp_ns, pose_rows.position, pose_rows.quaternion)
        else:
            msgs = _decode(path_s, result, cid, rigid_body)
        if msgs.log_ns.size == 0:
            raise LogFormatError(path_s, f"{role} topic {topic!r} holds no messages")
        t, used[role] = rosmsg.stamp_or_logtime(msgs.stamp_ns, msgs.log_ns, time_source)
        if time_source == "header" and used[role] == "log":
            warnings.append(f"{role} topic {topic!r} has zero header stamps: using log times")
        streams[role] = (t, msgs)
    if result.truncated_at is not None:
        refs = f" and {streams['reference'][0].size} reference" if "reference" in streams else ""
        warnings.insert(
            0,
            f"file is truncated at byte {result.truncated_at} of {result.size} (recording stopped mid-write?): "
            f"read the {streams['pose'][0].size} pose{refs} messages before it",
        )
    t, m = streams["pose"]
    pose = PoseStream(t, m.position, m.quaternion, pose_name, rosmsg.normalize_type(result.type_name(by_topic[pose_name])),
                      **pose_extras(pose_rows))
    if ref_name is None:
        ref = sideref.read(reference)
    else:
        t, m = streams["reference"]
        ref = ReferenceStream(t, m.position, ref_name, rosmsg.normalize_type(result.type_name(by_topic[ref_name])),
                              velocity=sp.velocity, acceleration=sp.acceleration, frame=sp.frame)
    frame = result.metadata.get(METADATA_NAME, {}).get("frame", DEFAULT_FRAME[fmt])
    if frame not in frames.FRAMES:
        warnings.append(f"unknown frame {frame!r} in the file's metadata: assuming {DEFAULT_FRAME[fmt]}")
        frame = DEFAULT_FRAME[fmt]
    return RawLog(
        path=path_s,
        sha256=sha256(path_s),
        format=fmt,
        pose=pose,
        reference=ref,
        frame=frame,
        time_source=used["pose"],
        warnings=tuple(warnings),
    )


def read(
    path: str | os.PathLike,
    *,
    pose_topic: str | None = None,
    ref_topic: str | None = None,
    time_source: str = "header",
    rigid_body: str | None = None,
    ref_field: str | None = None,
    ref_velocity_field: str | None = None,
    ref_acceleration_field: str | None = None,
    pose_field: str | None = None,
    child_frame: str | None = None,
    reference: str | os.PathLike | None = None,
    progress=None,
) -> RawLog:
    """Read the pose and the reference of an MCAP log (ROS 2 CDR, ROS 1 ``ros1msg``, JSON channels too).

    Parameters
    ----------
    path : the ``.mcap`` file
    pose_topic, ref_topic : str, optional, topics to use (default: picked by
        :func:`sysid.data.logs.rosmsg.pick_channels`)
    time_source : {'header', 'log'}, header stamps (default; log times when all stamps are zero) or log times
    rigid_body : str, optional, body name on a ``RigidBodies`` topic (needed when it carries several)
    ref_field : str, optional, dotted path to an ``x, y, z`` object inside the messages of
        ``ref_topic`` (required with it), for reference topics of any other type
        (see :mod:`sysid.data.logs.setpoint` for the path syntax)
    ref_velocity_field, ref_acceleration_field : str, optional, likewise for the reference
        velocity [m/s] and acceleration [m/s^2] (known types: see :data:`sysid.data.logs.setpoint.FIELDS`)
    pose_field : str, optional, field path of the pose inside the messages of ``pose_topic``
        (required with it), for pose topics of any type (see :mod:`sysid.data.logs.posefield`)
    child_frame : str, optional, child frame id of the body on a TF topic (see :mod:`sysid.data.logs.tf`)
    reference : path, optional, side reference CSV replacing a reference topic (:mod:`sysid.data.logs.sideref`)
    progress : sysid.progress.ProgressSink, optional, reports the bytes read of a long file

    Returns
    -------
    RawLog
        Positions and quaternions in the source frame (``frame``: the one the
        writer recorded in the file's ``sysid`` metadata, else ``enu``), streams in
        log-time order; a truncated file gives what it holds and a warning.

    Raises
    ------
    LogFormatError
        Empty, not MCAP, truncated with nothing readable, unknown/wrong-type/ambiguous topics.
    """
    return read_mcap(path, FORMAT, pose_topic=pose_topic, ref_topic=ref_topic, time_source=time_source,
                     rigid_body=rigid_body, ref_field=ref_field, ref_velocity_field=ref_velocity_field,
                     ref_acceleration_field=ref_acceleration_field, pose_field=pose_field, child_frame=child_frame,
                     reference=reference, progress=progress)


def list_channels(path: str | os.PathLike, *, child_frame: str | None = None) -> list[ChannelInfo]:
    """Every topic of an MCAP file: type, message count, median log-time rate [Hz], and role;
    each TF topic is followed by its child frames (see :func:`sysid.data.logs.tf.expand`)."""
    path_s = _path_str(path)
    _check_file(path_s)
    result = scan(path_s, lambda c, s: s is not None and tf.is_tf(s.name))
    infos = rosmsg.roles(_infos(result), child_frame=child_frame)
    frames = {}
    for cid, ch in result.channels.items():
        if tf.is_tf(result.type_name(cid)):
            log, decoded = decoded_messages(path_s, result, cid)
            frames[ch.topic] = tf.split(path_s, ch.topic, decoded, log)
    return tf.expand(infos, frames, child_frame)
