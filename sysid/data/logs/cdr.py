"""Bulk encoding and decoding of fixed-layout ROS 2 CDR messages with numpy.

A ROS 2 message on the wire is a 4-byte encapsulation header (``00 01 00 00``
for little-endian CDR) followed by the fields, each aligned to its own size
relative to the end of the encapsulation header.  The stamped geometry types
(``PoseStamped``, ``PointStamped``, ``Vector3Stamped``, ``TransformStamped``, ``Odometry``) are
fixed-layout except for their frame id strings: once the string lengths are
known, every float64 sits at a known offset.  So a batch of messages of equal
length and equal string lengths is one structured numpy array -- no per-message
Python work.

Layout after the encapsulation header (offsets relative to it)::

    0   int32  header.stamp.sec
    4   uint32 header.stamp.nanosec
    8   uint32 len(frame_id) incl. NUL, then the characters
        [uint32 len(child_frame_id) incl. NUL, characters]   (TransformStamped, Odometry)
    align 8: float64 fields (see :data:`LAYOUTS`)

Anything that does not match (big-endian, another encapsulation, a corrupt
length) is reported as not decoded, for the caller's generic decoder.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from sysid.data.logs import rosmsg

ENCAPSULATION_LE = b"\x00\x01\x00\x00"
_ENC = 4  # encapsulation header size [bytes]


@dataclass(frozen=True)
class Layout:
    """Fixed layout of a stamped message type.

    Attributes
    ----------
    type_name : str, ROS 2 type name
    n_strings : int, strings after the stamp (frame_id [, child_frame_id])
    n_doubles : int, float64 values after the strings (the whole rest of the message)
    fields : dict, name -> (first, count) index range into those float64 values
    """

    type_name: str
    n_strings: int
    n_doubles: int
    fields: dict

    @property
    def n_read(self) -> int:
        """Number of leading float64 values the fields need."""
        return max(a + n for a, n in self.fields.values())


LAYOUTS: dict[str, Layout] = {
    rosmsg.POSE_STAMPED: Layout(rosmsg.POSE_STAMPED, 1, 7, {"position": (0, 3), "quaternion": (3, 4)}),
    rosmsg.POINT_STAMPED: Layout(rosmsg.POINT_STAMPED, 1, 3, {"position": (0, 3)}),
    rosmsg.VECTOR3_STAMPED: Layout(rosmsg.VECTOR3_STAMPED, 1, 3, {"position": (0, 3)}),
    rosmsg.TRANSFORM_STAMPED: Layout(rosmsg.TRANSFORM_STAMPED, 2, 7, {"position": (0, 3), "quaternion": (3, 4)}),
    # pose (7), pose covariance (36), twist (6), twist covariance (36)
    rosmsg.ODOMETRY: Layout(rosmsg.ODOMETRY, 2, 85, {"position": (0, 3), "quaternion": (3, 4)}),
}
"""The fixed-layout types decoded in bulk, by ROS 2 type name."""


@dataclass(frozen=True)
class Decoded:
    """Result of :func:`decode`.

    Attributes
    ----------
    stamp_ns : ndarray (n,), int64, header stamps [ns] (0 where not decoded)
    values : ndarray (n, k), float64, the layout's leading float64 values (NaN where not decoded)
    ok : ndarray (n,), bool, which rows matched the fixed layout
    frame_ids : tuple of str, distinct header frame ids among the decoded rows
    """

    stamp_ns: np.ndarray
    values: np.ndarray
    ok: np.ndarray
    frame_ids: tuple[str, ...]

    def field(self, name: str, layout: Layout) -> np.ndarray:
        """Columns of field ``name`` (e.g. ``position`` -> (n, 3))."""
        first, count = layout.fields[name]
        return self.values[:, first : first + count]


def _align(offset: int, n: int) -> int:
    return (offset + n - 1) // n * n


def distinct(a: np.ndarray) -> np.ndarray:
    """Distinct values (rows, for 2-d ``a``) of ``a``; cheap when they are all equal."""
    if a.shape[0] == 0 or np.all(a == a[:1]):
        return a[:1]
    return np.unique(a, axis=0)


def _u32(rows: np.ndarray, at: int) -> np.ndarray:
    return np.ascontiguousarray(rows[:, at : at + 4]).view("<u4").ravel()


def stamp_ns(sec: np.ndarray, nanosec: np.ndarray) -> np.ndarray:
    """Header stamps [ns] (n,) int64 of the ``sec`` and ``nanosec`` fields."""
    return sec.astype(np.int64) * 1_000_000_000 + nanosec.astype(np.int64)


def decode(type_name: str, rows: np.ndarray) -> Decoded:
    """Decode a batch of equal-length CDR messages of a fixed-layout type.

    Parameters
    ----------
    type_name : str, message type (either spelling), a key of :data:`LAYOUTS`
    rows : ndarray (n, L), uint8, one serialized message per row, encapsulation header included

    Returns
    -------
    Decoded
        Rows that do not match the layout have ``ok`` False (decode them generically).
    """
    layout = LAYOUTS[rosmsg.normalize_type(type_name)]
    rows = np.asarray(rows, dtype=np.uint8)
    n, length = rows.shape
    k = layout.n_read
    stamp = np.zeros(n, dtype=np.int64)
    values = np.full((n, k), np.nan)
    ok = np.zeros(n, dtype=bool)
    frame_ids: list[str] = []
    min_len = _ENC + 8 + 4 * layout.n_strings + 8 * layout.n_doubles
    if n == 0 or length < min_len:
        return Decoded(stamp, values, ok, ())
    good = np.all(rows[:, :4] == np.frombuffer(ENCAPSULATION_LE, np.uint8), axis=1)
    # Group rows by their string lengths: within a group every offset is fixed.
    keys = []
    at = np.full(n, _ENC + 8, dtype=np.int64)
    for _ in range(layout.n_strings):
        slen = np.zeros(n, dtype=np.int64)
        # string length field position varies only across groups; read it per distinct position
        for pos in distinct(at[good]).tolist():
            sel = good & (at == pos)
            if pos + 4 > length:
                good &= ~sel
                continue
            slen[sel] = _u32(rows, int(pos))[sel]
        good &= (slen >= 1) & (at + 4 + slen <= length)
        keys.append(slen)
        at = np.where(good, ((at + 4 + slen - _ENC + 3) // 4) * 4 + _ENC, at)
    if not np.any(good):
        return Decoded(stamp, values, ok, ())
    key = np.stack(keys, axis=1)
    for combo in distinct(key[good]).tolist():
        sel = good & np.all(key == combo, axis=1)
        pos = _ENC + 8
        str_ends = []
        for slen in combo:
            pos = _align(pos - _ENC, 4) + _ENC
            str_ends.append(pos + 4 + int(slen) - 1)  # index of the NUL terminator
            pos += 4 + int(slen)
        first = _align(pos - _ENC, 8) + _ENC
        if first + 8 * layout.n_doubles != length:
            continue
        whole = bool(sel.all())  # the usual batch: one layout throughout, no copy of the rows
        block = rows if whole else rows[sel]
        terminated = np.all(block[:, str_ends] == 0, axis=1)
        rec = np.ascontiguousarray(block).reshape(-1).view(record_dtype(length, first, k))
        if whole and terminated.all():
            stamp[:] = stamp_ns(rec["sec"], rec["nanosec"])
            values[:] = rec["v"]
            ok[:] = True
        else:
            idx = np.flatnonzero(sel)[terminated]
            stamp[idx] = stamp_ns(rec["sec"][terminated], rec["nanosec"][terminated])
            values[idx] = rec["v"][terminated]
            ok[idx] = True
        if np.any(terminated):
            start = _ENC + 8 + 4
            names = block[terminated, start : start + int(combo[0]) - 1]
            unique_names = distinct(names)
            for name in unique_names:
                frame_ids.append(bytes(name).decode("utf-8", "replace"))
    return Decoded(stamp, values, ok, tuple(dict.fromkeys(frame_ids)))


def float_offset(type_name: str, row: np.ndarray) -> int | None:
    """Offset [bytes] of the float64 block in one message ``row`` (L,) uint8 when it matches
    the fixed layout (the checks of :func:`decode`), else None.

    Every message whose bytes before that offset equal this row's, header stamp
    (bytes 4-11) aside, and whose length is the same, matches the layout with the same
    offsets: the checks read only those bytes and the length.
    """
    d = decode(type_name, np.asarray(row, dtype=np.uint8)[None, :])
    if not d.ok[0]:
        return None
    layout = LAYOUTS[rosmsg.normalize_type(type_name)]
    return int(row.size) - 8 * layout.n_doubles


def record_dtype(length: int, first: int, n_doubles: int) -> np.dtype:
    """Structured dtype of one message of ``length`` bytes: header stamp and the float64 block at ``first``."""
    return np.dtype(
        {
            "names": ["sec", "nanosec", "v"],
            "formats": ["<i4", "<u4", ("<f8", (n_doubles,))],
            "offsets": [_ENC, _ENC + 4, first],
            "itemsize": length,
        }
    )


def encode(
    type_name: str,
    stamp_ns: np.ndarray,
    values: np.ndarray,
    frame_id: str = "world",
    child_frame_id: str = "",
) -> np.ndarray:
    """Serialize a batch of fixed-layout messages.

    Parameters
    ----------
    type_name : str, a key of :data:`LAYOUTS` (either spelling)
    stamp_ns : ndarray (n,), int64, header stamps [ns]
    values : ndarray (n, n_doubles), float64, every float64 of the message in order
        (e.g. PoseStamped: position x, y, z, orientation x, y, z, w)
    frame_id, child_frame_id : str, header frame id and (for TransformStamped, Odometry) child frame

    Returns
    -------
    ndarray (n, L), uint8: one little-endian CDR message per row, encapsulation header included
    """
    layout = LAYOUTS[rosmsg.normalize_type(type_name)]
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    n = stamp_ns.size
    if values.shape != (n, layout.n_doubles):
        raise ValueError(f"values must have shape ({n}, {layout.n_doubles}) for {layout.type_name}, got {values.shape}")
    strings = [frame_id, child_frame_id][: layout.n_strings]
    prefix = bytearray()
    pos = 8
    for s in strings:
        raw = s.encode("utf-8") + b"\x00"
        pad = _align(pos, 4) - pos
        prefix += b"\x00" * pad + struct.pack("<I", len(raw)) + raw
        pos += pad + 4 + len(raw)
    first = _align(pos, 8)
    prefix += b"\x00" * (first - pos)
    length = _ENC + first + 8 * layout.n_doubles
    out = np.zeros((n, length), dtype=np.uint8)
    out[:, :_ENC] = np.frombuffer(ENCAPSULATION_LE, np.uint8)
    out[:, _ENC + 8 : _ENC + first] = np.frombuffer(bytes(prefix), np.uint8)
    rec = out.reshape(-1).view(record_dtype(length, _ENC + first, layout.n_doubles))
    sec = np.floor_divide(stamp_ns, 1_000_000_000)
    rec["sec"] = sec.astype(np.int32)
    rec["nanosec"] = (stamp_ns - sec * 1_000_000_000).astype(np.uint32)
    rec["v"] = values
    return out


class CdrWriter:
    """Serializer for the variable-layout messages (strings, sequences): little-endian CDR.

    Offsets are aligned relative to the end of the encapsulation header.
    """

    def __init__(self) -> None:
        self._buf = bytearray(ENCAPSULATION_LE)

    def _pad(self, n: int) -> None:
        self._buf += b"\x00" * ((-(len(self._buf) - _ENC)) % n)

    def _put(self, fmt: str, size: int, *vals) -> "CdrWriter":
        self._pad(size)
        self._buf += struct.pack("<" + fmt, *vals)
        return self

    def int8(self, v: int) -> "CdrWriter":
        return self._put("b", 1, v)

    def int32(self, v: int) -> "CdrWriter":
        return self._put("i", 4, v)

    def uint32(self, v: int) -> "CdrWriter":
        return self._put("I", 4, v)

    def float64(self, *vs: float) -> "CdrWriter":
        for v in vs:
            self._put("d", 8, v)
        return self

    def string(self, s: str) -> "CdrWriter":
        raw = s.encode("utf-8") + b"\x00"
        self.uint32(len(raw))
        self._buf += raw
        return self

    def stamp(self, t_ns: int) -> "CdrWriter":
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        return self.int32(sec).uint32(nsec)

    def getvalue(self) -> bytes:
        return bytes(self._buf)


class CdrBatch:
    """Serializer of ``n`` variable-layout messages (strings, sequences) of one structure at once:
    little-endian CDR, the bytes :class:`CdrWriter` writes message by message.

    The methods are :class:`CdrWriter`'s; a value is a scalar (the same in every message) or an
    array of one value per message (``(n,)``; ``float64`` also takes ``(n, m)``: ``m`` consecutive
    values).  Strings and sequence lengths are scalars, so every field sits at the same offset in
    every message and a column is written into all ``n`` rows by one numpy assignment.
    """

    def __init__(self, n: int) -> None:
        self.n = int(n)
        self._const = bytearray(ENCAPSULATION_LE)
        self._cols: list[tuple[int, str, np.ndarray]] = []  # (offset, dtype, values (n,))

    def _pad(self, n: int) -> None:
        self._const += b"\x00" * ((-(len(self._const) - _ENC)) % n)

    def _put(self, fmt: str, size: int, *vals) -> "CdrBatch":
        for v in vals:
            self._pad(size)
            if np.ndim(v) == 0:
                self._const += struct.pack("<" + fmt, v)
                continue
            v = np.asarray(v)
            if v.shape != (self.n,):
                raise ValueError(f"a per-message value must have shape ({self.n},), got {v.shape}")
            self._cols.append((len(self._const), f"<{fmt}", v))
            self._const += b"\x00" * size
        return self

    def int8(self, v) -> "CdrBatch":
        return self._put("b", 1, v)

    def int32(self, v) -> "CdrBatch":
        return self._put("i", 4, v)

    def uint32(self, v) -> "CdrBatch":
        return self._put("I", 4, v)

    def float64(self, *vs) -> "CdrBatch":
        for v in vs:
            if np.ndim(v) == 2:
                self._put("d", 8, *np.asarray(v, dtype=np.float64).T)
            else:
                self._put("d", 8, v)
        return self

    def string(self, s: str) -> "CdrBatch":
        raw = s.encode("utf-8") + b"\x00"
        self.uint32(len(raw))
        self._const += raw
        return self

    def stamp(self, t_ns) -> "CdrBatch":
        t_ns = np.asarray(t_ns, dtype=np.int64)
        sec = np.floor_divide(t_ns, 1_000_000_000)
        return self.int32(sec).uint32(t_ns - sec * 1_000_000_000)

    def rows(self) -> np.ndarray:
        """The messages, (n, L) uint8: one per row, encapsulation header included."""
        out = np.empty((self.n, len(self._const)), dtype=np.uint8)
        out[:] = np.frombuffer(bytes(self._const), np.uint8)
        for at, fmt, v in self._cols:
            size = np.dtype(fmt).itemsize
            if fmt in ("<i", "<I") and np.any((v < np.iinfo(fmt).min) | (v > np.iinfo(fmt).max)):
                raise struct.error(f"a value of {fmt!r} is out of its range")
            out[:, at : at + size] = v.astype(fmt).view(np.uint8).reshape(self.n, size)
        return out

    def getvalue(self) -> list[bytes]:
        """The messages as bytes, one per message."""
        return [r.tobytes() for r in self.rows()]

