"""One streaming pass over an MCAP file, gathering the message bytes of chosen topics.

The file is read record by record, never seeking, so a recording killed
mid-write (no summary, no footer, a half-written chunk) is read up to its last
complete message -- partial zstd/lz4 chunk data is decompressed as far as it
goes -- and :attr:`Scan.truncated_at` says where it stopped.  Each chunk is
decompressed once; message records are located by a walk that verifies runs
of equal-length records (the mocap stream) in one numpy step, and the messages
of the wanted channels are gathered into ``(n, length)`` byte matrices by
strided-window indexing.  Schema, Channel and Metadata records are parsed by
the mcap library's own record classes.

Integrity is checked, not assumed.  A chunk whose decompressed records do not
match its ``uncompressed_crc`` (or that does not decompress) is damage: its
messages are dropped and counted from the MessageIndex records that follow it.
A file that ends with a valid footer is complete, so a record running past its
end is damage too, not a cut: the scan resumes at the next chunk the summary
indexes.  The summary's Statistics record counts the messages the file holds,
so whatever the scan could not read is counted exactly; the data section's CRC
(DataEnd) is checked when the writer set one.  Each damaged place is a
:class:`sysid.data.logs.salvage.Loss` in :attr:`Scan.losses`, for the reader to
judge (:func:`sysid.data.logs.salvage.verdict`).

Progress (an optional :class:`sysid.progress.ProgressSink`) is reported by
bytes of the file, once per chunk; the number of messages the file holds is
estimated from the first chunk, so a short file reports nothing.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from sysid import allocator
from sysid.errors import LogFormatError
from sysid.progress import Progress, SinkLike
from sysid.data.logs import cdr
from sysid.data.logs.salvage import Loss

MAGIC = b"\x89MCAP0\r\n"
CHUNK_SIZE = 1 << 20
"""Chunk size of written files, and the batch size of loose (unchunked) messages [bytes]."""

_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_STATISTICS, _OP_METADATA, _OP_DATA_END = 0x07, 0x08, 0x0B, 0x0C, 0x0F
_FOOTER = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END = 1 + 8 + 4
_REC = struct.Struct("<BQ")
_MSG_HEAD = 2 + 4 + 8 + 8  # channel id, sequence, log time, publish time
_HEAD = np.dtype({"names": ["opcode", "length", "channel", "log"], "formats": ["u1", "<u8", "<u2", "<i8"],
                  "offsets": [0, 1, 9, 15], "itemsize": 9 + _MSG_HEAD})
"""A message record's opcode, record length, channel id and log time (unaligned, as in the file)."""


@dataclass
class Scan:
    """What one pass over an MCAP file found.

    Attributes
    ----------
    schemas : dict, schema id -> mcap.records.Schema
    channels : dict, channel id -> mcap.records.Channel
    metadata : dict, metadata record name -> dict of str
    log_ns : dict, channel id -> list of int64 arrays of log times [ns] (file order)
    rows : dict, channel id -> list of (log_ns (k,), rows) for gathered channels: rows (k, L)
        uint8 for CDR channels (one block per message length), a list of k bytes otherwise;
        or the channel's :class:`CdrSink` when ``gather`` returned one (decoded chunk by chunk)
    warnings : list of str
    n_messages : int, message records read
    profile : str, MCAP header profile (``ros2`` for ROS 2 logs)
    truncated_at : int or None, byte offset of the first incomplete record of a truncated file
    size : int, file size [bytes] (set for a truncated file)
    losses : list of :class:`sysid.data.logs.salvage.Loss`, the damaged places whose messages were dropped
    """

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    log_ns: dict = field(default_factory=dict)
    rows: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    n_messages: int = 0
    profile: str = ""
    truncated_at: int | None = None
    size: int = 0
    losses: list = field(default_factory=list)

    def type_name(self, channel_id: int) -> str:
        ch = self.channels[channel_id]
        schema = self.schemas.get(ch.schema_id)
        return schema.name if schema is not None else ""

    def times(self, channel_id: int) -> np.ndarray:
        parts = self.log_ns.get(channel_id, [])
        return np.concatenate(parts) if parts else np.zeros(0, np.int64)


class CdrSink:
    """The messages of one fixed-layout CDR channel (a key of :data:`cdr.LAYOUTS`), decoded
    chunk by chunk as the scan reaches them, so that only their numbers are kept.

    Attributes (after the scan)
    ---------------------------
    n : int, messages received
    left : list of (index, bytes), the messages that do not match the fixed layout (for a
        generic decoder; their rows hold stamp 0 and NaN values)

    :meth:`arrays` gives log times, header stamps (n,) int64 [ns], positions (n, 3) and
    quaternions (n, 4) (NaN for a position-only type), in the order the scan delivered the
    messages (file order, within a chunk grouped by message length).  The buffers grow by
    doubling; their untouched tail is never written, so it costs address space, not memory.
    """

    def __init__(self, type_name: str):
        self.type_name = type_name
        self.layout = cdr.LAYOUTS[type_name]
        self.n = 0
        self.left: list = []
        self._prefixes: dict = {}  # message length -> fixed bytes of the layout (see _prefix)
        self._cap = 0
        self._log = self._stamp = np.zeros(0, np.int64)
        self._pos = np.zeros((0, 3))
        self._quat = np.zeros((0, 4))

    def _reserve(self, k: int, expect: int) -> None:
        need = self.n + k
        if need <= self._cap:
            return
        cap = max(need, 2 * self._cap, expect, 1 << 12)
        grown = []
        for old in (self._log, self._stamp, self._pos, self._quat):
            new = np.empty((cap, *old.shape[1:]), old.dtype, order="F")  # columns contiguous (frame change)
            new[: self.n] = old[: self.n]
            grown.append(new)
        self._log, self._stamp, self._pos, self._quat = grown
        self._cap = cap

    def _prefix(self, rows: np.ndarray):
        """``(columns, bytes, dtype)`` of the fixed bytes of messages of this length (encapsulation,
        frame id, padding: all before the float64 block but the stamp), taken from the first
        row once it matches the layout; None when it does not (see :func:`cdr.float_offset`)."""
        length = rows.shape[1]
        if length not in self._prefixes:
            first = cdr.float_offset(self.type_name, rows[0])
            if first is None:
                return None  # not cached: a later block may start with a matching row
            cols = np.r_[0:4, 12:first]
            self._prefixes[length] = (cols, rows[0, cols].copy(),
                                      cdr.record_dtype(length, first, self.layout.n_read))
        return self._prefixes[length]

    def add(self, log_ns: np.ndarray, rows: np.ndarray, expect: int = 0) -> None:
        """Decode one block of equal-length messages (k, L) logged at ``log_ns`` (k,);
        ``expect``: the number of messages the channel is expected to hold in all (sizes the buffers).

        The usual block -- every message's fixed bytes equal to those of one that matched the
        layout -- is read through a structured view straight into the buffers; any other goes
        through :func:`cdr.decode` (the same values for the rows both can read)."""
        k = rows.shape[0]
        self._reserve(k, expect)
        sl = slice(self.n, self.n + k)
        prefix = self._prefix(rows) if k else None
        if prefix is not None and bool((rows[:, prefix[0]] == prefix[1]).all()):
            rec = np.ascontiguousarray(rows).reshape(-1).view(prefix[2])
            stamp, values, left = cdr.stamp_ns(rec["sec"], rec["nanosec"]), rec["v"], []
        else:
            d = cdr.decode(self.type_name, rows)
            stamp, values, left = d.stamp_ns, d.values, np.flatnonzero(~d.ok).tolist()
        self._log[sl] = log_ns
        self._stamp[sl] = stamp
        first, count = self.layout.fields["position"]
        self._pos[sl] = values[:, first : first + count]
        if "quaternion" in self.layout.fields:
            first, count = self.layout.fields["quaternion"]
            self._quat[sl] = values[:, first : first + count]
        else:
            self._quat[sl] = np.nan
        for i in left:
            self.left.append((self.n + i, rows[i].tobytes()))
        self.n += k

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(log_ns, stamp_ns, position, quaternion)`` of the messages received (views)."""
        n = self.n
        return self._log[:n], self._stamp[:n], self._pos[:n], self._quat[:n]


def _windows(u8: np.ndarray, length: int) -> np.ndarray:
    """All ``length``-byte windows of ``u8``; indexing rows of it gathers records fast."""
    return np.lib.stride_tricks.sliding_window_view(u8, length)


def _read_record(path: str, cls, body: bytes):
    """Parse one record body with the mcap library's record class ``cls``."""
    from mcap.data_stream import ReadDataStream

    try:
        return cls.read(ReadDataStream(io.BytesIO(body)))
    except Exception as exc:  # struct.error, UnicodeDecodeError, EndOfFile, ...
        raise LogFormatError(path, f"corrupt MCAP {cls.__name__} record ({type(exc).__name__}: {exc})") from None


class _Scanner:
    """Streams one MCAP file; ``gather(channel, schema)`` says whose messages to keep: false
    (none), true (their bytes), or a :class:`CdrSink` that decodes them as they come."""

    def __init__(self, path: str, gather, progress: SinkLike | None = None):
        self.path = path
        self.gather = gather
        self.progress = progress
        self.scan = Scan()
        self._wanted: set[int] = set()
        self._cut = False
        self._bar: Progress | None = None
        self._zstd = None  # zstandard.ZstdDecompressor, made at the first zstd chunk
        self._read = 1.0  # share of the file read when the current block was

    # -- records -------------------------------------------------------------
    def _schema(self, body: bytes) -> None:
        from mcap.records import Schema

        s = _read_record(self.path, Schema, body)
        self.scan.schemas.setdefault(s.id, s)

    def _channel(self, body: bytes) -> None:
        from mcap.records import Channel

        c = _read_record(self.path, Channel, body)
        if c.id in self.scan.channels:
            return
        self.scan.channels[c.id] = c
        keep = self.gather(c, self.scan.schemas.get(c.schema_id))
        if keep:
            self._wanted.add(c.id)
            if isinstance(keep, CdrSink) and c.message_encoding == "cdr":
                self.scan.rows[c.id] = keep

    def _walk(self, buf: bytes) -> np.ndarray:
        """Offsets (n,) of the message records in a block of records.

        Records are walked one by one, except that a stretch of equal-length
        message records (the mocap stream) is verified in one numpy step: if
        every record ``k`` strides along is a message of the same length, the
        stretch is a run of records by induction.
        """
        n = len(buf)
        off = 0
        unpack = _REC.unpack_from
        parts = []
        offs = []
        seen: dict[int, int] = {}
        last_run: dict[int, int] = {}
        heads = None
        count = resume = misses = 0
        prev = -1
        while off + 9 <= n:
            op, ln = unpack(buf, off)
            end = off + 9 + ln
            if end > n:
                break
            if op == _OP_MESSAGE:
                offs.append(off)
                count += 1
                seen[ln] = seen.get(ln, 0) + 1
                repeat, prev = ln == prev, ln
                if repeat and seen[ln] >= 8 and count >= resume and end + 9 + ln <= n:
                    if heads is None:
                        heads = _windows(np.frombuffer(buf, np.uint8), 9)
                    run = self._run(heads, end, ln, n, last_run.get(ln, 16))
                    if run.size < 4:  # lengths vary (e.g. JSON): walk for a while, longer each time
                        misses += 1
                        resume = count + (32 << min(misses, 7))
                    else:
                        misses = 0
                    if run.size:
                        last_run[ln] = run.size
                        parts += [np.asarray(offs, np.int64), run]
                        offs = []
                        off = int(run[-1]) + 9 + ln
                        continue
            elif op == _OP_SCHEMA:
                self._schema(buf[off + 9 : end])
            elif op == _OP_CHANNEL:
                self._channel(buf[off + 9 : end])
            off = end
        parts.append(np.asarray(offs, np.int64))
        return np.concatenate(parts)

    @staticmethod
    def _run(heads: np.ndarray, off: int, ln: int, n: int, guess: int) -> np.ndarray:
        """Offsets of the longest run of message records of length ``ln`` starting at ``off``."""
        stride = 9 + ln
        pattern = np.frombuffer(_REC.pack(_OP_MESSAGE, ln), np.uint8)
        window = max(guess + 1, 16)
        found = []
        while True:
            count = min(window, (n - off) // stride)
            if count <= 0:
                break
            starts = off + stride * np.arange(count, dtype=np.int64)
            match = np.all(heads[starts] == pattern, axis=1)
            good = count if match.all() else int(np.argmin(match))
            found.append(starts[:good])
            off += stride * good
            if good < count:
                break
            window = min(window * 4, 1 << 16)
        return np.concatenate(found) if found else np.zeros(0, np.int64)

    def _indexed(self, buf: bytes, index: list) -> np.ndarray | None:
        """Offsets (n,) of the message records of a chunk from the MessageIndex records that
        follow it, verified; None when they do not account for the chunk exactly.

        Every indexed offset must start a message record, the records must not overlap,
        and the bytes between them (Schema and Channel records) are walked record by record
        and must hold no message: so the result is what :meth:`_walk` finds.
        """
        n = len(buf)
        parts = []
        for body in index:
            if len(body) < 6:
                return None
            (size,) = struct.unpack_from("<I", body, 2)
            if size % 16 or 6 + size > len(body):
                return None
            parts.append(np.frombuffer(body, "<u8", size // 8, 6)[1::2])
        if not parts:
            return None
        offs = np.sort(np.concatenate(parts)).astype(np.int64)
        if offs.size == 0 or offs[-1] > n - 9 - _MSG_HEAD:
            return None
        u8 = np.frombuffer(buf, np.uint8)
        heads = _windows(u8, 9)[offs]
        if not np.all(heads[:, 0] == _OP_MESSAGE):
            return None
        ends = offs + 9 + heads[:, 1:].copy().view("<u8").ravel().astype(np.int64)
        if ends[-1] > n or np.any(ends[:-1] > offs[1:]):
            return None
        gaps = np.flatnonzero(ends[:-1] < offs[1:])
        spans = [(0, int(offs[0]))] + [(int(ends[i]), int(offs[i + 1])) for i in gaps.tolist()] + [(int(ends[-1]), n)]
        unpack = _REC.unpack_from
        for a, b in spans:
            while a < b:
                if a + 9 > b:
                    return None
                op, ln = unpack(buf, a)
                end = a + 9 + ln
                if op == _OP_MESSAGE or end > b:
                    return None
                if op == _OP_SCHEMA:
                    self._schema(buf[a + 9 : end])
                elif op == _OP_CHANNEL:
                    self._channel(buf[a + 9 : end])
                a = end
        return offs

    def _block(self, buf: bytes, offs: np.ndarray | None = None) -> None:
        """Process a block of records (a decompressed chunk, or loose top-level records);
        ``offs``: the offsets of its message records when known (else the block is walked)."""
        if offs is None:
            offs = self._walk(buf)
        if not offs.size:
            return
        u8 = np.frombuffer(buf, np.uint8)
        # a record ends within the block (walked or indexed), so one without room for a message
        # head after it is shorter than a head: dropped here as below
        offs = offs[offs + 9 + _MSG_HEAD <= u8.size]
        head = _windows(u8, 9 + _MSG_HEAD)[offs].reshape(-1).view(_HEAD)  # every head in one gather
        ok = head["length"] >= _MSG_HEAD
        if not ok.all():
            offs, head = offs[ok], head[ok]
        if not offs.size:
            return
        lens, cid, log = head["length"].astype(np.int64), head["channel"].astype(np.int64), head["log"]
        start = offs + 9 + _MSG_HEAD
        dlen = lens - _MSG_HEAD
        self.scan.n_messages += offs.size
        channels = np.flatnonzero(np.bincount(cid))  # ids are uint16: the counts of each are cheap
        for c in channels.tolist():
            sel = cid == c if channels.size > 1 else slice(None)
            if c not in self.scan.channels:
                note = f"messages on undeclared channel id {c} skipped"
                if note not in self.scan.warnings:
                    self.scan.warnings.append(note)
                continue
            self.scan.log_ns.setdefault(c, []).append(log[sel])
            if c not in self._wanted:
                continue
            s_start, s_len, s_log = start[sel], dlen[sel], log[sel]
            sink = self.scan.rows.get(c)
            if self.scan.channels[c].message_encoding != "cdr":
                raw = [buf[a : a + b] for a, b in zip(s_start.tolist(), s_len.tolist())]
                self.scan.rows.setdefault(c, []).append((s_log, raw))
                continue
            lengths = cdr.distinct(s_len)
            for length in lengths.tolist():
                pick = s_len == length if lengths.size > 1 else slice(None)
                rows = _windows(u8, length)[s_start[pick]]
                if isinstance(sink, CdrSink):  # sized from the share of the file read so far, with a margin
                    sink.add(s_log[pick], rows, int((sink.n + rows.shape[0]) * 1.25 / max(self._read, 1e-9)) + 1024)
                else:
                    self.scan.rows.setdefault(c, []).append((s_log[pick], rows))

    # -- top level -----------------------------------------------------------
    def _chunk(self, body: bytes, complete: bool, index: list | None = None) -> str:
        """Decompress and process one chunk: ``ok``, ``cut`` (file ends inside it), or why it is
        damaged (``does not decompress``, ``fails its CRC check``, ...); ``index``: the bodies of
        the MessageIndex records that followed it."""
        head = 8 + 8 + 8 + 4
        bad = "is not a valid chunk record" if complete else "cut"
        if len(body) < head + 4:
            return bad
        usize, crc = struct.unpack_from("<QI", body, 16)
        (clen,) = struct.unpack_from("<I", body, head)
        compression = body[head + 4 : head + 4 + clen].decode("utf-8", "replace")
        at = head + 4 + clen
        if len(body) < at + 8:
            return bad
        (rlen,) = struct.unpack_from("<Q", body, at)
        data = memoryview(body)[at + 8 : at + 8 + rlen]  # no copy of the compressed bytes
        intact = complete and len(data) == rlen
        try:
            if compression == "zstd":
                if self._zstd is None:
                    import zstandard

                    self._zstd = zstandard.ZstdDecompressor()  # one context for every chunk
                if intact:
                    buf = self._zstd.decompress(data, max_output_size=usize)
                else:
                    buf = self._zstd.decompressobj().decompress(data)
            elif compression == "lz4":
                import lz4.frame

                buf = lz4.frame.decompress(data) if intact else lz4.frame.LZ4FrameDecompressor().decompress(data)
            elif compression == "":
                buf = bytes(data)
            else:
                raise LogFormatError(self.path, f"unsupported chunk compression {compression!r}")
        except LogFormatError:
            raise
        except Exception:  # corrupt or cut compressed data: nothing of this chunk is usable
            return f"does not decompress ({compression})" if complete else bad
        if intact and (len(buf) != usize or (crc and zlib.crc32(buf) != crc)):
            return "fails its CRC check" if len(buf) == usize else "decompresses to the wrong size"
        self._block(buf, self._indexed(buf, index) if index and intact else None)
        return "ok" if intact else bad

    def _report(self, at: int, size: int) -> None:
        """Bytes read so far (called once per chunk or block); the bar opens once messages were
        seen, with the file's message count estimated from them."""
        if self.progress is None:
            return
        if self._bar is None:
            if not self.scan.n_messages:
                return
            items = self.scan.n_messages * size // max(at, 1)
            self._bar = self.progress(size, f"reading {os.path.basename(self.path)}", items=items, unit="bytes")
            self._bar.__enter__()
        self._bar.advance(at - self._bar.done)

    def run(self) -> Scan:
        path = self.path
        size = os.path.getsize(path)
        if size == 0:
            raise LogFormatError(path, "file is empty")
        try:
            result = self._records(size)
            if self._bar is not None:
                self._bar.advance(size - self._bar.done)
            return result
        finally:
            if self._bar is not None:
                self._bar.__exit__(None, None, None)

    def _records(self, size: int) -> Scan:
        """Every record of the file in order (the scanner's state machine): chunks with their message
        indexes, loose messages, schemas, channels and metadata; damage in a complete file is skipped
        to the next chunk the summary names and reported, a cut file is read up to the cut."""
        path = self.path
        loose = bytearray()
        with open(path, "rb") as fh:
            if fh.read(8) != MAGIC:
                raise LogFormatError(path, "not an MCAP file (bad magic bytes)")
            tail = _Tail.read(path, fh, size)
            fh.seek(8)
            crc = zlib.crc32(MAGIC) if tail.data_crc else None  # the data section's, when the writer set one
            footer = False
            at = fh.tell()
            pending = None  # a complete chunk (at, body, end), processed once its MessageIndex records are read
            index: list = []
            while True:
                at = fh.tell()
                head = fh.read(9)
                if len(head) < 9:
                    break
                op, ln = _REC.unpack(head)
                if tail.complete and at != tail.data_end and (at + 9 + ln > tail.data_end or op == _OP_FOOTER
                                                              or op == _OP_HEADER and at > 8):
                    # a complete file: a record past the data section is damage, not a cut
                    pending = self._flush(pending, index, size)
                    resume = tail.next_chunk(at)
                    self.scan.losses.append(tail.skipped(at, resume))
                    if resume is None:
                        break
                    crc = None  # the data CRC cannot hold any more: the damage is already reported
                    fh.seek(resume)
                    continue
                avail = min(ln, size - at - 9)
                if op == _OP_MESSAGE_INDEX and pending is not None:
                    body = fh.read(avail)
                    if len(body) < ln:
                        break
                    crc = _crc(crc, head, body)
                    index.append(body)
                    continue
                pending = self._flush(pending, index, size)
                if op == _OP_DATA_END and tail.complete:
                    if crc is not None and crc != tail.data_crc and not self.scan.losses:
                        self.scan.losses.append(Loss("the data section", "fails its CRC check (the damage lies outside "
                                                     "the chunks: schemas, channels, metadata or message indexes)"))
                    break
                if op == _OP_CHUNK:
                    body = fh.read(avail)
                    crc = _crc(crc, head, body)
                    if avail == ln:
                        pending = (at, body, fh.tell())
                        continue
                    self._read = fh.tell() / size
                    if self._chunk(body, False) == "cut":
                        self._truncated(at, size)
                        break
                    self._report(fh.tell(), size)
                    continue
                if op == _OP_MESSAGE:
                    body = fh.read(avail)
                    if len(body) < ln:
                        break
                    crc = _crc(crc, head, body)
                    loose += head + body
                    if len(loose) > CHUNK_SIZE:
                        self._loose(loose, fh.tell(), size)
                    continue
                if op in (_OP_HEADER, _OP_SCHEMA, _OP_CHANNEL, _OP_METADATA, _OP_FOOTER):
                    body = fh.read(avail)
                    if len(body) < ln:
                        break
                    crc = _crc(crc, head, body)
                    if op == _OP_FOOTER:
                        footer = fh.read(8) == MAGIC
                        break
                    self._definition(op, body)
                    continue
                if at + 9 + ln > size:
                    break
                if crc is not None:
                    crc = _crc(crc, head, fh.read(ln))
                else:
                    fh.seek(ln, io.SEEK_CUR)
            self._flush(pending, index, size)
            if loose:
                self._loose(loose, size, size, report=False)
            if tail.complete:
                tail.account(self.scan)
            elif not footer and not self._cut:
                self._truncated(at, size)
        return self.scan

    def _flush(self, pending, index: list, size: int) -> None:
        """Decode the complete chunk ``pending`` ``(at, body, end)`` (if any) with the message indexes
        read after it (``index``, emptied); a damaged one is a loss.  Returns None: nothing pending."""
        if pending is None:
            return None
        c_at, c_body, c_end = pending
        self._read = c_end / size
        why = self._chunk(c_body, True, index)
        if why != "ok":
            self.scan.losses.append(_chunk_loss(c_at, c_body, index, why))
        index.clear()
        self._report(c_end, size)
        return None

    def _loose(self, loose: bytearray, at: int, size: int, report: bool = True) -> None:
        """Decode the loose (unchunked) messages gathered so far, read up to byte ``at``, and empty them."""
        self._read = at / size
        self._block(bytes(loose))
        loose.clear()
        if report:
            self._report(at, size)

    def _definition(self, op: int, body: bytes) -> None:
        """A Header, Schema, Channel or Metadata record."""
        if op == _OP_SCHEMA:
            self._schema(body)
        elif op == _OP_CHANNEL:
            self._channel(body)
        elif op == _OP_HEADER:
            from mcap.records import Header

            self.scan.profile = _read_record(self.path, Header, body).profile
        else:
            from mcap.records import Metadata

            m = _read_record(self.path, Metadata, body)
            self.scan.metadata[m.name] = dict(m.metadata)

    def _truncated(self, at: int, size: int) -> None:
        self._cut = True
        self.scan.truncated_at = at
        self.scan.size = size


def _crc(crc: int | None, head: bytes, body: bytes) -> int | None:
    """The data section's running CRC-32 ``crc`` over one more record; None stays None (no CRC to check)."""
    return None if crc is None else zlib.crc32(body, zlib.crc32(head, crc))


def _chunk_loss(at: int, body: bytes, index: list, why: str) -> Loss:
    """The :class:`Loss` of the damaged chunk record at byte ``at``: its message count and
    log-time range from the MessageIndex records that followed it (else the range its header says)."""
    times = []
    for b in index:
        if len(b) >= 6:
            (n,) = struct.unpack_from("<I", b, 2)
            n = min(n, len(b) - 6) // 16
            times.append(np.frombuffer(b, "<u8", 2 * n, 6)[0::2])
    t = np.concatenate(times).astype(np.int64) if times else np.zeros(0, np.int64)
    if t.size:
        return Loss(f"chunk at byte {at}", why, int(t.size), int(t.min()), int(t.max()))
    start, end = struct.unpack_from("<QQ", body, 0) if len(body) >= 16 else (None, None)
    ok = start is not None and start <= end < 1 << 63
    return Loss(f"chunk at byte {at}", why, None, int(start) if ok else None, int(end) if ok else None)


@dataclass
class _Tail:
    """What the end of a complete MCAP file says: where its data section ends, its data CRC,
    its chunks (ChunkIndex records) and how many messages it holds (Statistics)."""

    complete: bool = False
    data_end: int = 0
    data_crc: int = 0
    chunks: list = field(default_factory=list)
    message_count: int | None = None

    @classmethod
    def read(cls, path: str, fh, size: int) -> "_Tail":
        """The tail of ``fh``; not ``complete`` when the file lacks a valid footer (a cut recording)."""
        out = cls()
        at = size - 8 - _FOOTER
        if at < 8:
            return out
        fh.seek(at)
        raw = fh.read(_FOOTER + 8)
        if raw[-8:] != MAGIC or raw[0] != _OP_FOOTER or struct.unpack_from("<Q", raw, 1)[0] != 20:
            return out
        summary_start, _, summary_crc = struct.unpack_from("<QQI", raw, 9)
        end = summary_start if 8 < summary_start <= at else at
        if summary_start and end == summary_start:
            fh.seek(summary_start)
            summary = fh.read(at - summary_start)
            if summary_crc == 0 or zlib.crc32(raw[:9 + 16], zlib.crc32(summary)) == summary_crc:
                out._summary(path, summary)  # a damaged summary is not trusted
        if end - _DATA_END >= 8:
            fh.seek(end - _DATA_END)
            rec = fh.read(_DATA_END)
            if rec[0] == _OP_DATA_END and struct.unpack_from("<Q", rec, 1)[0] == 4:
                out.complete, out.data_end = True, end - _DATA_END
                out.data_crc = struct.unpack_from("<I", rec, 9)[0]
        return out

    def _summary(self, path: str, buf: bytes) -> None:
        from mcap.records import ChunkIndex, Statistics

        at = 0
        while at + 9 <= len(buf):
            op, ln = _REC.unpack_from(buf, at)
            body = buf[at + 9 : at + 9 + ln]
            if op == _OP_CHUNK_INDEX:
                c = _read_record(path, ChunkIndex, body)
                self.chunks.append((c.chunk_start_offset, c.message_start_time, c.message_end_time))
            elif op == _OP_STATISTICS:
                self.message_count = _read_record(path, Statistics, body).message_count
            at += 9 + ln
        self.chunks.sort()

    def next_chunk(self, at: int) -> int | None:
        """Offset of the first indexed chunk after byte ``at`` (None: none)."""
        return next((c for c, _, _ in self.chunks if c > at), None)

    def skipped(self, at: int, resume: int | None) -> Loss:
        """The :class:`Loss` of the bytes from ``at`` to ``resume`` (the data section's end when None)."""
        stop = self.data_end if resume is None else resume
        inside = [(s, e) for c, s, e in self.chunks if at <= c < stop]
        start, end = (min(s for s, _ in inside), max(e for _, e in inside)) if inside else (None, None)
        return Loss(f"bytes {at} to {stop}", "do not hold valid records (a damaged record length?)", None, start, end)

    def account(self, scan: Scan) -> None:
        """Count what the scan could not read against the Statistics record: the losses of unknown
        size share the difference (one of them: exactly), a difference nothing explains is a loss.
        A data section failing its CRC stays of unknown loss: what it damaged is not known."""
        if self.message_count is None:
            return
        missing = self.message_count - scan.n_messages - sum(x.count for x in scan.losses if x.count is not None)
        unknown = [i for i, x in enumerate(scan.losses) if x.count is None and x.where != "the data section"]
        if len(unknown) == 1 and missing >= 0:
            i = unknown[0]
            scan.losses[i] = Loss(scan.losses[i].where, scan.losses[i].why, missing, scan.losses[i].start_ns,
                                  scan.losses[i].end_ns)
        elif not unknown and missing > 0 and not any(x.where == "the data section" for x in scan.losses):
            scan.losses.append(Loss("the data section", f"holds {scan.n_messages} readable messages; its summary "
                                    f"counts {self.message_count}", missing))
        elif missing < 0:  # records read from damaged bytes: what they hold is not to be trusted
            scan.losses.append(Loss("the data section", f"holds {scan.n_messages} message records; its summary "
                                    f"counts {self.message_count} (records read from damaged bytes?)"))


def scan(path: str | os.PathLike, gather=lambda channel, schema: False, progress: SinkLike | None = None) -> Scan:
    """One streaming pass over an MCAP file (see :class:`Scan`).

    ``gather(channel, schema) -> bool`` selects the channels whose message bytes are kept;
    ``progress`` (a :class:`sysid.progress.ProgressSink`) reports the bytes read.
    The C heap is tuned first (:func:`sysid.allocator.tune`): the pass frees and allocates
    a buffer of about a chunk per chunk, which glibc's defaults would fault in afresh each time.
    """
    allocator.tune()
    return _Scanner(str(path), gather, progress).run()
