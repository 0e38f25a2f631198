"""MCAP logs with JSON-encoded messages and ``jsonschema`` schemas: writer and reader.

Messages mirror the ROS 2 message structure field for field, e.g. a
``geometry_msgs/msg/PoseStamped``::

    {"header": {"stamp": {"sec": 1700000000, "nanosec": 0}, "frame_id": "world"},
     "pose": {"position": {"x": ..., "y": ..., "z": ...},
              "orientation": {"x": ..., "y": ..., "z": ..., "w": ...}}}

and each schema is named after the ROS type, so topic picking works exactly as
for CDR logs.  The file scan is the one of :mod:`sysid.logs.mcap_ros2`; the
messages of a topic are parsed by one ``json.loads`` call on their
concatenation.
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..errors import LogFormatError
from . import mcap_ros2, rosmsg
from .registry import DEFAULT_FRAME
from .types import ChannelInfo, RawLog

FORMAT = "mcap-json"

_NUM = {"type": "number"}


def _obj(**props) -> dict:
    return {"type": "object", "properties": props, "required": list(props)}


_XYZ = _obj(x=_NUM, y=_NUM, z=_NUM)
_QUAT = _obj(x=_NUM, y=_NUM, z=_NUM, w=_NUM)
_POSE = _obj(position=_XYZ, orientation=_QUAT)
_HEADER = _obj(stamp=_obj(sec={"type": "integer"}, nanosec={"type": "integer"}), frame_id={"type": "string"})
_COV = {"type": "array", "items": _NUM, "minItems": 36, "maxItems": 36}

SCHEMAS: dict[str, dict] = {
    rosmsg.POSE_STAMPED: _obj(header=_HEADER, pose=_POSE),
    rosmsg.POINT_STAMPED: _obj(header=_HEADER, point=_XYZ),
    rosmsg.TRANSFORM_STAMPED: _obj(
        header=_HEADER, child_frame_id={"type": "string"}, transform=_obj(translation=_XYZ, rotation=_QUAT)
    ),
    rosmsg.ODOMETRY: _obj(
        header=_HEADER,
        child_frame_id={"type": "string"},
        pose=_obj(pose=_POSE, covariance=_COV),
        twist=_obj(twist=_obj(linear=_XYZ, angular=_XYZ), covariance=_COV),
    ),
    rosmsg.RIGID_BODIES: _obj(
        header=_HEADER,
        frame_number={"type": "integer"},
        rigidbodies={
            "type": "array",
            "items": _obj(rigid_body_name={"type": "string"}, markers={"type": "array"}, pose=_POSE),
        },
    ),
    rosmsg.STRING: _obj(data={"type": "string"}),
}
"""JSON Schema (draft 2020-12 subset) of each written type, by ROS 2 type name."""


def schema_text(type_name: str) -> bytes:
    """The ``jsonschema`` schema data written for ``type_name``."""
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": type_name, **SCHEMAS[type_name]}
    return json.dumps(schema, sort_keys=True, separators=(",", ":")).encode()


def _header(t_ns: int) -> dict:
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"stamp": {"sec": sec, "nanosec": nsec}, "frame_id": mcap_ros2.FRAME_ID}


def _xyz(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _quat(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2]), "w": float(v[3])}


def _message(type_name: str, k: int, t: int, p, q, frame: str, wand) -> dict:
    if type_name == rosmsg.POINT_STAMPED:
        return {"header": _header(t), "point": _xyz(p)}
    if type_name == rosmsg.POSE_STAMPED:
        return {"header": _header(t), "pose": {"position": _xyz(p), "orientation": _quat(q)}}
    if type_name == rosmsg.TRANSFORM_STAMPED:
        return {
            "header": _header(t),
            "child_frame_id": mcap_ros2.BODY_NAME,
            "transform": {"translation": _xyz(p), "rotation": _quat(q)},
        }
    if type_name == rosmsg.ODOMETRY:
        cov = np.diag([1e-6] * 3 + [1e-4] * 3).ravel().tolist()
        return {
            "header": _header(t),
            "child_frame_id": mcap_ros2.BODY_NAME,
            "pose": {"pose": {"position": _xyz(p), "orientation": _quat(q)}, "covariance": cov},
            "twist": {"twist": {"linear": _xyz([0, 0, 0]), "angular": _xyz([0, 0, 0])}, "covariance": [0.0] * 36},
        }
    if type_name == rosmsg.RIGID_BODIES:
        bodies = [(mcap_ros2.BODY_NAME, p, q), (mcap_ros2.SECOND_BODY, wand[0][k], wand[1][k])]
        return {
            "header": _header(t),
            "frame_number": k,
            "rigidbodies": [
                {"rigid_body_name": name, "markers": [], "pose": {"position": _xyz(pb), "orientation": _quat(qb)}}
                for name, pb, qb in bodies
            ],
        }
    raise ValueError(f"cannot write JSON messages of type {type_name!r}")


def _encode(type_name: str, t, p, q, frame: str) -> list:
    dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
    if type_name == rosmsg.STRING:
        return [dumps({"data": f"mode=position armed=true t={k}s"}).encode() for k in range(t.size)]
    wand = mcap_ros2._second_body(t.size, frame)
    return [dumps(_message(type_name, k, int(t[k]), p[k], q[k], frame, wand)).encode() for k in range(t.size)]


def write(
    flight,
    path: str | os.PathLike,
    *,
    frame: str = DEFAULT_FRAME[FORMAT],
    pose_topic: str = "/mocap/drone/pose",
    ref_topic: str = "/reference",
    pose_type: str = rosmsg.POSE_STAMPED,
    ref_type: str = rosmsg.POINT_STAMPED,
    extra_topics: bool = True,
) -> None:
    """Write ``flight`` as an MCAP file of JSON messages (atomic, deterministic).

    Same topics, types, stamps and options as :func:`sysid.logs.mcap_ros2.write`;
    channels have message encoding ``json`` and ``jsonschema`` schemas named after
    the ROS type.
    """
    streams = mcap_ros2.outgoing(
        flight, frame, pose_topic, ref_topic, pose_type, ref_type, extra_topics,
        lambda ty, t, p, q: _encode(ty, t, p, q, frame),
    )
    mcap_ros2.write_streams(
        path, streams, profile="", schema_encoding="jsonschema", message_encoding="json",
        schema_text=schema_text, frame=frame, writer_name=__name__,
    )


# ------------------------------------------------------------------------ decoding
def _stamp(m: dict) -> int:
    s = m["header"]["stamp"]
    return int(s["sec"]) * 1_000_000_000 + int(s["nanosec"])


def _p(d: dict) -> tuple:
    return (d["x"], d["y"], d["z"])


def _q(d: dict) -> tuple:
    return (d["x"], d["y"], d["z"], d["w"])


_NAN4 = (np.nan,) * 4

_EXTRACT = {
    rosmsg.POSE_STAMPED: lambda m: (_p(m["pose"]["position"]), _q(m["pose"]["orientation"])),
    rosmsg.POINT_STAMPED: lambda m: (_p(m["point"]), _NAN4),
    rosmsg.TRANSFORM_STAMPED: lambda m: (_p(m["transform"]["translation"]), _q(m["transform"]["rotation"])),
    rosmsg.ODOMETRY: lambda m: (_p(m["pose"]["pose"]["position"]), _q(m["pose"]["pose"]["orientation"])),
}


def decode_json(path: str, scan, channel_id: int, rigid_body: str | None = None) -> mcap_ros2.Messages:
    """Decode the gathered JSON messages of one channel (see :func:`mcap_ros2.decode_cdr`)."""
    ch = scan.channels[channel_id]
    type_name = rosmsg.normalize_type(scan.type_name(channel_id))
    blocks = scan.rows.get(channel_id, [])
    log = np.concatenate([b[0] for b in blocks]) if blocks else np.zeros(0, np.int64)
    raw = [r for _, rows in blocks for r in rows]
    try:
        msgs = json.loads(b"[" + b",".join(raw) + b"]")
    except ValueError:
        for k, r in enumerate(raw):
            try:
                json.loads(r)
            except ValueError as exc:
                raise LogFormatError(path, f"topic {ch.topic!r}: message {k} is not valid JSON ({exc})") from None
        raise
    try:
        stamp = np.array([_stamp(m) for m in msgs], dtype=np.int64)
        if type_name == rosmsg.RIGID_BODIES:
            bodies = [
                [(b["rigid_body_name"], _p(b["pose"]["position"]), _q(b["pose"]["orientation"])) for b in m["rigidbodies"]]
                for m in msgs
            ]
            pos, quat = mcap_ros2.rigid_body_pose(path, ch.topic, bodies, rigid_body)
        else:
            extract = _EXTRACT[type_name]
            pairs = [extract(m) for m in msgs]
            pos = np.array([a for a, _ in pairs], dtype=float).reshape(-1, 3)
            quat = np.array([b for _, b in pairs], dtype=float).reshape(-1, 4)
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, LogFormatError):
            raise
        raise LogFormatError(path, f"topic {ch.topic!r}: a JSON message lacks a {type_name} field ({exc!r})") from None
    order = np.argsort(log, kind="stable")
    return mcap_ros2.Messages(log[order], stamp[order], pos[order], quat[order])


def read(
    path: str | os.PathLike,
    *,
    pose_topic: str | None = None,
    ref_topic: str | None = None,
    time_source: str = "header",
    rigid_body: str | None = None,
    ref_field: str | None = None,
) -> RawLog:
    """Read the pose and the reference of an MCAP log of JSON messages.

    Same options, result and errors as :func:`sysid.logs.mcap_ros2.read`
    (which also reads mixed files); ``RawLog.format`` is ``mcap-json``.
    """
    return mcap_ros2.read_mcap(path, FORMAT, pose_topic=pose_topic, ref_topic=ref_topic, time_source=time_source,
                               rigid_body=rigid_body, ref_field=ref_field)


def list_channels(path: str | os.PathLike) -> list[ChannelInfo]:
    """Every topic: type, message count, median rate [Hz] and role (see :func:`mcap_ros2.list_channels`)."""
    return mcap_ros2.list_channels(path)
