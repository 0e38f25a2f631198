"""The fast MCAP read paths give what the slow ones give.

- chunk message offsets taken from the MessageIndex records that follow a chunk
  equal the record walk's; an index that does not account for its chunk exactly
  is not trusted (the chunk is walked);
- fixed-layout CDR channels decoded chunk by chunk during the scan (``CdrSink``)
  equal the bulk decode of the gathered rows.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from helpers.mcap_flight import make_flight
from mcap_ros2.writer import Writer as PeerWriter

from sysid.data.logs import mcap_ros2, mcap_scan, rosmsg
from sysid.data.logs import mcap as logs_mcap  # not the mcap package
from sysid.data import writers

_REC = struct.Struct("<BQ")


def _records(data: bytes):
    """Top-level records ``(offset, op, body)`` of an MCAP file (after the magic)."""
    at = 8
    while at + 9 <= len(data):
        op, ln = _REC.unpack_from(data, at)
        yield at, op, data[at + 9 : at + 9 + ln]
        at += 9 + ln
        if op == 0x02:  # footer
            break


def _rewrite(data: bytes, edit) -> bytes:
    """The file with each record replaced by ``edit(op, body)`` (None drops it); the trailing magic kept."""
    out = bytearray(data[:8])
    for _, op, body in _records(data):
        body = edit(op, body)
        if body is not None:
            out += _REC.pack(op, len(body)) + body
    return bytes(out) + data[-8:]


def _scan_summary(path, gather=lambda c, s: True):
    s = mcap_scan.scan(path, gather)
    rows = {}
    for cid, blocks in s.rows.items():
        if isinstance(blocks, mcap_scan.CdrSink):
            rows[cid] = [a.copy() for a in blocks.arrays()]
        else:
            rows[cid] = [(log.copy(), np.asarray(r).copy() if not isinstance(r, list) else list(r)) for log, r in blocks]
    return s, rows


def _assert_same_scan(a, b):
    (sa, ra), (sb, rb) = a, b
    assert sa.n_messages == sb.n_messages > 0
    assert sorted(sa.channels) == sorted(sb.channels)
    assert sa.truncated_at == sb.truncated_at and sa.warnings == sb.warnings
    for cid in sa.channels:
        np.testing.assert_array_equal(sa.times(cid), sb.times(cid))
    assert ra.keys() == rb.keys()
    for cid in ra:
        assert len(ra[cid]) == len(rb[cid])
        for x, y in zip(ra[cid], rb[cid]):
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y)
            else:
                np.testing.assert_array_equal(x[0], y[0])
                np.testing.assert_array_equal(np.asarray(x[1]), np.asarray(y[1]))


@pytest.fixture(scope="module")
def long_log(tmp_path_factory):
    """A flight long enough for several chunks (mocap at 120 Hz, reference, /status)."""
    path = tmp_path_factory.mktemp("index") / "long.mcap"
    writers.write("mcap", make_flight(seed=5, duration=120.0, n_nan=30), path)
    return path


def test_file_has_message_indexes_and_several_chunks(long_log):
    ops = [op for _, op, _ in _records(long_log.read_bytes())]
    assert ops.count(0x06) >= 2 and ops.count(0x07) >= 2 * ops.count(0x06)


def test_indexed_offsets_equal_the_walk(long_log, tmp_path):
    data = long_log.read_bytes()
    bare = tmp_path / "no-index.mcap"
    bare.write_bytes(_rewrite(data, lambda op, body: None if op == 0x07 else body))
    assert 0x07 not in [op for _, op, _ in _records(bare.read_bytes())]
    _assert_same_scan(_scan_summary(long_log), _scan_summary(bare))


def test_every_chunk_offset_list_matches_the_walk(long_log):
    """Chunk by chunk, the verified index gives exactly the walk's offsets."""
    data = long_log.read_bytes()
    recs = list(_records(data))
    scanner = mcap_scan._Scanner(str(long_log), lambda c, s: False)
    checked = 0
    for i, (_, op, body) in enumerate(recs):
        if op != 0x06:
            continue
        index = []
        for _, op2, body2 in recs[i + 1 :]:
            if op2 != 0x07:
                break
            index.append(body2)
        buf = _decompressed(body)
        got = scanner._indexed(buf, index)
        assert got is not None
        np.testing.assert_array_equal(got, scanner._walk(buf))
        checked += 1
    assert checked >= 2


def _decompressed(chunk_body: bytes) -> bytes:
    import zstandard

    head = 8 + 8 + 8 + 4
    (clen,) = struct.unpack_from("<I", chunk_body, head)
    at = head + 4 + clen
    (rlen,) = struct.unpack_from("<Q", chunk_body, at)
    assert chunk_body[head + 4 : head + 4 + clen] == b"zstd"
    usize = struct.unpack_from("<Q", chunk_body, 16)[0]
    return zstandard.ZstdDecompressor().decompress(chunk_body[at + 8 : at + 8 + rlen], max_output_size=usize)


def _duplicate_first_offset(op, body):
    """A MessageIndex whose second entry repeats the first (overlapping records)."""
    if op != 0x07:
        return body
    (size,) = struct.unpack_from("<I", body, 2)
    if size < 32:
        return body
    b = bytearray(body)
    b[6 + 16 + 8 : 6 + 16 + 16] = b[6 + 8 : 6 + 16]
    return bytes(b)


def _drop_pose_index(op, body):
    """No MessageIndex for channel 1's messages (they then lie between the indexed ones)."""
    if op == 0x07 and struct.unpack_from("<H", body, 0)[0] == 1:
        return None
    return body


@pytest.mark.parametrize("edit", [_duplicate_first_offset, _drop_pose_index])
def test_an_index_that_does_not_account_for_its_chunk_is_not_trusted(long_log, tmp_path, edit):
    data = long_log.read_bytes()
    lying = tmp_path / "lying.mcap"
    lying.write_bytes(_rewrite(data, edit))
    assert lying.read_bytes() != data
    _assert_same_scan(_scan_summary(long_log), _scan_summary(lying))
    a, b = mcap_ros2.read(long_log), mcap_ros2.read(lying)
    np.testing.assert_array_equal(a.pose.position, b.pose.position)
    np.testing.assert_array_equal(a.pose.t_ns, b.pose.t_ns)


def _mixed_frame_ids(path, n=600):
    """PoseStamped messages whose frame ids change length (several row lengths per chunk), peer-written."""
    with open(path, "wb") as fh, PeerWriter(fh) as w:
        pose = w.register_msgdef(rosmsg.POSE_STAMPED, rosmsg.MSG_DEFINITIONS[rosmsg.POSE_STAMPED])
        ref = w.register_msgdef(rosmsg.POINT_STAMPED, rosmsg.MSG_DEFINITIONS[rosmsg.POINT_STAMPED])
        g = np.random.default_rng(3)
        for k in range(n):
            t = 1_000_000_000 + k * 8_333_333
            frame = "w" * int(g.integers(1, 12))
            w.write_message("/pose", pose, {
                "header": {"stamp": {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}, "frame_id": frame},
                "pose": {"position": {"x": float(k), "y": float(g.normal()), "z": -1.0},
                         "orientation": {"x": 0.0, "y": 0.0, "z": float(np.sin(k / 50)), "w": float(np.cos(k / 50))}}},
                log_time=t + 1000, publish_time=t)
            if k % 60 == 0:
                w.write_message("/ref", ref, {"header": {"stamp": {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000},
                                                         "frame_id": "w"}, "point": {"x": 1.0, "y": 0.0, "z": -1.0}},
                                log_time=t + 2000, publish_time=t)
    return path


@pytest.mark.parametrize("which", ["long", "mixed"])
def test_sink_decode_equals_the_bulk_decode_of_gathered_rows(long_log, tmp_path, which):
    path = long_log if which == "long" else _mixed_frame_ids(tmp_path / "mixed.mcap")
    rows = mcap_scan.scan(path, lambda c, s: s is not None and rosmsg.is_pose_type(s.name))
    sunk = mcap_scan.scan(path, logs_mcap._decoding(lambda c, s: s is not None and rosmsg.is_pose_type(s.name)))
    sinks = [cid for cid, r in sunk.rows.items() if isinstance(r, mcap_scan.CdrSink)]
    assert sinks
    for cid in sinks:
        assert not isinstance(rows.rows[cid], mcap_scan.CdrSink)
        a = logs_mcap.decode_cdr(str(path), rows, cid)
        b = logs_mcap.decode_cdr(str(path), sunk, cid)
        for x, y in zip((a.log_ns, a.stamp_ns, a.position, a.quaternion), (b.log_ns, b.stamp_ns, b.position, b.quaternion)):
            assert x.dtype == y.dtype
            np.testing.assert_array_equal(x, y)
        assert np.isfinite(b.position).all()


def test_sink_grows_past_its_first_guess():
    """A channel larger than the size the scan expected still gets every message, in order."""
    from sysid.data.logs import cdr

    sink = mcap_scan.CdrSink(rosmsg.POINT_STAMPED)
    t = np.arange(10_000, dtype=np.int64) * 1_000_000
    values = np.column_stack([np.arange(10_000.0), np.zeros(10_000), -np.ones(10_000)])
    rows = cdr.encode(rosmsg.POINT_STAMPED, t, values, frame_id="w")
    for a in range(0, 10_000, 700):
        sink.add(t[a : a + 700] + 5, rows[a : a + 700], expect=100)
    log, stamp, pos, quat = sink.arrays()
    np.testing.assert_array_equal(log, t + 5)
    np.testing.assert_array_equal(stamp, t)
    np.testing.assert_array_equal(pos, values)
    assert np.isnan(quat).all() and not sink.left


def test_sink_fast_path_reads_what_the_bulk_decode_reads():
    """Blocks whose fixed bytes all equal a matching row's go through a structured view; a block
    with another frame id, a broken terminator or a big-endian message goes through the bulk
    decode: the sink's arrays equal ``cdr.decode`` row by row, whichever path a block took."""
    from sysid.data.logs import cdr

    rng = np.random.default_rng(7)
    n = 600
    t = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 8_333_333
    values = rng.normal(size=(n, 7))
    rows = cdr.encode(rosmsg.POSE_STAMPED, t, values, frame_id="world")
    odd = cdr.encode(rosmsg.POSE_STAMPED, t[250:251], values[250:251], frame_id="wOrld")  # same length, other id
    rows[250] = odd[0]
    rows[400, 12 + 4 + 5] = ord("x")  # "world" loses its NUL terminator: not the layout
    rows[500, 1] = 0x00  # big-endian encapsulation: not read in bulk
    sink = mcap_scan.CdrSink(rosmsg.POSE_STAMPED)
    for a in range(0, n, 100):
        sink.add(t[a : a + 100], rows[a : a + 100])
    log, stamp, pos, quat = sink.arrays()
    d = cdr.decode(rosmsg.POSE_STAMPED, rows)
    assert [i for i, _ in sink.left] == np.flatnonzero(~d.ok).tolist() == [400, 500]
    ok = d.ok
    np.testing.assert_array_equal(stamp[ok], d.stamp_ns[ok])
    np.testing.assert_array_equal(pos[ok], d.field("position", cdr.LAYOUTS[rosmsg.POSE_STAMPED])[ok])
    np.testing.assert_array_equal(quat[ok], d.field("quaternion", cdr.LAYOUTS[rosmsg.POSE_STAMPED])[ok])
    np.testing.assert_array_equal(pos[ok], values[ok, :3])
    assert np.isnan(pos[~ok]).all()
    np.testing.assert_array_equal(log, t)
