"""The MCAP writing both MCAP writers share: a flight's topics (:func:`outgoing`), serialized by
the caller -- ROS 2 CDR in :mod:`sysid.data.writers.mcap_ros2`, JSON in
:mod:`sysid.data.writers.mcap_json` -- go into a deterministic MCAP file (:func:`write_streams`):
no wall-clock time anywhere, a fixed library string, fixed chunking and compression.  The
frame written is recorded in the file's ``sysid`` metadata record
(:data:`sysid.data.logs.mcap.METADATA_NAME`), where the reader finds it.

The format modules (``mcap_ros2``, ``mcap_json``) import this one, never each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysid import __version__
from sysid.atomic import atomic_file
from sysid.data import frames
from sysid.data.logs import rosmsg
from sysid.data.logs.mcap import METADATA_NAME
from sysid.data.logs.mcap_scan import CHUNK_SIZE

LIBRARY = f"sysid-geofence/{__version__}"
"""Library string written into the MCAP header (no version of the mcap package, no time)."""


TRANSPORT_DELAY_NS = 2_000_000
"""Log time minus header stamp of every written message [ns] (a fixed, deterministic delay)."""


FRAME_ID = "world"


BODY_NAME = "drone"


SECOND_BODY = "wand"


STATUS_TOPIC = "/status"


@dataclass(frozen=True)


class Outgoing:
    """One topic to write: every message already serialized."""

    topic: str
    type_name: str
    log_ns: np.ndarray
    publish_ns: np.ndarray
    data: list


def flight_streams(flight, frame: str):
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
    pose_type, ref_type = check_types(pose_type, ref_type)
    if not flight.has_orientation and rosmsg.has_orientation(pose_type):
        raise ValueError(
            f"pose_type {pose_type!r} carries an orientation, the flight has none; "
            f"use one of {', '.join(rosmsg.POSITION_ONLY_TYPES)}"
        )
    return pose_type, ref_type


def status_times(flight) -> np.ndarray:
    t = np.concatenate([np.asarray(flight.t_ns, np.int64), np.asarray(flight.ref_t_ns, np.int64)])
    if t.size == 0:
        return t
    return np.arange(t.min(), t.max() + 1, 1_000_000_000, dtype=np.int64)


def second_body(n: int, frame: str) -> tuple[np.ndarray, np.ndarray]:
    """A static wand lying on the floor (the distractor body of RigidBodies messages)."""
    p = frames.position_from_paper(frame, np.tile([0.5, -0.5, 0.0], (n, 1)))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return p, q


CAMERA_FRAME = "drone/camera"


CAMERA_OFFSET = (0.05, 0.0, -0.02)
"""Child frame of the body (a camera mount) written on ``/tf``, and its offset [m]."""


STATIC_CHILD = "drone/imu"


def scene_columns(p: np.ndarray, q: np.ndarray, frame: str, extra_bodies: bool) -> list:
    """The transforms of a written TF tree, ``(parent, child, position (n, 3), quaternion (n, 4))``, one
    row a message: ``world -> drone`` (the flight), and with ``extra_bodies`` ``world -> wand`` (static on
    the floor) and ``drone -> drone/camera`` (a fixed mount)."""
    n = np.shape(p)[0]
    tree = [(FRAME_ID, BODY_NAME, np.asarray(p, dtype=float), np.asarray(q, dtype=float))]
    if extra_bodies:
        wp, wq = second_body(n, frame)
        tree += [(FRAME_ID, SECOND_BODY, wp, wq),
                 (BODY_NAME, CAMERA_FRAME, np.tile(CAMERA_OFFSET, (n, 1)), np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))]
    return tree


def scene(t: np.ndarray, p: np.ndarray, q: np.ndarray, frame: str, extra_bodies: bool) -> list:
    """Per message, the ``(parent, child, position (3,), quaternion (4,))`` transforms of the tree of
    :func:`scene_columns` (the writers that build a message at a time call it for one message)."""
    wp, wq = second_body(t.size, frame)
    ident = (0.0, 0.0, 0.0, 1.0)
    out = []
    for k in range(t.size):
        tr = [(FRAME_ID, BODY_NAME, p[k], q[k])]
        if extra_bodies:
            tr += [(FRAME_ID, SECOND_BODY, wp[k], wq[k]), (BODY_NAME, CAMERA_FRAME, CAMERA_OFFSET, ident)]
        out.append(tr)
    return out


WRITTEN_REFERENCE_TYPES: tuple[str, ...] = (rosmsg.POINT_STAMPED, rosmsg.POSE_STAMPED, rosmsg.MULTI_DOF_TRAJECTORY)
"""Reference types the MCAP writers can write."""


def check_types(pose_type: str, ref_type: str) -> tuple[str, str]:
    pose_type, ref_type = rosmsg.normalize_type(pose_type), rosmsg.normalize_type(ref_type)
    if pose_type not in rosmsg.POSE_TYPES:
        raise ValueError(f"pose_type {pose_type!r} is not one of {', '.join(rosmsg.POSE_TYPES)}")
    if ref_type not in WRITTEN_REFERENCE_TYPES:
        raise ValueError(f"ref_type {ref_type!r} is not one of {', '.join(WRITTEN_REFERENCE_TYPES)}")
    return pose_type, ref_type


def log_times(stamp_ns: np.ndarray) -> np.ndarray:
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
    (t, p, q), (rt, r, rv, ra) = flight_streams(flight, frame)
    rq = np.tile([0.0, 0.0, 0.0, 1.0], (rt.size, 1))
    streams = [
        Outgoing(pose_topic, pose_type, log_times(t), t, encode(pose_type, t, p, q, None, None)),
        Outgoing(ref_topic, ref_type, log_times(rt), rt, encode(ref_type, rt, r, rq, rv, ra)),
    ]
    if pose_type == rosmsg.TF_MESSAGE and extra_topics and encode_static is not None and t.size:
        st = t[:1]
        streams.append(Outgoing(rosmsg.TF_STATIC_TOPIC, rosmsg.TF_MESSAGE, st, st, encode_static(st)))
    if extra_topics:
        st = status_times(flight)
        streams.append(Outgoing(STATUS_TOPIC, rosmsg.STRING, st, st, encode(rosmsg.STRING, st, None, None, None, None)))
    return streams


def write_streams(path, streams: list[Outgoing], *, profile: str, schema_encoding: str, message_encoding: str,
                  schema_text, frame: str, writer_name: str, metadata: dict | None = None) -> None:
    """Write serialized topics to an MCAP file atomically, messages interleaved by log time.

    ``schema_text(type_name) -> bytes`` gives each topic's schema data; ``metadata`` ``{name: {key:
    value}}`` adds metadata records (strings) after the writer's own.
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
        for name, record in (metadata or {}).items():
            if name == METADATA_NAME:
                raise ValueError(f"metadata record {name!r} is the writer's own")
            writer.add_metadata(str(name), {str(k): str(v) for k, v in record.items()})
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
