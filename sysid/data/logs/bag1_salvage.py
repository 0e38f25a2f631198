"""Salvaging a truncated ROS 1 bag: the messages of its complete chunks, re-indexed.

A ROS 1 bag (format 2.0) keeps its index (connection records and chunk infos)
at the end of the file, so a recording killed mid-write cannot be opened.  Its
records can still be walked from the start: a chunk record holds connection
records and message data records, followed by its index records.  Every chunk
read in full is kept; the first record that runs past the end of the file
stops the walk.  The kept connections and messages are written to a new,
indexed bag with rosbags' writer, which rosbags then reads as usual.

Record layout (ROS wiki, "Bags/Format/2.0")::

    uint32 header_len, header (uint32 field_len, "name=value")*, uint32 data_len, data

``op`` 0x02 message data (``conn``, ``time``), 0x03 bag header, 0x04 index data,
0x05 chunk (``compression`` none | bz2 | lz4, ``size``), 0x06 chunk info, 0x07 connection.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from sysid.errors import LogFormatError

MAGIC = b"#ROSBAG V2.0\n"
_OP_MSG, _OP_CHUNK, _OP_CONN = 0x02, 0x05, 0x07


@dataclass(frozen=True)
class Salvage:
    """What the walk kept: connections ``{id: (topic, type, md5sum, msgdef, callerid, latching)}``,
    messages ``[(conn id, time [ns], data)]``, chunks read in full, and the byte the file is cut at."""

    connections: dict
    messages: list
    chunks: int
    cut_at: int


def _fields(buf: bytes) -> dict[str, bytes]:
    out = {}
    at = 0
    while at + 4 <= len(buf):
        (n,) = struct.unpack_from("<I", buf, at)
        item = buf[at + 4 : at + 4 + n]
        if len(item) < n or b"=" not in item:
            raise ValueError("bad header field")
        name, _, value = item.partition(b"=")
        out[name.decode("ascii", "replace")] = value
        at += 4 + n
    return out


def _records(buf: bytes, start: int = 0):
    """``(offset, header fields, data)`` of the complete records of ``buf``; stops at the first incomplete one."""
    at = start
    while at + 4 <= len(buf):
        (hlen,) = struct.unpack_from("<I", buf, at)
        if at + 4 + hlen + 4 > len(buf):
            return
        header = _fields(buf[at + 4 : at + 4 + hlen])
        (dlen,) = struct.unpack_from("<I", buf, at + 4 + hlen)
        end = at + 8 + hlen + dlen
        if end > len(buf):
            return
        yield at, header, buf[at + 8 + hlen : end], end
        at = end


def _decompress(path: str, compression: str, data: bytes, size: int) -> bytes:
    if compression == "none":
        return data
    if compression == "bz2":
        import bz2

        return bz2.decompress(data)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise LogFormatError(path, f"unsupported ROS 1 bag chunk compression {compression!r}")


def walk(path: str | Path) -> Salvage:
    """Walk the records of a (truncated) ROS 1 bag and keep what its complete chunks hold."""
    path_s = str(path)
    buf = Path(path).read_bytes()
    if not buf.startswith(MAGIC):
        raise LogFormatError(path_s, "not a ROS 1 bag (no #ROSBAG V2.0 line)")
    conns: dict = {}
    msgs: list = []
    chunks = 0
    cut = len(buf)
    end = len(MAGIC)
    try:
        for at, header, data, end in _records(buf, len(MAGIC)):
            op = header.get("op", b"\x00")[0]
            if op == _OP_CONN:
                _connection(conns, header, data)
            elif op == _OP_CHUNK:
                inner = _decompress(path_s, header.get("compression", b"none").decode(), data,
                                    struct.unpack("<I", header.get("size", b"\0\0\0\0"))[0])
                for _, h, d, _ in _records(inner):
                    o = h.get("op", b"\x00")[0]
                    if o == _OP_CONN:
                        _connection(conns, h, d)
                    elif o == _OP_MSG:
                        (cid,) = struct.unpack("<I", h["conn"])
                        sec, nsec = struct.unpack("<II", h["time"])
                        msgs.append((cid, sec * 1_000_000_000 + nsec, bytes(d)))
                chunks += 1
        cut = end
    except (ValueError, KeyError, struct.error, OSError) as exc:
        raise LogFormatError(path_s, f"corrupt ROS 1 bag record ({exc})") from None
    return Salvage(conns, msgs, chunks, cut)


def _connection(conns: dict, header: dict, data: bytes) -> None:
    (cid,) = struct.unpack("<I", header["conn"])
    f = _fields(data)
    conns.setdefault(cid, (
        header.get("topic", f.get("topic", b"")).decode(), f["type"].decode(), f.get("md5sum", b"").decode(),
        f.get("message_definition", b"").decode(), f.get("callerid", b"").decode() or None,
        int(f["latching"].decode()) if f.get("latching", b"").strip().isdigit() else None,
    ))  # fmt: skip


def rewrite(salvage: Salvage, out: Path) -> int:
    """Write the salvaged connections and messages to the indexed bag ``out``; the number of messages written."""
    from rosbags.rosbag1 import Writer

    from sysid.data.logs.rosmsg import normalize_type

    with Writer(out) as writer:
        ids = {}
        for cid, (topic, msgtype, md5, msgdef, callerid, latching) in sorted(salvage.connections.items()):
            ids[cid] = writer.add_connection(topic, normalize_type(msgtype), msgdef=msgdef, md5sum=md5,
                                             callerid=callerid, latching=latching)
        n = 0
        for cid, t, data in sorted(salvage.messages, key=lambda m: m[1]):
            if cid in ids:
                writer.write(ids[cid], t, data)
                n += 1
    return n
