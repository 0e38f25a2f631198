"""Salvaging a ROS 1 bag rosbags cannot read: a recording cut short, or a damaged file.

A ROS 1 bag (format 2.0) keeps its index (connection records and chunk infos)
at the end of the file, so a recording killed mid-write cannot be opened, and a
damaged byte in a record header stops rosbags.  The records can still be walked
from the start: a chunk record holds connection records and message data
records, followed by one index data record per connection listing the time and
offset of each of its messages in the chunk.  The walk keeps every message that
parses and that the index of its chunk lists at the same offset and time; a
record that does not parse is stepped over by searching for the next valid
record header.  The index data records, and the chunk infos of the index
section, tell exactly what a damaged place held (:class:`sysid.data.logs.salvage.Loss`).
The kept connections and messages are written to a new, indexed bag with
rosbags' writer, which rosbags then reads as usual.

A file is cut (a recording stopped mid-write) when its last record runs past its
end and no chunk, index data or chunk info record follows the last one read;
then every complete chunk is kept, and what the incomplete one held is counted
where it can be (an uncompressed chunk).  Any other unreadable place is damage.

Record layout (ROS wiki, "Bags/Format/2.0")::

    uint32 header_len, header (uint32 field_len, "name=value")*, uint32 data_len, data

``op`` 0x02 message data (``conn``, ``time``), 0x03 bag header, 0x04 index data
(``ver``, ``conn``, ``count``; data: ``count`` x (uint32 sec, uint32 nsec, uint32 offset)),
0x05 chunk (``compression`` none | bz2 | lz4, ``size``), 0x06 chunk info (``chunk_pos``,
``start_time``, ``end_time``, ``count``; data: ``count`` x (uint32 conn, uint32 count)),
0x07 connection.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

from sysid.errors import LogFormatError
from sysid.data.logs.salvage import Loss

MAGIC = b"#ROSBAG V2.0\n"
_OP_MSG, _OP_HEADER, _OP_INDEX, _OP_CHUNK, _OP_CHUNK_INFO, _OP_CONN = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_TOP = (_OP_INDEX, _OP_CHUNK, _OP_CHUNK_INFO, _OP_CONN)
"""Record types found at the top level of a bag after its header."""
_BACK = 512
"""Longest distance searched back from an ``op=`` field to the start of its header [bytes]."""


@dataclass(frozen=True)
class Salvage:
    """What the walk kept and lost.

    Attributes
    ----------
    connections : dict, id -> (topic, type, md5sum, msgdef, callerid, latching)
    messages : list of (conn id, time [ns], data)
    chunks : int, chunks read
    cut_at : int or None, byte where a cut recording ends (None: the file is whole)
    losses : list of :class:`sysid.data.logs.salvage.Loss`, damaged places (``count`` 0: nothing lost)
    cut_chunk : Loss or None, what the chunk a cut left incomplete held
    """

    connections: dict
    messages: list
    chunks: int
    cut_at: int | None
    losses: list = field(default_factory=list)
    cut_chunk: Loss | None = None


def _fields(buf, op: bool = True) -> dict[str, bytes] | None:
    """The ``name=value`` fields of a record header (``op``: it must hold a one-byte ``op``, else of
    a connection record's data); None unless ``buf`` is exactly such fields."""
    out = {}
    at, n_buf = 0, len(buf)
    while at < n_buf:
        if at + 4 > n_buf:
            return None
        (n,) = struct.unpack_from("<I", buf, at)
        item = bytes(buf[at + 4 : at + 4 + n])
        if n < 2 or len(item) < n or b"=" not in item[1:]:
            return None
        name, _, value = item.partition(b"=")
        out[name.decode("ascii", "replace")] = value
        at += 4 + n
    return out if not op or len(out.get("op", b"")) == 1 else None


def _record(buf, at: int):
    """``(op, header fields, data start, end)`` of the record at ``at``; ``"past"`` when its header
    is valid but it runs past the end of ``buf``; None when no valid record starts there."""
    n = len(buf)
    if at + 8 > n:
        return "past" if at < n else None
    (hlen,) = struct.unpack_from("<I", buf, at)
    if hlen < 7 or at + 4 + hlen > n:
        return "past" if hlen >= 7 and _plausible_cut(buf, at) else None
    header = _fields(buf[at + 4 : at + 4 + hlen])
    if header is None:
        return None
    if at + 8 + hlen > n:
        return "past"
    (dlen,) = struct.unpack_from("<I", buf, at + 4 + hlen)
    end = at + 8 + hlen + dlen
    if end > n:
        return "past"
    return header["op"][0], header, at + 8 + hlen, end


def _plausible_cut(buf, at: int) -> bool:
    """Whether the bytes from ``at + 4`` to the end look like the start of a record header (a cut inside it)."""
    buf = buf[at + 4 :]
    at = 0
    while at + 4 <= len(buf):
        (n,) = struct.unpack_from("<I", buf, at)
        item = bytes(buf[at + 4 : at + 4 + n])
        if len(item) < n:
            return b"=" in item or not item
        if n < 2 or b"=" not in item[1:]:
            return False
        at += 4 + n
    return True


def _next_record(buf, start: int, ops=_TOP) -> int | None:
    """Offset of the first valid record of a type in ``ops`` at or after ``start`` (None: none)."""
    q = buf.find(b"op=", start + 8)
    while q >= 0:
        field_at = q - 4
        if field_at >= start + 4 and buf[field_at : field_at + 4] == b"\x04\x00\x00\x00" and q + 3 < len(buf) \
                and buf[q + 3] in ops:
            for s in range(field_at - 4, max(start, field_at - 4 - _BACK) - 1, -1):
                rec = _record(buf, s)
                if isinstance(rec, tuple) and rec[0] in ops and _starts_field(buf, s, field_at):
                    return s
        q = buf.find(b"op=", q + 1)
    return None


def _starts_field(buf, s: int, field_at: int) -> bool:
    """Whether the header of the record at ``s`` has a field starting at ``field_at``."""
    (hlen,) = struct.unpack_from("<I", buf, s)
    at = s + 4
    while at < s + 4 + hlen:
        if at == field_at:
            return True
        (n,) = struct.unpack_from("<I", buf, at)
        at += 4 + n
    return False


def _decompress(path: str, compression: str, data: bytes) -> bytes:
    if compression == "none":
        return bytes(data)
    if compression == "bz2":
        import bz2

        return bz2.decompress(data)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise LogFormatError(path, f"unsupported ROS 1 bag chunk compression {compression!r}")


def _u32(header: dict, name: str) -> int:
    value = header[name]
    if len(value) != 4:
        raise ValueError(f"field {name} is not 4 bytes")
    return struct.unpack("<I", value)[0]


def _time(header: dict, name: str) -> int:
    value = header[name]
    if len(value) != 8:
        raise ValueError(f"field {name} is not 8 bytes")
    sec, nsec = struct.unpack("<II", value)
    return sec * 1_000_000_000 + nsec


@dataclass
class _Chunk:
    """One chunk record found: its byte, the messages parsed from it ``{(conn, offset): (time, data)}``,
    its index ``{conn: [(time, offset)]}`` (the index data records after it), and whether its
    inner records all parsed."""

    at: int
    parsed: dict
    index: dict = field(default_factory=dict)
    whole: bool = True
    why: str = ""


def _inner(chunk: _Chunk, inner: bytes, conns: dict) -> None:
    """Parse the records of a decompressed chunk into ``chunk.parsed``, stepping over damaged ones."""
    at = 0
    while at < len(inner):
        rec = _record(inner, at)
        if not isinstance(rec, tuple) or rec[0] not in (_OP_MSG, _OP_CONN):
            chunk.whole = False
            nxt = _next_record(inner, at + 1, (_OP_MSG, _OP_CONN))
            if nxt is None:
                return
            at = nxt
            continue
        op, header, data_at, end = rec
        try:
            if op == _OP_CONN:
                _connection(conns, header, inner[data_at:end])
            else:
                chunk.parsed[(_u32(header, "conn"), at)] = (_time(header, "time"), bytes(inner[data_at:end]))
        except (KeyError, ValueError, UnicodeDecodeError, struct.error):
            chunk.whole = False
        at = end


def _index_entries(header: dict, data: bytes) -> tuple[int, list]:
    """Connection id and ``[(time [ns], offset)]`` of an index data record."""
    conn, count = _u32(header, "conn"), _u32(header, "count")
    if _u32(header, "ver") != 1 or len(data) != 12 * count:
        raise ValueError("bad index data record")
    entries = []
    for k in range(count):
        sec, nsec, off = struct.unpack_from("<III", data, 12 * k)
        entries.append((sec * 1_000_000_000 + nsec, off))
    return conn, entries


def _chunk_info(header: dict, data: bytes) -> tuple[int, int, int, dict]:
    """``(chunk_pos, start_time, end_time, {conn: count})`` of a chunk info record."""
    pos = struct.unpack("<Q", header["chunk_pos"])[0] if len(header.get("chunk_pos", b"")) == 8 else None
    count = _u32(header, "count")
    if pos is None or _u32(header, "ver") != 1 or len(data) != 8 * count:
        raise ValueError("bad chunk info record")
    counts = dict(struct.unpack_from("<II", data, 8 * k) for k in range(count))
    return pos, _time(header, "start_time"), _time(header, "end_time"), counts


def walk(path: str | Path) -> Salvage:
    """Walk the records of a ROS 1 bag and keep what its readable chunks hold (see the module docstring)."""
    path_s = str(path)
    buf = Path(path).read_bytes()
    if not buf.startswith(MAGIC):
        raise LogFormatError(path_s, "not a ROS 1 bag (no #ROSBAG V2.0 line)")
    conns: dict = {}
    chunks: list[_Chunk] = []
    infos: dict = {}  # chunk_pos -> (start, end, {conn: count})
    gaps: list = []  # (start, stop) of bytes stepped over
    damaged_index: list = []  # bytes of index records that did not parse
    cut_at = chunk_count = index_pos = None
    header_losses = []
    at = len(MAGIC)
    rec = _record(buf, at)
    if isinstance(rec, tuple) and rec[0] == _OP_HEADER:
        at = rec[3]
        try:
            chunk_count = _u32(rec[1], "chunk_count")
            index_pos = struct.unpack("<Q", rec[1]["index_pos"])[0]
        except (KeyError, ValueError, struct.error):
            header_losses.append(Loss(f"bag header at byte {len(MAGIC)}", "is damaged (its fields)", 0))
    else:
        header_losses.append(Loss(f"bag header at byte {len(MAGIC)}", "is not a valid record", 0))
    index_at = None  # where the index section starts: the first connection record after the chunks
    while at < len(buf):
        rec = _record(buf, at)
        if rec == "past" or rec is None:
            nxt = _next_record(buf, at + 1, (_OP_INDEX, _OP_CHUNK, _OP_CHUNK_INFO))
            if nxt is None and rec == "past":
                cut_at = at
                break
            if nxt is None:  # damaged to the end, where a connection record may still start
                nxt = _next_record(buf, at + 1) or len(buf)
            gaps.append((at, nxt))
            at = nxt
            continue
        op, header, data_at, end = rec
        data = buf[data_at:end]
        try:
            if op == _OP_CHUNK:
                chunk = _Chunk(at, {})
                try:
                    inner = _decompress(path_s, header.get("compression", b"none").decode("ascii", "replace"), data)
                except LogFormatError:
                    raise
                except Exception as exc:  # bz2 / lz4 errors: the chunk is lost
                    chunk.whole, chunk.why = False, f"does not decompress ({type(exc).__name__})"
                else:
                    _inner(chunk, inner, conns)
                chunks.append(chunk)
            elif op == _OP_INDEX:
                conn, entries = _index_entries(header, data)
                if chunks:
                    chunks[-1].index[conn] = entries
            elif op == _OP_CONN:
                _connection(conns, header, data)
                if index_at is None:
                    index_at = at
            elif op == _OP_CHUNK_INFO:
                pos, start, stop, counts = _chunk_info(header, data)
                infos[pos] = (start, stop, counts)
        except (KeyError, ValueError, UnicodeDecodeError, struct.error):
            damaged_index.append(at)
        at = end
    cut_chunk = _cut_chunk(buf, cut_at) if cut_at is not None else None
    complete = bool(infos) and (len(infos) == chunk_count or all(c.at in infos for c in chunks))
    messages, losses = _account(chunks, infos, gaps, damaged_index, complete, conns)
    if cut_at is None and index_at is not None and index_pos not in (None, 0) and index_pos != index_at:
        header_losses.append(Loss(f"bag header at byte {len(MAGIC)}", f"says the index starts at byte {index_pos}, "
                                  f"it starts at byte {index_at} (rebuilt from the chunks)", 0))
    losses = header_losses + losses
    return Salvage(conns, messages, sum(1 for c in chunks if c.whole or c.parsed), cut_at, losses, cut_chunk)


def _cut_chunk(buf, at: int) -> Loss | None:
    """What the record a cut left incomplete held: the complete messages of an uncompressed chunk."""
    (hlen,) = struct.unpack_from("<I", buf, at) if at + 4 <= len(buf) else (0,)
    header = _fields(buf[at + 4 : at + 4 + hlen]) if at + 4 + hlen <= len(buf) else None
    if header is None or header["op"][0] != _OP_CHUNK or header.get("compression", b"none") != b"none":
        return Loss(f"record at byte {at}", "is cut by the end of the file")
    chunk = _Chunk(at, {})
    _inner(chunk, buf[at + 8 + hlen :], {})
    times = [t for t, _ in chunk.parsed.values()]
    return Loss(f"chunk at byte {at}", "is cut by the end of the file", len(times),
                min(times, default=None), max(times, default=None))


def _account(chunks, infos, gaps, damaged_index, complete: bool, conns: dict):
    """The messages kept, and one :class:`Loss` per damaged place (see :func:`walk`).

    A chunk's messages are checked against its own index (each listed message must parse at its
    offset with its time); a connection whose index data record is lost is counted against the
    chunk info instead.  Chunk infos of chunks not found count what a damaged stretch held; with
    a ``complete`` index (a chunk info for every chunk), a stretch holding no chunk held no message."""
    messages, losses = [], []
    found = {c.at for c in chunks}
    last_chunk = max(found | set(infos), default=-1)
    for c in chunks:
        info = infos.get(c.at)
        by_conn: dict = {}
        for (cid, off), (t, data) in c.parsed.items():
            by_conn.setdefault(cid, {})[off] = (t, data)
        lost_t: list[int] = []  # times of the messages lost, from the chunk's index
        lost_n, unknown = 0, False  # lost messages counted from the chunk info, without their times
        lo, hi = _time_range(c, info)
        for cid in sorted(set(by_conn) | set(c.index) | set(info[2] if info else ())):
            got = by_conn.get(cid, {})
            if cid in c.index:
                for t, off in c.index[cid]:
                    hit = got.get(off)
                    if hit is not None and (hit[0] == t or lo <= hit[0] <= hi and not lo <= t <= hi):
                        messages.append((cid, hit[0], hit[1]))  # the record, or its index entry damaged
                    else:
                        lost_t.append(t if lo <= t <= hi else min(max(t, lo), hi))
                continue
            if (info is not None and cid not in info[2]) or (info is None and cid not in conns):
                continue  # a connection id read from damaged bytes: no such messages
            messages += [(cid, t, data) for t, data in got.values()]
            if info is not None:
                lost_n += max(info[2][cid] - len(got), 0)
            elif not c.whole:
                unknown = True
        if lost_t or lost_n or unknown or c.why:
            span = lost_t + ([info[0], info[1]] if lost_n else [])
            losses.append(Loss(f"chunk at byte {c.at}", c.why or "holds damaged records",
                               None if unknown else len(lost_t) + lost_n, min(span, default=None),
                               max(span, default=None)))
        elif not c.whole:
            losses.append(Loss(f"chunk at byte {c.at}", "holds damaged records, none of them a message", 0))
    for a, b in gaps:
        held = [v for pos, v in infos.items() if a <= pos < b and pos not in found]
        if held:
            losses.append(Loss(f"bytes {a} to {b}", "do not hold valid records", sum(sum(v[2].values()) for v in held),
                               min(v[0] for v in held), max(v[1] for v in held)))
        elif complete:  # no chunk there: index records, rebuilt from the chunks
            where = "the index section" if a > last_chunk else "index records of the chunk before them"
            losses.append(Loss(f"bytes {a} to {b}", f"do not hold valid records ({where}; rebuilt from the chunks)", 0))
        else:
            losses.append(Loss(f"bytes {a} to {b}", "do not hold valid records"))
    for at in damaged_index:
        losses.append(Loss(f"index record at byte {at}", "is damaged", 0))
    for pos, (start, stop, counts) in infos.items():
        if pos not in found and not any(a <= pos < b for a, b in gaps):
            losses.append(Loss(f"chunk at byte {pos}", "is not where the index says", sum(counts.values()), start, stop))
    return messages, losses


def _time_range(chunk: _Chunk, info) -> tuple[int, int]:
    """The log times a chunk's messages can have [ns]: its chunk info's range, else the range of the
    times its records and its index agree on (every time when they agree on none)."""
    if info is not None and info[0] <= info[1]:
        return info[0], info[1]
    agreed = [t for cid, entries in chunk.index.items() for t, off in entries
              if chunk.parsed.get((cid, off), (None,))[0] == t]
    if agreed:
        return min(agreed), max(agreed)
    return -(1 << 63), (1 << 63) - 1


def _connection(conns: dict, header: dict, data: bytes) -> None:
    cid = _u32(header, "conn")
    f = _fields(data, op=False) or {}
    if "type" not in f:
        raise ValueError("connection record without a type")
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
