"""MCAP integrity (issue 26): chunk CRCs, the data-section CRC, damage in a complete file is not a cut,
and what a salvage drops is counted exactly from the file's own indexes.

Fixtures are written by the project's writer (:func:`sysid.data.writers.mcap_ros2.write`, 32 kB chunks
here so that one chunk is a small share of the file) and damaged in the test.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from helpers.mcap_flight import make_flight
from mcap.reader import make_reader

from sysid.errors import LogFormatError
from sysid.data.logs import mcap_ros2, mcap_scan
from sysid.data.logs.salvage import MAX_FRACTION
from sysid.data import writers


@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=4, duration=60.0, n_nan=0)


@pytest.fixture
def small_chunks(monkeypatch):
    monkeypatch.setattr("sysid.data.writers.mcap.CHUNK_SIZE", 32 * 1024)


def _chunks(path):
    with open(path, "rb") as fh:
        return make_reader(fh).get_summary().chunk_indexes


def _records_of(data: bytes, chunk) -> tuple[int, int, int]:
    """Offset and length of a chunk's compressed records, and its uncompressed CRC field's offset."""
    body = chunk.chunk_start_offset + 9
    (clen,) = struct.unpack_from("<I", data, body + 28)
    at = body + 32 + clen
    (rlen,) = struct.unpack_from("<Q", data, at)
    return at + 8, rlen, body + 24


def test_a_chunk_failing_its_crc_is_dropped_counted_and_refused_beyond_the_bound(flight, tmp_path, small_chunks):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    whole = mcap_ros2.read(path)
    chunks = _chunks(path)
    assert len(chunks) > 2 * int(1 / 0.5)  # several chunks, each a few % of the messages
    data = bytearray(path.read_bytes())
    victim = chunks[2]
    _, _, crc_at = _records_of(data, victim)
    data[crc_at] ^= 0x01  # the records are intact, their CRC says otherwise: a mismatch, whichever is wrong
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(bad)
    message = str(err.value)
    assert message.startswith(f"{bad}: damaged: chunk at byte {victim.chunk_start_offset} fails its CRC check, ")
    assert f"more than the {100 * MAX_FRACTION:g} %" in message and "without salvage=True (pass it" in message
    part = mcap_ros2.read(bad, salvage=True)
    (warning,) = [w for w in part.warnings if w.startswith("damaged:")]
    lost = np.flatnonzero((whole.pose.t_ns >= victim.message_start_time - 2_000_000)
                          & (whole.pose.t_ns <= victim.message_end_time))
    kept = np.setdiff1d(np.arange(whole.pose.t_ns.size), lost)
    np.testing.assert_array_equal(part.pose.t_ns, whole.pose.t_ns[kept])  # exactly the other chunks
    with open(path, "rb") as fh:
        total = make_reader(fh).get_summary().statistics.message_count
    n = int(warning.split(" message(s)")[0].rsplit(", ", 1)[1])
    assert f"dropped {n} of {total} messages" in warning and n > lost.size  # every topic of that chunk


def test_an_intact_file_reads_with_every_crc_checked(flight, tmp_path, small_chunks):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    result = mcap_scan.scan(path)
    assert result.losses == [] and result.truncated_at is None
    assert mcap_ros2.read(path).warnings == ()


def _set_data_crc(path) -> int:
    """Write the true data-section CRC into the DataEnd record (the writer leaves it 0: not set)."""
    data = bytearray(path.read_bytes())
    footer = len(data) - 8 - 29
    (summary_start,) = struct.unpack_from("<Q", data, footer + 9)
    end = summary_start - 13
    assert data[end] == 0x0F
    crc = zlib.crc32(bytes(data[:end]))
    struct.pack_into("<I", data, end + 9, crc)
    path.write_bytes(bytes(data))
    return crc


def test_the_data_section_crc_is_checked_when_the_writer_set_one(flight, tmp_path, small_chunks):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    _set_data_crc(path)
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as fh:  # the mcap library agrees that it is this file's data CRC
        assert sum(1 for _ in StreamReader(fh, validate_crcs=True).records) > 0
    assert mcap_ros2.read(path).warnings == ()
    data = bytearray(path.read_bytes())
    at = data.index(b"writer")  # a key of the Metadata record: outside every chunk
    data[at + 1] ^= 0x20
    path.write_bytes(bytes(data))
    with pytest.raises(LogFormatError) as err:
        mcap_ros2.read(path)
    assert str(err.value).startswith(f"{path}: damaged: the data section fails its CRC check (the damage lies "
                                     "outside the chunks")
    assert mcap_ros2.read(path, salvage=True).pose.t_ns.size > 0


def test_a_damaged_record_length_in_a_complete_file_is_damage_not_a_cut(flight, tmp_path, small_chunks):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    whole = mcap_ros2.read(path)
    chunks = _chunks(path)
    data = bytearray(path.read_bytes())
    victim = chunks[3]
    data[victim.chunk_start_offset + 1 + 6] ^= 0x10  # the chunk record's length: far past the end of the file
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    result = mcap_scan.scan(bad)
    assert result.truncated_at is None  # the footer is there: not a recording cut short
    (loss,) = result.losses
    assert loss.where == f"bytes {victim.chunk_start_offset} to {chunks[4].chunk_start_offset}"
    with open(path, "rb") as fh:
        stats = make_reader(fh).get_summary().statistics
    assert loss.count == stats.message_count - result.n_messages > 0  # counted by the Statistics record
    assert (loss.start_ns, loss.end_ns) == (victim.message_start_time, victim.message_end_time)
    part = mcap_ros2.read(bad, salvage=True)
    lost = (whole.pose.t_ns >= victim.message_start_time - 2_000_000) & (whole.pose.t_ns <= victim.message_end_time)
    np.testing.assert_array_equal(part.pose.t_ns, whole.pose.t_ns[~lost])  # the scan resumed at the next chunk


def test_a_cut_recording_is_still_a_cut_not_damage(flight, tmp_path, small_chunks):
    path = tmp_path / "f.mcap"
    writers.write("mcap", flight, path)
    chunks = _chunks(path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: chunks[3].chunk_start_offset + 100])
    log = mcap_ros2.read(cut)
    assert log.warnings[0].startswith(f"file is truncated at byte {chunks[3].chunk_start_offset} ")
    assert not any(w.startswith("damaged") for w in log.warnings)
