"""The reference decode of the bag tests: a topic's messages as rosbags alone deserializes them, and
the check that a bag reader returns exactly those stamps, positions and quaternions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader


def decode_independently(path: Path, topic: str, default_typestore=None):
    """Log times and messages of ``topic`` decoded by rosbags alone."""
    out = []
    with AnyReader([path], default_typestore=default_typestore) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, log_ns, raw in reader.messages(connections=conns):
            out.append((log_ns, reader.deserialize(raw, conn.msgtype)))
    return out


def pose_of(msg):
    """Header stamp [ns], position and quaternion of a deserialized pose message (the reference decode)."""
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    body = {"PoseStamped": lambda m: (m.pose.position, m.pose.orientation),
            "PointStamped": lambda m: (m.point, None), "Vector3Stamped": lambda m: (m.vector, None),
            "TransformStamped": lambda m: (m.transform.translation, m.transform.rotation),
            "Odometry": lambda m: (m.pose.pose.position, m.pose.pose.orientation)}[type(msg).__name__.split("__")[-1]]
    p, q = body(msg)
    return stamp, [p.x, p.y, p.z], [np.nan] * 4 if q is None else [q.x, q.y, q.z, q.w]


def assert_read_as_rosbags_decodes(reader, path, topic="/mocap/drone/pose"):
    """``reader.read(path)``'s pose is rosbags' own decode of ``topic``, bit for bit; the log."""
    ref = [pose_of(m) for _, m in decode_independently(path, topic)]
    log = reader.read(path)
    np.testing.assert_array_equal(log.pose.t_ns, [s for s, _, _ in ref])
    np.testing.assert_array_equal(log.pose.position, [p for _, p, _ in ref])
    np.testing.assert_array_equal(log.pose.quaternion, [q for _, _, q in ref])
    return log
