"""``sysid ingest`` on damaged logs and contradicted conventions (issue 26, round three, reader side).

Each case damages a copy of a log the project's own writers made (a bit flipped in an MCAP
chunk, a burst of flipped bits in a ROS 1 bag, a Motive header in millimetres beside a side
reference in metres, ...) and asserts what the command does at the failing point: exit 2 and
one stderr line naming the file and the problem, never exit 0 with a wrong dataset, a
traceback, or no answer.  The pristine logs still read.  Adding a case is one row.
"""

from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.cli import main
from sysid.data.dataset import Dataset
from sysid.data.logs import motive
from helpers.flights import shared_flight
from sysid.data import writers


@pytest.fixture(scope="module")
def flight():
    return shared_flight("paper-steps", 9, amplitudes=(0.5,), holds=(3.0,), takeoff_hold=4.0, landing_hold=4.0)


@pytest.fixture(scope="module")
def logs(flight, tmp_path_factory):
    """One pristine log of ``flight`` per format the cases damage."""
    d = tmp_path_factory.mktemp("pristine")
    writers.write("mcap", flight, d / "flight.mcap")
    writers.write("bag1", flight, d / "flight.bag", chunk_size=16 * 1024)
    writers.write("bag2", flight, d / "bag2")
    writers.write("bag2", flight, d / "bag2mcap", storage="mcap")
    writers.write("motive-csv", flight, d / "take.csv")
    writers.write("motive-csv", flight, d / "take_mm.csv", units="Millimeters")
    writers.write("csv", flight, d / "plain.csv")
    return d


def _run(argv, capsys):
    code = main(["ingest", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def _refused(argv, capsys, out_dir, source, *fragments):
    code, out, err = _run([*argv, "--out", out_dir], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and out == "" and len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"sysid ingest: error: {source}: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    assert not Path(out_dir).exists()
    return lines[0]


# -- damaging copies ------------------------------------------------------------------------------
def _mcap_chunk_data(data: bytes) -> tuple[int, int, int]:
    """Offset and length of the compressed records of the first chunk of an MCAP file, and its
    uncompressed size."""
    off = 8
    while True:
        op, ln = struct.unpack_from("<BQ", data, off)
        if op == 0x06:
            break
        off += 9 + ln
    body = off + 9
    (usize,) = struct.unpack_from("<Q", data, body + 16)
    (clen,) = struct.unpack_from("<I", data, body + 28)
    at = body + 32 + clen
    (rlen,) = struct.unpack_from("<Q", data, at)
    return at + 8, rlen, usize


def flip_in_position(src: Path, dst: Path) -> None:
    """Flip the first bit of the first zstd chunk after which zstd still decompresses the chunk and
    exactly one byte differs, a low byte of a pose position's float64: a file the decoder reads as
    intact, one position off in its last digits (what a CRC check exists for)."""
    import zstandard

    data = bytearray(src.read_bytes())
    start, n, usize = _mcap_chunk_data(data)
    orig = zstandard.ZstdDecompressor().decompress(bytes(data[start : start + n]), max_output_size=usize)
    low = np.zeros(len(orig), bool)  # low 4 bytes of the position doubles of every long message
    k = 0
    while k + 9 <= len(orig):
        op, ln = struct.unpack_from("<BQ", orig, k)
        if op == 0x05 and ln > 80:
            for a in range(3):
                low[k + 9 + ln - 56 + 8 * a : k + 9 + ln - 56 + 8 * a + 4] = True
        k += 9 + ln
    for pos in range(start + 64, start + n - 64):
        for bit in range(8):
            trial = bytearray(data[start : start + n])
            trial[pos - start] ^= 1 << bit
            try:
                out = zstandard.ZstdDecompressor().decompress(bytes(trial), max_output_size=usize)
            except zstandard.ZstdError:
                continue
            diff = np.flatnonzero(np.frombuffer(out, np.uint8) != np.frombuffer(orig, np.uint8))
            if len(out) == usize and diff.size == 1 and low[diff[0]]:
                data[pos] ^= 1 << bit
                dst.write_bytes(bytes(data))
                return
    raise AssertionError("no such bit")


def burst(src: Path, dst: Path, n_bits: int, span: int, seed: int = 3) -> None:
    """``n_bits`` random bits flipped within ``span`` bytes from a third into the file."""
    rng = np.random.default_rng(seed)
    data = bytearray(src.read_bytes())
    at = len(data) // 3
    for k in rng.integers(at, at + span, n_bits):
        data[int(k)] ^= 1 << int(rng.integers(0, 8))
    dst.write_bytes(bytes(data))


def index_header_byte(src: Path, dst: Path) -> None:
    """One byte flipped in the header length of the first index data record (after the first chunk)."""
    data = bytearray(src.read_bytes())
    data[data.index(b"op=\x04") - 8] ^= 0x40
    dst.write_bytes(bytes(data))


def mm_export_metre_reference(logs: Path, dst: Path) -> None:
    shutil.copy(logs / "take_mm.csv", dst)
    shutil.copy(motive.reference_path(logs / "take.csv"), motive.reference_path(dst))


def reference_in_ms(logs: Path, dst: Path) -> None:
    shutil.copy(logs / "take.csv", dst)
    table = pd.read_csv(motive.reference_path(logs / "take.csv"), dtype=str)
    table["time"] = [f"{float(t) * 1000:.3f}" for t in table["time"]]
    table.to_csv(motive.reference_path(dst), index=False)


def euler_over_quaternion(logs: Path, dst: Path) -> None:
    shutil.copy(motive.reference_path(logs / "take.csv"), motive.reference_path(dst))
    dst.write_text((logs / "take.csv").read_text().replace("Rotation Type,Quaternion", "Rotation Type,XYZ", 1))


def text_cell(value: str):
    def damage(logs: Path, dst: Path) -> None:
        lines = (logs / "plain.csv").read_text().splitlines()
        cells = lines[2000].split(",")
        cells[2] = value
        lines[2000] = ",".join(cells)
        dst.write_text("\n".join(lines) + "\n")
    return damage


def bag2_copy(fn, storage="bag2"):
    def damage(logs: Path, dst: Path) -> None:
        shutil.copytree(logs / storage, dst)
        fn(dst)
    return damage


def _random_bytes(path: Path, n: int, seed: int = 1) -> None:
    path.write_bytes(np.random.default_rng(seed).integers(0, 256, n, dtype=np.uint8).tobytes())


def _damage_mcap_storage(bag: Path) -> None:
    f = next(bag.glob("*.mcap"))
    data = bytearray(f.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 4096] = np.random.default_rng(3).integers(0, 256, 4096, np.uint8).tobytes()
    f.write_bytes(bytes(data))


CASES = [
    # name, file name, damage(logs, dst), extra argv, fragments of the one line
    ("mcap chunk fails its CRC", "flip.mcap", lambda logs, dst: flip_in_position(logs / "flight.mcap", dst), [],
     ("damaged: chunk at byte ", "fails its CRC check", "message(s) from 0.000 s", "--salvage")),
    ("bag1 burst of flipped bits", "burst.bag", lambda logs, dst: burst(logs / "flight.bag", dst, 600, 100_000), [],
     ("damaged: chunk at byte ", "holds damaged records", "more than the 1 %", "--salvage")),
    ("motive mm export, metre reference", "mm.csv", mm_export_metre_reference, [],
     ("not in the length unit of", "(Millimeters) (it looks like metres)", "multiplied by 1000")),
    ("motive Euler type over quaternion columns", "euler.csv", euler_over_quaternion, [],
     ("Rotation Type is 'XYZ' (Euler angles)", "Rotation columns X, Y, Z, W", "contradicts itself")),
    ("motive reference time in ms", "ms.csv", reference_in_ms, [],
     ("its time column is in ms, not in s", "times x 0.001")),
    ("csv 'NA' in a data row", "na.csv", text_cell("NA"), [], ("column 'py' holds a non-numeric value 'NA' (data row 2000)",)),
    ("csv 'None' in a data row", "none.csv", text_cell("None"), [], ("non-numeric value 'None' (data row 2000)",)),
    ("csv 'abc' in a data row", "abc.csv", text_cell("abc"), [], ("non-numeric value 'abc' (data row 2000)",)),
    ("bag2 metadata.yaml cut", "cut_meta", bag2_copy(lambda b: (b / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 9\n  relative_file_paths: [\n")), [],
     ("metadata.yaml is not valid YAML",)),
    ("bag2 metadata.yaml random bytes", "rand_meta", bag2_copy(lambda b: _random_bytes(b / "metadata.yaml", 3000)), [],
     ("metadata.yaml is not UTF-8 text",)),
    ("bag2 metadata.yaml oversized", "big_meta", bag2_copy(lambda b: (b / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  custom: " + "x" * (2 << 20) + "\n")), [],
     ("metadata.yaml holds", "not bag metadata")),
    ("bag2 .db3 random bytes", "rand_db3", bag2_copy(lambda b: _random_bytes(next(b.glob("*.db3")), 60_000)), [],
     ("not a readable ROS 2 bag", "file is not a database")),
    ("bag2 mcap storage damaged", "bad_mcap", bag2_copy(_damage_mcap_storage, "bag2mcap"), [], ("damaged ROS 2 bag: ",)),
]


SIDE_FILE_AT_FAULT = {"motive mm export, metre reference", "motive reference time in ms"}


@pytest.mark.parametrize("name,filename,damage,extra,fragments", CASES, ids=[c[0] for c in CASES])
def test_damaged_or_contradicted_log_is_one_line_exit_2(logs, tmp_path, capsys, name, filename, damage, extra, fragments):
    log = tmp_path / filename
    damage(logs, log)
    # the line names the file at fault: the log (a bag directory), or the side reference beside it
    source = motive.reference_path(log) if name in SIDE_FILE_AT_FAULT else log
    _refused([log, *extra], capsys, tmp_path / "out", source, *fragments)


OPTION_CASES = [
    (["--columns", "py=px"], "--columns: column 'px' is mapped to both px and py"),
    (["--rate", "1e9"], "--rate: must be <= 10000, got 1e+09"),
    (["--rate", "0.01"], "--rate: must be >= 1, got 0.01"),
    (["--kf-r", "1e-300"], "--kf-r: must be >= 1e-10, got 1e-300"),
    (["--kf-q", "1e300"], "--kf-q: must be <= 10000, got 1e+300"),
]


@pytest.mark.parametrize("extra,start", OPTION_CASES, ids=[c[1].split(":")[0] + " " + c[0][1] for c in OPTION_CASES])
def test_option_out_of_its_bounds_is_refused_before_any_work(logs, tmp_path, capsys, extra, start):
    log = logs / ("plain.csv" if extra[0] == "--columns" else "flight.mcap")
    code, out, err = _run([log, *extra, "--out", tmp_path / "out"], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith(f"sysid ingest: error: {start}"), err


def test_option_bounds_are_the_python_apis_too(logs):
    import sysid
    from sysid.options import ParameterError

    for key, value in (("rate", 1e9), ("kf_r", 1e-300), ("kf_q", 1e300)):
        with pytest.raises(ParameterError) as err:
            sysid.ingest(logs / "flight.mcap", **{key: value})
        assert err.value.parameter == key


def test_declared_frame_contradicted_by_the_data_is_refused_naming_both(logs, tmp_path, capsys):
    log = logs / "flight.mcap"
    _refused([log, "--frame", "motive-yup"], capsys, tmp_path / "out", log,
             "--frame motive-yup puts the altitude on +y, but the data rise along +z", "pass --frame enu or nwu")


def test_motive_export_with_a_byte_order_mark_is_a_motive_export(logs, tmp_path, capsys):
    log = tmp_path / "bom.csv"
    log.write_bytes(b"\xef\xbb\xbf" + (logs / "take.csv").read_bytes())
    shutil.copy(motive.reference_path(logs / "take.csv"), motive.reference_path(log))
    code, _, err = _run([log, "--rigid-body", "drone", "--out", tmp_path / "a"], capsys)
    assert code == 0 and "does not apply" not in err
    assert _run([logs / "take.csv", "--out", tmp_path / "b"], capsys)[0] == 0
    a, b = Dataset.load(tmp_path / "a"), Dataset.load(tmp_path / "b")
    assert a.metadata["format"] == "motive-csv"
    np.testing.assert_array_equal(a.position, b.position)


def test_motive_export_in_millimetres_is_converted_to_metres(logs, tmp_path, capsys):
    # the header says Millimeters, and so is its side reference (as Motive's users write it): metres out
    for name in ("take.csv", "take_mm.csv"):
        assert _run([logs / name, "--out", tmp_path / name], capsys)[0] == 0
    m, mm = Dataset.load(tmp_path / "take.csv"), Dataset.load(tmp_path / "take_mm.csv")
    np.testing.assert_allclose(mm.position, m.position, atol=1e-6)  # 6 decimals of mm against 6 of m
    np.testing.assert_allclose(mm.reference, m.reference, atol=1e-6)


@pytest.mark.parametrize("name", ["flight.mcap", "flight.bag", "bag2", "bag2mcap", "take.csv", "take_mm.csv", "plain.csv"])
def test_pristine_logs_still_read_without_a_warning_about_damage(logs, tmp_path, capsys, name):
    code, out, err = _run([logs / name, "--out", tmp_path / "out"], capsys)
    assert code == 0 and "damaged" not in err and "truncated" not in err, err


def test_ros1_bag_with_a_damaged_index_header_says_what_it_lost_nothing(logs, tmp_path, capsys):
    log = tmp_path / "index.bag"
    index_header_byte(logs / "flight.bag", log)
    code, out, err = _run([log, "--out", tmp_path / "out"], capsys)
    (warning,) = [line for line in err.splitlines() if "damaged" in line]
    assert code == 0 and warning.startswith(f"sysid ingest: warning: {log}: damaged: bytes ")
    assert "rebuilt from the chunks), no message lost; dropped 0 of " in warning and "truncated" not in err
    assert _run([logs / "flight.bag", "--out", tmp_path / "pristine"], capsys)[0] == 0
    a, b = Dataset.load(tmp_path / "out"), Dataset.load(tmp_path / "pristine")
    np.testing.assert_array_equal(a.position, b.position)


def test_ros1_bag_with_a_damaged_index_position_is_not_taken_for_a_cut(logs, tmp_path, capsys):
    log = tmp_path / "index_pos.bag"
    data = bytearray((logs / "flight.bag").read_bytes())
    data[data.index(b"index_pos=") + 12] ^= 0x01
    log.write_bytes(bytes(data))
    code, out, err = _run([log, "--out", tmp_path / "out"], capsys)
    (warning,) = [line for line in err.splitlines() if "damaged" in line or "truncated" in line]
    assert code == 0 and warning.startswith(f"sysid ingest: warning: {log}: damaged: bag header at byte 13 says ")
    assert "no message lost" in warning


def test_ros1_bag_burst_within_the_bound_is_read_saying_what_it_dropped(logs, tmp_path, capsys):
    log = tmp_path / "burst.bag"
    burst(logs / "flight.bag", log, 64, 4096)
    code, out, err = _run([log, "--out", tmp_path / "out"], capsys)
    (warning,) = [line for line in err.splitlines() if "damaged" in line]
    assert code == 0 and warning.startswith(f"sysid ingest: warning: {log}: damaged: chunk at byte ")
    assert " message(s) from " in warning and " s (log time)" in warning and "read the rest" in warning
    share = float(warning.split("messages (")[1].split(" %")[0])
    assert 0 < share <= 1.0


def test_salvage_reads_what_a_wide_burst_leaves(logs, tmp_path, capsys):
    log = tmp_path / "burst.bag"
    burst(logs / "flight.bag", log, 600, 100_000)
    code, out, err = _run([log, "--salvage", "--out", tmp_path / "out"], capsys)
    assert code == 0, err
    (warning,) = [line for line in err.splitlines() if "damaged" in line]
    share = float(warning.split("messages (")[1].split(" %")[0])
    assert share > 1.0 and "read the rest" in warning
    ds = Dataset.load(tmp_path / "out")
    assert ds.metadata["reader_options"] == {"salvage": True}
    # a damaged stamp six days away is dropped, not gridded (it made 62 million samples of 27 s)
    (stray,) = [line for line in err.splitlines() if "stamped more than 60 s" in line]
    assert "corrupt time stamps" in stray and ds.position.shape[0] < 2 * 27 * 120


def test_stray_stamps_are_dropped_and_a_second_flight_is_kept():
    from sysid.data.quality import stray_stamps

    one = np.arange(3000) * 8_333_333
    keep, warn = stray_stamps("f", np.concatenate([one, [one[-1] + 6 * 86_400 * 10**9]]))
    assert keep.sum() == 3000 and not keep[-1] and "1 pose frame(s)" in warn[0]
    two = np.concatenate([one, one + one[-1] + 300 * 10**9])  # a second flight five minutes later
    keep, warn = stray_stamps("f", two)
    assert keep.all() and warn == []


def test_a_fifo_in_a_bag_directory_is_refused_instead_of_waiting_forever(logs, tmp_path, capsys):
    """``sysid ingest`` in a process of its own (the exit code, a process that ends); ``--list`` in a thread
    of this one, given as long (a wait for a writer never ends: the thread would be left blocked)."""
    import threading

    bag = tmp_path / "fifo"
    shutil.copytree(logs / "bag2", bag)
    db = next(bag.glob("*.db3"))
    db.unlink()
    os.mkfifo(db)
    said = f"sysid ingest: error: {bag}: {db.name} is not a regular file (a FIFO or device would never end)"
    code = "import sys; from sysid.cli import main; sys.exit(main(sys.argv[1:]))"
    p = subprocess.run([sys.executable, "-c", code, "ingest", str(bag), "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=120)  # it used to wait for a writer forever
    assert p.returncode == 2 and p.stderr.strip() == said
    done = []
    argv = ["ingest", str(bag), "--list", "--out", str(tmp_path / "out")]
    listing = threading.Thread(target=lambda: done.append(main(argv)), daemon=True)
    listing.start()
    listing.join(timeout=120)
    assert not listing.is_alive(), "sysid ingest --list waits on the FIFO"
    assert done == [2] and capsys.readouterr().err.strip() == said
