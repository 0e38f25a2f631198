"""The shipped sample logs hold what the documented command (``make data``) writes.

Compared by decoded values, not by bytes: the simulator's floats come out of BLAS
kernels, which differ between CPUs in the last bits (``data/cf-01.csv`` regenerated on
another machine differs by up to 4e-15), so a digest fails on a fresh machine though
nothing is stale.  Floats must agree to :data:`RTOL` of their column's scale (the error
of a reduction is relative to the magnitudes it sums, not to a value that crosses zero),
text with a fixed number of decimals (Motive exports) also to one unit of its last digit;
everything else must be equal: header lines, column names, topics, schemas, metadata,
message counts, sequence numbers, timestamps (integer nanoseconds, or their nine-decimal
text), strings.  No sample's bytes are a contract (they are all simulator output), so no
digest is compared.  A stale sample (another seed, another plant, a changed writer)
moves values by far more than the tolerance and fails.

Five samples are regenerated whole: they hold every writer (MCAP, ROS 1 bag, Motive CSV with its
side reference, CSV) and both plants (the AR Drone, the Crazyflie class).  The other two
(:data:`PREFIXED`: AR Drone flights, whose plant and program kinds flight-02 and flight-03 hold whole,
in MCAP, which cf-03 holds whole) are regenerated for their first :data:`PREFIX_S` seconds, which
must be the start of the shipped log message for message
(a shorter flight of the same scenario and seed is the start of the full one: its mocap draws no
freezes, the only draws whose order depends on the flight's length), and their length is checked
against their program's: a stale seed, scenario or program of theirs fails as surely as before, for
a tenth of the simulation.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag1 import Reader as Bag1Reader
from rosbags.typesys import Stores, get_typestore

from sysid.sim import sample_data
from sysid.sim.sample_data import SAMPLES, write_samples
from sysid.sim.scenarios import SCENARIOS

DATA = Path(__file__).resolve().parents[3] / "data"
RTOL = 1e-12
"""Largest float difference, relative to the largest magnitude of its column (CSV) or of its
field on its topic (MCAP, bag)."""
LOG_SUFFIXES = (".csv", ".mcap", ".bag")
TIME_COLUMNS = ("t", "time", "Time (Seconds)", "Frame")
"""CSV columns holding timestamps (nine-decimal text of integer nanoseconds) or frame numbers:
compared as text, exactly."""


PREFIXED = ("flight-01.mcap", "flight-04.mcap")
"""Samples regenerated for their first :data:`PREFIX_S` seconds only (see the module docstring)."""
PREFIX_S = 10.0


@pytest.mark.parametrize("row", SAMPLES, ids=[row[0] for row in SAMPLES])
def test_a_shipped_sample_is_what_make_data_writes(row, tmp_path, monkeypatch):
    """One sample at a time (the two test workers share the simulations), `make data`'s own writing."""
    name, fmt, scenario, seed, overrides = row
    if name in PREFIXED:
        row = (name, fmt, scenario, seed, {**overrides, "duration": PREFIX_S})
    monkeypatch.setattr(sample_data, "SAMPLES", (row,))
    assert len(write_samples(tmp_path)) == 1
    written = sorted(tmp_path.iterdir())
    assert written and written[0].stem.startswith(Path(name).stem)  # the log, and its side reference if any
    for path in written:
        assert (DATA / path.name).is_file(), f"data/ lacks {path.name}, which `make data` writes: run `make data`"
        if name in PREFIXED:
            program = SCENARIOS[scenario].program(seed, **overrides)
            assert_same_start(DATA / path.name, path, program.end)
        else:
            assert_same_log(DATA / path.name, path)


def test_every_shipped_log_is_a_samples():
    """data/ holds no log that no sample writes: each is a sample's file or its side reference
    (``<stem>.reference.csv``, what the Motive writer puts beside its export)."""
    stems = {Path(row[0]).stem: row[0] for row in SAMPLES}
    for path in sorted(p for p in DATA.iterdir() if p.suffix in LOG_SUFFIXES):
        stem = path.name.split(".")[0]
        assert stem in stems, f"data/{path.name} is no sample's: remove it or run `make data`"
        assert path.name in (stems[stem], f"{stem}.reference.csv"), f"data/{path.name}: not what `make data` writes"
    assert all((DATA / name).is_file() for name in stems.values())


def assert_same_log(shipped: Path, written: Path) -> None:
    """``shipped`` holds what ``written`` holds: exact structure, floats to :data:`RTOL` (see the module).
    Equal bytes hold equal values (the usual case on the machine that wrote them): decoded only if they differ."""
    compare = {".csv": _compare_csv, ".mcap": _compare_mcap, ".bag": _compare_bag1}[written.suffix]
    if shipped.read_bytes() == written.read_bytes():
        return
    compare(shipped, written, f"{shipped} differs from what `make data` writes ({written})")


# -- CSV (plain and Motive exports, the side reference) ------------------------------------------

def _compare_csv(shipped: Path, written: Path, where: str) -> None:
    a, b = _csv_rows(shipped), _csv_rows(written)
    assert len(a) == len(b), f"{where}: {len(a)} lines, regenerated {len(b)}"
    head = next((k for k, row in enumerate(b) if any(c in TIME_COLUMNS for c in row)), None)
    assert head is not None, f"{where}: no time column ({', '.join(TIME_COLUMNS)}) found"
    assert a[: head + 1] == b[: head + 1], f"{where}: header lines differ"
    names = b[head]
    exact = [j for j, c in enumerate(names) if c in TIME_COLUMNS]
    floats: dict[int, list] = {}
    for k in range(head + 1, len(b)):
        ra, rb = a[k], b[k]
        if ra == rb:
            continue
        assert len(ra) == len(rb), f"{where}: line {k + 1} has {len(ra)} fields, regenerated {len(rb)}"
        for j, (x, y) in enumerate(zip(ra, rb)):
            if x == y:
                continue
            label = f"{where}: line {k + 1}, column {names[j] if j < len(names) else j}"
            assert j not in exact, f"{label}: {x!r} != {y!r}"
            fx, fy = _float(x), _float(y)
            assert fx is not None and fy is not None, f"{label}: {x!r} != {y!r}"
            floats.setdefault(j, []).append((k, fx, fy, _last_digit(x)))
    for j, diffs in floats.items():
        scale = max(abs(v) for row in b[head + 1:] if j < len(row) and (v := _float(row[j])) is not None)
        for k, fx, fy, unit in diffs:
            # a value printed with d decimals flips its last digit when the float beneath it moves by
            # 1e-15 across a rounding boundary: one unit of the last printed digit is the same value
            assert abs(fx - fy) <= RTOL * scale + unit, (
                f"{where}: line {k + 1}, column {names[j]}: {fx!r} != {fy!r} "
                f"(difference {abs(fx - fy):.3g}, allowed {RTOL * scale + unit:.3g})")


def _csv_rows(path: Path) -> list[list[str]]:
    with path.open(newline="") as fh:
        return list(csv.reader(fh))


def _float(text: str) -> float | None:
    """The float a CSV cell spells (with a decimal point or an exponent), else None."""
    if not any(c in text for c in ".eE") or text.strip().lower() in ("nan", "inf", "-inf"):
        return None
    try:
        return float(text)
    except ValueError:
        return None


def _last_digit(text: str) -> float:
    """One unit of the last decimal of fixed-point text (``'0.000508'`` -> 1e-6); 0 with an exponent."""
    if "e" in text.lower() or "." not in text:
        return 0.0
    return 10.0 ** -len(text.split(".", 1)[1])


# -- MCAP (ROS 2 CDR) and ROS 1 bags: every message, decoded --------------------------------------

def _compare_mcap(shipped: Path, written: Path, where: str) -> None:
    _compare_messages(_mcap(shipped), _mcap(written), where)


def _mcap(path: Path):
    decoders = DecoderFactory()
    with path.open("rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        structure = {
            "header": (header.profile, header.library),
            "schemas": {i: (s.name, s.encoding, s.data) for i, s in summary.schemas.items()},
            "channels": {i: (c.topic, c.schema_id, c.message_encoding, c.metadata)
                         for i, c in summary.channels.items()},
            "statistics": summary.statistics,  # message counts per channel, start/end times: integers
            "metadata": [(m.name, m.metadata) for m in reader.iter_metadata()],
            "attachments": [(x.name, x.media_type, x.log_time, x.create_time, x.data)
                            for x in reader.iter_attachments()],
        }
        decode = {i: decoders.decoder_for(c.message_encoding, summary.schemas[c.schema_id])
                  for i, c in summary.channels.items()}
        messages = [((c.topic, m.log_time, m.publish_time, m.sequence), m.data, decode[c.id])
                    for _, c, m in reader.iter_messages(log_time_order=False)]
    return structure, messages


def assert_same_start(shipped: Path, written: Path, duration: float) -> None:
    """The MCAP log ``written`` (the first :data:`PREFIX_S` s of a sample) is the start of ``shipped``,
    message for message (keys exact, floats to :data:`RTOL`), and ``shipped`` holds as many mocap
    frames as a flight of ``duration`` [s] does."""
    where = f"{shipped} does not start as what `make data` writes ({written}, its first {PREFIX_S:g} s)"
    (structure_a, messages_a), (structure_b, messages_b) = _mcap(shipped), _mcap(written)
    for key in structure_b:
        if key != "statistics":  # counts and end times: the shorter flight's
            assert structure_a[key] == structure_b[key], f"{where}: {key} differ"
    k = len(messages_b)
    assert len(messages_a) > k, f"{where}: {len(messages_a)} messages, its start alone {k}"
    assert messages_a[k][0][1] > max(m[0][1] for m in messages_b), f"{where}: a message of its start is missing"
    _compare_messages((structure_b, messages_a[:k]), (structure_b, messages_b), where)
    frames = [sum(1 for m in messages if m[0][0] == "/mocap/drone/pose") for messages in (messages_a, messages_b)]
    rate = (frames[1] - 1) / PREFIX_S
    assert frames[0] == math.floor(duration * rate + 1e-9) + 1, (
        f"{shipped}: {frames[0]} mocap frames, a {duration:g} s flight at {rate:g} Hz has "
        f"{math.floor(duration * rate + 1e-9) + 1}: run `make data`")


def _compare_bag1(shipped: Path, written: Path, where: str) -> None:
    _compare_messages(_bag1(shipped), _bag1(written), where)


def _bag1(path: Path):
    store = get_typestore(Stores.ROS1_NOETIC)
    with Bag1Reader(path) as reader:
        structure = {
            "connections": [(c.id, c.topic, c.msgtype, c.msgdef, c.digest, c.msgcount, c.ext)
                            for c in reader.connections],
            "times": (reader.start_time, reader.end_time, reader.message_count),
        }
        messages = [((c.topic, t), raw, lambda raw, msgtype=c.msgtype: store.deserialize_ros1(raw, msgtype))
                    for c, t, raw in reader.messages()]
    return structure, messages


def _leaves(obj, path: str = ""):
    """``(field path, value)`` of every scalar of a decoded message, in field order."""
    if dataclasses.is_dataclass(obj):
        for f in dataclasses.fields(obj):
            yield from _leaves(getattr(obj, f.name), f"{path}.{f.name}")
    elif hasattr(type(obj), "__slots__") and not isinstance(obj, (str, bytes, int, float)):
        for name in type(obj).__slots__:
            yield from _leaves(getattr(obj, name), f"{path}.{name}")
    elif isinstance(obj, np.ndarray):
        yield from _leaves(obj.tolist(), path)
    elif isinstance(obj, (list, tuple)):
        for k, item in enumerate(obj):
            yield from _leaves(item, f"{path}[{k}]")
    else:
        yield path, obj


def _compare_messages(a, b, where: str) -> None:
    """Messages ``(key, raw bytes, decode)``: the keys (topic, integer times, sequence) equal; the
    messages of a topic where any raw message differs decoded, field by field."""
    (structure_a, messages_a), (structure_b, messages_b) = a, b
    for key in structure_b:
        assert structure_a[key] == structure_b[key], f"{where}: {key} differ"
    assert len(messages_a) == len(messages_b), f"{where}: {len(messages_a)} messages, regenerated {len(messages_b)}"
    differ = set()
    for k, ((key_a, raw_a, _), (key_b, raw_b, _)) in enumerate(zip(messages_a, messages_b)):
        assert key_a == key_b, f"{where}: message {k} is {key_a}, regenerated {key_b}"
        if raw_a != raw_b:
            differ.add(key_b[0])
    columns: dict[tuple, tuple[list, list]] = {}
    for k, ((_, raw_a, decode_a), (key, raw_b, decode_b)) in enumerate(zip(messages_a, messages_b)):
        if key[0] not in differ:
            continue
        leaves_a, leaves_b = list(_leaves(decode_a(raw_a))), list(_leaves(decode_b(raw_b)))
        assert [p for p, _ in leaves_a] == [p for p, _ in leaves_b], f"{where}: message {k} {key} fields differ"
        for (field, x), (_, y) in zip(leaves_a, leaves_b):
            if isinstance(y, float) and isinstance(x, float):
                xs, ys = columns.setdefault((key[0], field), ([], []))
                xs.append(x)
                ys.append(y)
            else:
                assert type(x) is type(y) and x == y, f"{where}: message {k} {key}{field}: {x!r} != {y!r}"
    for (topic, field), (xs, ys) in columns.items():
        x, y = np.array(xs), np.array(ys)
        assert np.array_equal(np.isnan(x), np.isnan(y)), f"{where}: {topic} {field}: NaN in other messages"
        ok = ~np.isnan(y)
        scale = float(np.max(np.abs(y[ok]), initial=0.0))
        np.testing.assert_allclose(x[ok], y[ok], rtol=0, atol=RTOL * scale, err_msg=f"{where}: {topic} {field}")


def test_a_moved_value_is_found_and_last_bits_are_not(tmp_path):
    """The comparison itself (the shipped logs usually come back byte for byte, and then it is not run):
    a float moved by far more than :data:`RTOL` of its column fails, one moved in its last bits passes."""
    rows = _csv_rows(DATA / "cf-01.csv")
    j = rows[0].index("px")
    values = [_float(r[j]) for r in rows]
    k = next(i for i in range(len(rows) // 2, len(rows)) if values[i] is not None)
    x, scale = values[k], max(abs(v) for v in values if v is not None)

    def written(value: float):
        moved = [list(r) for r in rows]
        moved[k][j] = repr(value)
        path = tmp_path / "cf-01.csv"
        with path.open("w", newline="") as fh:
            csv.writer(fh, lineterminator="\n").writerows(moved)
        return path

    assert_same_log(DATA / "cf-01.csv", written(x + 4e-15 * scale))
    try:
        assert_same_log(DATA / "cf-01.csv", written(x + 1e-9 * scale))
    except AssertionError as exc:
        assert f"line {k + 1}, column px" in str(exc)
    else:
        raise AssertionError("a value moved by 1e-9 of its column's scale was not found")
