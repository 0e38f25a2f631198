"""PX4 ULog flight logs (``.ulg``) of a flight, as :mod:`sysid.data.logs.ulog` reads them.

The writer produces a valid ULog (header, flag bits, format, info, parameter,
add-logged, logging and data messages; see the PX4 "ULog File Format" spec) of
what a PX4 offboard step flight logs: ``vehicle_local_position``,
``trajectory_setpoint`` and ``vehicle_attitude``.  It is deterministic: no wall
clock, fixed order, byte-identical output for the same flight.
"""

from __future__ import annotations

import json
import os
import struct

import numpy as np

from sysid import __version__
from sysid.atomic import atomic_file
from sysid.data.logs.ulog import FRAME, MAGIC, POSE_TOPICS, REFERENCE_TOPICS, split_name, topic_name

SYNC_MAGIC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"
_NUMPY = {"uint64_t": "<u8", "int64_t": "<i8", "uint32_t": "<u4", "int32_t": "<i4", "uint16_t": "<u2",
          "int16_t": "<i2", "uint8_t": "u1", "int8_t": "i1", "bool": "u1", "char": "S1", "float": "<f4", "double": "<f8"}
_SIZE = {"uint64_t": 8, "int64_t": 8, "uint32_t": 4, "int32_t": 4, "uint16_t": 2, "int16_t": 2,
         "uint8_t": 1, "int8_t": 1, "bool": 1, "char": 1, "float": 4, "double": 8}

_ODOMETRY_V114 = (
    ("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0), ("float", "position", 3), ("float", "q", 4),
    ("float", "velocity", 3), ("float", "angular_velocity", 3), ("float", "position_variance", 3),
    ("float", "orientation_variance", 3), ("float", "velocity_variance", 3), ("uint8_t", "pose_frame", 0),
    ("uint8_t", "velocity_frame", 0), ("uint8_t", "reset_counter", 0), ("int8_t", "quality", 0),
)
_ODOMETRY_V112 = (
    ("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0), ("float", "x", 0), ("float", "y", 0),
    ("float", "z", 0), ("float", "q", 4), ("float", "vx", 0), ("float", "vy", 0), ("float", "vz", 0),
    ("uint8_t", "local_frame", 0), ("uint8_t", "velocity_frame", 0),
)
_LOCAL_POSITION = (
    ("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0), ("float", "x", 0), ("float", "y", 0),
    ("float", "z", 0), ("float", "vx", 0), ("float", "vy", 0), ("float", "vz", 0), ("float", "heading", 0),
    ("bool", "xy_valid", 0), ("bool", "z_valid", 0), ("bool", "v_xy_valid", 0), ("bool", "v_z_valid", 0),
    ("uint8_t", "xy_reset_counter", 0), ("uint8_t", "z_reset_counter", 0),
)
LAYOUTS: dict[str, dict[str, tuple]] = {
    "v1.14": {
        "vehicle_local_position": _LOCAL_POSITION,
        "vehicle_odometry": _ODOMETRY_V114,
        "trajectory_setpoint": (
            ("uint64_t", "timestamp", 0), ("float", "position", 3), ("float", "velocity", 3),
            ("float", "acceleration", 3), ("float", "jerk", 3), ("float", "yaw", 0), ("float", "yawspeed", 0),
        ),
        "vehicle_local_position_setpoint": (
            ("uint64_t", "timestamp", 0), ("float", "x", 0), ("float", "y", 0), ("float", "z", 0), ("float", "vx", 0),
            ("float", "vy", 0), ("float", "vz", 0), ("float", "acceleration", 3), ("float", "thrust", 3),
            ("float", "yaw", 0), ("float", "yawspeed", 0),
        ),
        "vehicle_attitude": (
            ("uint64_t", "timestamp", 0), ("uint64_t", "timestamp_sample", 0), ("float", "q", 4),
            ("float", "delta_q_reset", 4), ("uint8_t", "quat_reset_counter", 0),
        ),
    },
    "v1.12": {
        "vehicle_local_position": _LOCAL_POSITION,
        "vehicle_odometry": _ODOMETRY_V112,
        "trajectory_setpoint": (
            ("uint64_t", "timestamp", 0), ("float", "x", 0), ("float", "y", 0), ("float", "z", 0), ("float", "yaw", 0),
            ("float", "yawspeed", 0), ("float", "vx", 0), ("float", "vy", 0), ("float", "vz", 0),
            ("float", "acceleration", 3), ("float", "jerk", 3), ("float", "thrust", 3),
        ),
        "vehicle_local_position_setpoint": (
            ("uint64_t", "timestamp", 0), ("float", "x", 0), ("float", "y", 0), ("float", "z", 0), ("float", "yaw", 0),
            ("float", "yawspeed", 0), ("float", "vx", 0), ("float", "vy", 0), ("float", "vz", 0),
            ("float", "acc_x", 0), ("float", "acc_y", 0), ("float", "acc_z", 0), ("float", "thrust", 3),
        ),
        "vehicle_attitude": (
            ("uint64_t", "timestamp", 0), ("float", "q", 4), ("float", "delta_q_reset", 4),
            ("uint8_t", "quat_reset_counter", 0),
        ),
    },
}
"""Message layouts the writer uses, per PX4 generation: (type, field, array length or 0), in
PX4's order (largest types first); a ``_padding0`` field rounds each to 8 bytes."""

BOOT_US = 20_000_000
"""ULog time [us since boot] of a written flight's first event (logging starts 20 s after boot)."""
PUBLISH_DELAY_US = 2_000
"""``timestamp`` minus ``timestamp_sample`` of written pose messages [us] (estimator latency)."""
_MOCAP_TOPICS = ("vehicle_mocap_odometry", "vehicle_visual_odometry")


def _padded(layout: tuple) -> tuple:
    size = sum(_SIZE[t] * max(n, 1) for t, _, n in layout)
    pad = -size % 8
    return layout + ((("uint8_t", "_padding0", pad),) if pad else ())


def _format_text(name: str, layout: tuple) -> bytes:
    return (name + ":" + "".join(f"{t}[{n}] {f};" if n else f"{t} {f};" for t, f, n in _padded(layout))).encode()


def _dtype(layout: tuple) -> np.dtype:
    return np.dtype([(f, _NUMPY[t], (n,)) if n else (f, _NUMPY[t]) for t, f, n in layout])


def _msg(kind: str, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog message of {len(payload)} bytes exceeds the 65535-byte limit")
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def _info(kind: str, type_str: str, key: str, value: bytes) -> bytes:
    k = f"{type_str} {key}".encode()
    return _msg(kind, bytes([len(k)]) + k + value)


def _string_info(key: str, value: str) -> bytes:
    v = value.encode()
    return _info("I", f"char[{len(v)}]", key, v)


def origin_ns(flight) -> int:
    """The flight time [ns] written as :data:`BOOT_US`: its first pose frame or setpoint, whichever comes first."""
    times = [np.asarray(t, dtype=np.int64) for t in (flight.t_ns, flight.ref_t_ns)]
    return int(min(int(t.min()) for t in times if t.size))


def to_ulog_us(t_ns, origin: int) -> np.ndarray:
    """Flight times [ns] -> ULog timestamps [us since boot]: ``(t_ns - origin)`` rounded half up to
    microseconds in exact integer arithmetic, plus :data:`BOOT_US`."""
    d = np.asarray(t_ns, dtype=np.int64) - np.int64(origin)
    us = np.floor_divide(d + 500, 1000) + BOOT_US
    if us.size and us.min() < 1:
        raise ValueError(f"a time lies {-(int(us.min()) - BOOT_US) / 1e6:.3f} s before origin, before PX4 booted")
    return us.astype(np.uint64)


def _yaw(q_xyzw: np.ndarray) -> np.ndarray:
    x, y, z, w = q_xyzw.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _records(layout: tuple, n: int, values: dict) -> np.ndarray:
    rec = np.zeros(n, dtype=_dtype(layout))
    for f, v in values.items():
        rec[f] = v
    return rec


def _reference_stream(flight, origin: int, ref_layout, ref_topic: str):
    """The setpoint stream ``(name, multi_id, format name, layout, records)``: position and the
    feed-forward (NaN where the flight has none) in the fields ``ref_layout`` has."""
    ref_us = to_ulog_us(flight.ref_t_ns, origin)
    m = ref_us.size
    rp = np.asarray(flight.ref_position, dtype=float).reshape(m, 3)
    rv = np.full((m, 3), np.nan) if flight.ref_velocity is None else np.asarray(flight.ref_velocity, float).reshape(m, 3)
    ra = np.full((m, 3), np.nan) if flight.ref_acceleration is None else np.asarray(flight.ref_acceleration, float).reshape(m, 3)
    fields = {f for _, f, _ in ref_layout}
    values = {"timestamp": ref_us}
    if "position" in fields:
        values.update(position=rp, velocity=rv, acceleration=ra, jerk=np.nan)
    else:
        values.update(x=rp[:, 0], y=rp[:, 1], z=rp[:, 2], vx=rv[:, 0], vy=rv[:, 1], vz=rv[:, 2])
        if "acceleration" in fields:
            values["acceleration"] = ra
        else:
            values.update(acc_x=ra[:, 0], acc_y=ra[:, 1], acc_z=ra[:, 2])
        if "jerk" in fields:
            values["jerk"] = np.nan
    values.update(yaw=0.0, yawspeed=np.nan)
    if "thrust" in fields:
        values["thrust"] = np.nan
    return ref_topic, 0, ref_topic, ref_layout, _records(ref_layout, m, values)


def write(
    flight,
    path: str | os.PathLike,
    *,
    pose_topics: tuple[str, ...] = ("vehicle_local_position",),
    ref_topic: str = "trajectory_setpoint",
    layout: str = "v1.14",
    extra_topics: bool = True,
) -> None:
    """Write ``flight`` as a PX4 ULog (atomic, deterministic).

    Parameters
    ----------
    flight : sysid.sim.Flight, paper frame (NED, as PX4's local frame)
    path : path of the ``.ulg`` file (replaced only once complete)
    pose_topics : tuple of str, pose topics to write, each one of :data:`POSE_TOPICS`,
        optionally ``name:k`` for instance ``k`` (all carry the same measurement)
    ref_topic : str, one of :data:`REFERENCE_TOPICS`
    layout : str, PX4 message generation, a key of :data:`LAYOUTS` (``v1.12``: older
        ``x, y, z`` fields)
    extra_topics : bool, add ``vehicle_attitude`` (when the flight has an attitude)

    Pose messages are written at every unoccluded frame: ``timestamp_sample`` the
    frame time, ``timestamp`` :data:`PUBLISH_DELAY_US` later (never decreasing);
    times are on PX4's boot clock, the flight's first event at :data:`BOOT_US`
    (:func:`origin_ns`, :func:`to_ulog_us`).  Setpoints
    are written at ``flight.ref_t_ns`` with ``flight.ref_velocity`` /
    ``ref_acceleration`` as feed-forward, NaN where the flight has none (PX4's
    "not controlled"); NaN ``ref_position`` rows are written as they are
    (velocity-controlled phases).
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout {layout!r} is not one of {', '.join(LAYOUTS)}")
    if ref_topic not in REFERENCE_TOPICS:
        raise ValueError(f"ref_topic {ref_topic!r} is not one of {', '.join(REFERENCE_TOPICS)}")
    lay = LAYOUTS[layout]
    streams = []  # (name, multi_id, format name, records (n,) structured)

    pos = np.asarray(flight.position, dtype=float)
    quat = np.asarray(flight.quaternion, dtype=float)
    has_q = bool(np.isfinite(quat).any())
    ok = np.all(np.isfinite(pos), axis=1) & (np.all(np.isfinite(quat), axis=1) if has_q else True)
    origin = origin_ns(flight)
    sample_us = to_ulog_us(np.asarray(flight.t_ns)[ok], origin)
    pub_us = np.maximum.accumulate(sample_us + np.uint64(PUBLISH_DELAY_US)) if sample_us.size else sample_us
    p, q = pos[ok], quat[ok]
    v = np.asarray(flight.truth_velocity, dtype=float)[ok]
    q_wxyz = q[:, [3, 0, 1, 2]] if has_q else np.full((p.shape[0], 4), np.nan)
    n = p.shape[0]
    for name in pose_topics:
        base, inst = split_name(name)
        if base not in POSE_TOPICS:
            raise ValueError(f"pose topic {name!r} is not one of {', '.join(POSE_TOPICS)}")
        if base == "vehicle_local_position":
            values = {"timestamp": pub_us, "timestamp_sample": sample_us, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                      "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2], "heading": _yaw(q) if has_q else np.nan,
                      "xy_valid": 1, "z_valid": 1, "v_xy_valid": 1, "v_z_valid": 1}
            streams.append((base, inst, base, lay[base], _records(lay[base], n, values)))
        else:
            odo = lay["vehicle_odometry"]
            if layout == "v1.14":
                values = {"timestamp": pub_us, "timestamp_sample": sample_us, "position": p, "q": q_wxyz,
                          "velocity": np.nan, "angular_velocity": np.nan, "position_variance": 1e-6,
                          "orientation_variance": 1e-4, "velocity_variance": np.nan, "pose_frame": 1,
                          "velocity_frame": 0, "quality": 100}
            else:
                values = {"timestamp": pub_us, "timestamp_sample": sample_us, "x": p[:, 0], "y": p[:, 1], "z": p[:, 2],
                          "q": q_wxyz, "vx": np.nan, "vy": np.nan, "vz": np.nan, "local_frame": 0, "velocity_frame": 0}
            streams.append((base, inst, base, odo, _records(odo, n, values)))

    streams.append(_reference_stream(flight, origin, lay[ref_topic], ref_topic))

    if extra_topics and has_q:
        att = lay["vehicle_attitude"]
        values = {"timestamp": pub_us, "q": q_wxyz, "delta_q_reset": 0.0}
        if "timestamp_sample" in {f for _, f, _ in att}:
            values["timestamp_sample"] = sample_us
        streams.append(("vehicle_attitude", 0, "vehicle_attitude", att, _records(att, n, values)))

    names = [topic_name(s[0], s[1]) for s in streams]
    if len(set(names)) != len(names):
        raise ValueError(f"a topic is written twice: {', '.join(names)}")
    with atomic_file(path, "wb") as fh:
        fh.write(_encode(flight, streams, layout))


def _encode(flight, streams, layout: str) -> bytes:
    stamps = [s[4]["timestamp"].astype(np.uint64) for s in streams]
    start = int(min((int(t.min()) for t in stamps if t.size), default=BOOT_US))
    out = bytearray(MAGIC + b"\x01" + struct.pack("<Q", start))
    out += _msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    formats = {}
    for _, _, fmt_name, lay, _ in streams:
        formats.setdefault(fmt_name, lay)
    for fmt_name in sorted(formats):
        out += _msg("F", _format_text(fmt_name, formats[fmt_name]))
    out += _string_info("sys_name", "PX4")
    out += _string_info("ver_hw", "SITL")
    out += _string_info("sys_os_name", "sysid-sim")
    out += _string_info("sysid_writer", f"sysid-geofence/{__version__} (sysid.data.writers.ulog, layout {layout})")
    out += _string_info("sysid_frame", FRAME)
    meta = json.dumps(getattr(flight, "meta", {}) or {}, sort_keys=True, separators=(",", ":"), default=str)
    if len(meta) < 60000:
        out += _string_info("sysid_flight", meta)
    out += _info("I", "int32_t", "time_ref_utc", struct.pack("<i", 0))
    out += _info("P", "int32_t", "SDLOG_MODE", struct.pack("<i", 0))
    out += _info("P", "int32_t", "SDLOG_PROFILE", struct.pack("<i", 1))
    for msg_id, (base, inst, _, _, _) in enumerate(streams):
        out += _msg("A", struct.pack("<BH", inst, msg_id) + base.encode())
    scenario = (getattr(flight, "meta", {}) or {}).get("scenario", "unnamed")
    seed = (getattr(flight, "meta", {}) or {}).get("seed", "?")
    out += _msg("L", struct.pack("<BQ", ord("6"), start) + f"[sysid] simulated flight, scenario {scenario}, seed {seed}".encode())
    t_all = np.concatenate(stamps)
    which = np.concatenate([np.full(t.size, i) for i, t in enumerate(stamps)])
    index = np.concatenate([np.arange(t.size) for t in stamps])
    order = np.lexsort((index, which, t_all))
    rows = [s[4].tobytes() for s in streams]
    sizes = [s[4].dtype.itemsize for s in streams]
    heads = [struct.pack("<HBH", sizes[i] + 2, ord("D"), i) for i in range(len(streams))]
    last_sync = None
    for i, k in zip(which[order].tolist(), index[order].tolist()):
        t = int(stamps[i][k])
        if last_sync is None or t - last_sync >= 1_000_000:
            out += _msg("S", SYNC_MAGIC)
            last_sync = t
        out += heads[i] + rows[i][k * sizes[i]:(k + 1) * sizes[i]]
    return bytes(out)
