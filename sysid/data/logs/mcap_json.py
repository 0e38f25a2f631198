"""MCAP logs with JSON-encoded messages and ``jsonschema`` schemas: writer and reader.

Messages mirror the ROS 2 message structure field for field, e.g. a
``geometry_msgs/msg/PoseStamped``::

    {"header": {"stamp": {"sec": 1700000000, "nanosec": 0}, "frame_id": "world"},
     "pose": {"position": {"x": ..., "y": ..., "z": ...},
              "orientation": {"x": ..., "y": ..., "z": ..., "w": ...}}}

and each schema is named after the ROS type, so topic picking works exactly as
for CDR logs.  The file scan is the one of :mod:`sysid.data.logs.mcap_ros2`; the
messages of a topic are parsed by one ``json.loads`` call on their
concatenation.
"""

from __future__ import annotations

import json
import os

import numpy as np

from sysid.errors import LogFormatError
from sysid.data.logs import mcap_ros2, rosmsg
from sysid.data.logs.registry import DEFAULT_FRAME
from sysid.data.logs.types import ChannelInfo, RawLog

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
    rosmsg.VECTOR3_STAMPED: _obj(header=_HEADER, vector=_XYZ),
    rosmsg.MULTI_DOF_TRAJECTORY: _obj(
        header=_HEADER,
        joint_names={"type": "array", "items": {"type": "string"}},
        points={
            "type": "array",
            "items": _obj(
                transforms={"type": "array", "items": _obj(translation=_XYZ, rotation=_QUAT)},
                velocities={"type": "array", "items": _obj(linear=_XYZ, angular=_XYZ)},
                accelerations={"type": "array", "items": _obj(linear=_XYZ, angular=_XYZ)},
                time_from_start=_obj(sec={"type": "integer"}, nanosec={"type": "integer"}),
            ),
        },
    ),
    rosmsg.STRING: _obj(data={"type": "string"}),
    rosmsg.TF_MESSAGE: _obj(transforms={"type": "array", "items": _obj(
        header=_HEADER, child_frame_id={"type": "string"}, transform=_obj(translation=_XYZ, rotation=_QUAT))}),
    rosmsg.POSE_ARRAY: _obj(header=_HEADER, poses={"type": "array", "items": _POSE}),
    rosmsg.POSE_WITH_COVARIANCE_STAMPED: _obj(header=_HEADER, pose=_obj(pose=_POSE, covariance=_COV)),
    rosmsg.NAMED_POSE_ARRAY: _obj(
        header=_HEADER, poses={"type": "array", "items": _obj(name={"type": "string"}, pose=_POSE)}
    ),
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


def _pose(p, q) -> dict:
    return {"position": _xyz(p), "orientation": _quat(q)}


def _message(type_name: str, k: int, t: int, p, q, frame: str, wand, v=None, a=None, extra_bodies=True) -> dict:
    if type_name == rosmsg.TF_MESSAGE:
        tree = mcap_ros2.scene(np.array([t]), [p], [q], frame, extra_bodies)[0]
        return {"transforms": [
            {"header": {**_header(t), "frame_id": parent}, "child_frame_id": child,
             "transform": {"translation": _xyz(pk), "rotation": _quat(qk)}}
            for parent, child, pk, qk in tree
        ]}  # fmt: skip
    if type_name == rosmsg.POSE_ARRAY:
        return {"header": _header(t), "poses": [_pose(p, q)]}
    if type_name == rosmsg.POSE_WITH_COVARIANCE_STAMPED:
        cov = np.diag([1e-6] * 3 + [1e-4] * 3).ravel().tolist()
        return {"header": _header(t), "pose": {"pose": _pose(p, q), "covariance": cov}}
    if type_name == rosmsg.NAMED_POSE_ARRAY:
        bodies = [(mcap_ros2.BODY_NAME, p, q)] + ([(mcap_ros2.SECOND_BODY, wand[0][k], wand[1][k])] if extra_bodies else [])
        return {"header": _header(t), "poses": [{"name": n, "pose": _pose(pb, qb)} for n, pb, qb in bodies]}
    if type_name == rosmsg.POINT_STAMPED:
        return {"header": _header(t), "point": _xyz(p)}
    if type_name == rosmsg.VECTOR3_STAMPED:
        return {"header": _header(t), "vector": _xyz(p)}
    if type_name == rosmsg.MULTI_DOF_TRAJECTORY:
        zero = _xyz([0, 0, 0])
        point = {
            "transforms": [{"translation": _xyz(p), "rotation": _quat([0, 0, 0, 1])}],
            "velocities": [] if v is None else [{"linear": _xyz(v), "angular": zero}],
            "accelerations": [] if a is None else [{"linear": _xyz(a), "angular": zero}],
            "time_from_start": {"sec": 0, "nanosec": 0},
        }
        return {"header": _header(t), "joint_names": [mcap_ros2.BODY_NAME], "points": [point]}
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


def _static(t) -> list:
    msg = {"transforms": [{"header": {**_header(int(t[0])), "frame_id": mcap_ros2.BODY_NAME},
                           "child_frame_id": mcap_ros2.STATIC_CHILD,
                           "transform": {"translation": _xyz([0, 0, 0.01]), "rotation": _quat([0, 0, 0, 1])}}]}
    return [json.dumps(msg, separators=(",", ":")).encode()]


def _encode(type_name: str, t, p, q, frame: str, v=None, a=None, extra_bodies=True) -> list:
    dumps = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
    if type_name == rosmsg.STRING:
        return [dumps({"data": f"mode=position armed=true t={k}s"}).encode() for k in range(t.size)]
    wand = mcap_ros2._second_body(t.size, frame)

    def row(x, k):
        return None if x is None else x[k]

    return [
        dumps(_message(type_name, k, int(t[k]), p[k], q[k], frame, wand, row(v, k), row(a, k), extra_bodies)).encode()
        for k in range(t.size)
    ]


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
    """Write ``flight`` as an MCAP file of JSON messages (atomic, deterministic).

    Same topics, types, stamps and options as :func:`sysid.data.logs.mcap_ros2.write`;
    channels have message encoding ``json`` and ``jsonschema`` schemas named after
    the ROS type.
    """
    streams = mcap_ros2.outgoing(
        flight, frame, pose_topic, ref_topic, pose_type, ref_type, extra_topics,
        lambda ty, t, p, q, v, a: _encode(ty, t, p, q, frame, v, a, extra_bodies), _static,
    )
    mcap_ros2.write_streams(
        path, streams, profile="", schema_encoding="jsonschema", message_encoding="json",
        schema_text=schema_text, frame=frame, writer_name=__name__,
    )


# ------------------------------------------------------------------------ bulk numbers
_NUMBER_CHARS = np.zeros(256, dtype=bool)
_NUMBER_CHARS[list(b"0123456789.eE+-")] = True
_NUMBER_START = np.zeros(256, dtype=bool)
_NUMBER_START[list(b"0123456789-")] = True
BATCH = 20_000
"""Messages per batch of the bulk path (bounds its memory)."""


def _leaves(obj, prefix=()):
    """Paths of the numeric leaves of a parsed JSON value, in document order."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, prefix + (i,))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield prefix


def bulk_numbers(raw: list, paths: list[tuple]) -> np.ndarray | None:
    """The numbers at ``paths`` of JSON messages that share one skeleton, parsed in bulk.

    Messages from one publisher differ only in their numbers: same keys, same
    order, same strings.  That is checked (all bytes other than numbers must be
    equal across messages), and the numbers are then cut out of the
    concatenated text and converted by numpy in one step per batch.

    Parameters
    ----------
    raw : list of bytes, one JSON message each
    paths : list of tuple, leaf paths (e.g. ``('pose', 'position', 'x')``) of the first message

    Returns
    -------
    ndarray (n, len(paths)) float64, or None when the messages do not share a
    skeleton (or a path is not a numeric leaf); then parse them one by one.
    """
    if not raw:
        return np.zeros((0, len(paths)))
    try:
        leaves = {p: i for i, p in enumerate(_leaves(json.loads(raw[0])))}
    except ValueError:
        return None
    if any(p not in leaves for p in paths):
        return None
    cols = [leaves[p] for p in paths]
    out = []
    for a in range(0, len(raw), BATCH):
        part = _batch(raw[a : a + BATCH], len(leaves), cols)
        if part is None:
            return None
        out.append(part)
    return np.concatenate(out)


def _batch(raw: list, k: int, cols: list) -> np.ndarray | None:
    blob = b"\n".join(raw)
    if b"\\" in blob:
        return None  # escapes inside strings: leave them to json.loads
    n = len(raw)
    u8 = np.frombuffer(blob, np.uint8)
    inside = np.bitwise_xor.accumulate((u8 == 0x22).view(np.uint8)).view(bool)  # within "..."
    nc = _NUMBER_CHARS[u8] & ~inside
    edge = np.diff(nc.view(np.int8), prepend=np.int8(0), append=np.int8(0))
    starts = np.flatnonzero(edge == 1)
    ends = np.flatnonzero(edge == -1)
    valid = _NUMBER_START[u8[starts]]  # drops the 'e' of true/false
    starts, ends = starts[valid], ends[valid]
    sizes = np.fromiter((len(r) for r in raw), np.int64, n)
    bounds = np.concatenate([[0], np.cumsum(sizes + 1)])
    msg = np.searchsorted(bounds, starts, side="right") - 1
    if starts.size != n * k or np.any(np.bincount(msg, minlength=n) != k):
        return None
    # the skeleton (everything but the numbers and the separators) must repeat exactly
    skel_len = sizes - np.bincount(msg, weights=ends - starts, minlength=n).astype(np.int64)
    if np.any(skel_len != skel_len[0]):
        return None
    d = np.zeros(u8.size + 1, np.int8)
    d[starts] += 1
    d[ends] -= 1
    keep = ~np.cumsum(d[:-1], dtype=np.int8).view(bool)
    keep[bounds[1:-1] - 1] = False
    skel = u8[keep].reshape(n, int(skel_len[0]))
    if not np.all(skel == skel[:1]):
        return None
    width = int((ends - starts).max())
    pick = (np.arange(n)[:, None] * k + np.asarray(cols)[None, :]).ravel()
    s0, ln = starts[pick], (ends - starts)[pick]
    padded = np.concatenate([u8, np.zeros(width, np.uint8)])
    text = np.lib.stride_tricks.sliding_window_view(padded, width)[s0].copy()
    text[np.arange(width)[None, :] >= ln[:, None]] = 0
    try:
        return text.view(f"S{width}").ravel().astype(np.float64).reshape(n, len(cols))
    except ValueError:
        return None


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
    rosmsg.VECTOR3_STAMPED: lambda m: (_p(m["vector"]), _NAN4),
    rosmsg.TRANSFORM_STAMPED: lambda m: (_p(m["transform"]["translation"]), _q(m["transform"]["rotation"])),
    rosmsg.ODOMETRY: lambda m: (_p(m["pose"]["pose"]["position"]), _q(m["pose"]["pose"]["orientation"])),
}


_STAMP = [("header", "stamp", "sec"), ("header", "stamp", "nanosec")]


def _xyz_paths(*prefix):
    return [prefix + (c,) for c in "xyz"]


def _xyzw_paths(*prefix):
    return [prefix + (c,) for c in "xyzw"]


_BULK = {
    rosmsg.POSE_STAMPED: _STAMP + _xyz_paths("pose", "position") + _xyzw_paths("pose", "orientation"),
    rosmsg.POINT_STAMPED: _STAMP + _xyz_paths("point"),
    rosmsg.VECTOR3_STAMPED: _STAMP + _xyz_paths("vector"),
    rosmsg.TRANSFORM_STAMPED: _STAMP + _xyz_paths("transform", "translation") + _xyzw_paths("transform", "rotation"),
    rosmsg.ODOMETRY: _STAMP + _xyz_paths("pose", "pose", "position") + _xyzw_paths("pose", "pose", "orientation"),
}
"""Leaf paths read in bulk per type: sec, nanosec, position x, y, z [, quaternion x, y, z, w]."""


def decode_json(path: str, scan, channel_id: int, rigid_body: str | None = None) -> mcap_ros2.Messages:
    """Decode the gathered JSON messages of one channel (see :func:`mcap_ros2.decode_cdr`)."""
    ch = scan.channels[channel_id]
    type_name = rosmsg.normalize_type(scan.type_name(channel_id))
    blocks = scan.rows.get(channel_id, [])
    log = np.concatenate([b[0] for b in blocks]) if blocks else np.zeros(0, np.int64)
    raw = [r for _, rows in blocks for r in rows]
    fields = _BULK.get(type_name)
    if fields is not None:
        values = bulk_numbers(raw, [p for p in fields])
        if values is not None:
            stamp = values[:, 0].astype(np.int64) * 1_000_000_000 + values[:, 1].astype(np.int64)
            pos = values[:, 2:5]
            quat = values[:, 5:9] if values.shape[1] > 5 else np.full((len(raw), 4), np.nan)
            order = np.argsort(log, kind="stable")
            return mcap_ros2.Messages(log[order], stamp[order], pos[order], quat[order])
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
    ref_velocity_field: str | None = None,
    ref_acceleration_field: str | None = None,
    pose_field: str | None = None,
    child_frame: str | None = None,
    reference: str | os.PathLike | None = None,
    progress=None,
) -> RawLog:
    """Read the pose and the reference of an MCAP log of JSON messages.

    Same options, result and errors as :func:`sysid.data.logs.mcap_ros2.read`
    (which also reads mixed files); ``RawLog.format`` is ``mcap-json``.
    """
    return mcap_ros2.read_mcap(path, FORMAT, pose_topic=pose_topic, ref_topic=ref_topic, time_source=time_source,
                               rigid_body=rigid_body, ref_field=ref_field, ref_velocity_field=ref_velocity_field,
                               ref_acceleration_field=ref_acceleration_field, pose_field=pose_field,
                               child_frame=child_frame, reference=reference, progress=progress)


def list_channels(path: str | os.PathLike, *, child_frame: str | None = None) -> list[ChannelInfo]:
    """Every topic: type, message count, median rate [Hz] and role (see :func:`mcap_ros2.list_channels`)."""
    return mcap_ros2.list_channels(path, child_frame=child_frame)
