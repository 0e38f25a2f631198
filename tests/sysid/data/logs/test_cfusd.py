"""Crazyflie uSD logs: the layout we write byte for byte, the reader, ingest to segments, bad input.

The layout is checked against its description (the firmware's usddeck.c and the decoder
tools/usdlog/cfusdlog.py of bitcraze/crazyflie-firmware): magic 0xBC, version 2, the event
types with their ``name(T)`` variables, records of (uint16 id, uint64 us, payload), CRC-32.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from helpers.log_formats import ingested_beside_mcap, listed, one_line_exit_2, short_step_flight
from helpers.mcap_flight import make_flight

from sysid.cli import main
from sysid.data import writers
from sysid.data.frames import position_to_paper, quaternion_to_paper
from sysid.data.logs import cfusd, registry
from sysid.data.writers.csvlog import held_reference
from sysid.data.writers.ulog import BOOT_US, origin_ns, to_ulog_us
from sysid.errors import InputError, LogFormatError

F32 = 2e-6


@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=3)


@pytest.fixture(scope="module")
def step_flight():
    return short_step_flight()


def _decode_independently(data: bytes) -> dict:
    """The records of a uSD log by the layout alone (a decoder written from its description)."""
    assert data[0] == 0xBC
    version, n = struct.unpack_from("<HH", data, 1)
    at, events = 5, {}
    for _ in range(n):
        (eid,) = struct.unpack_from("<H", data, at)
        end = data.index(b"\0", at + 2)
        name = data[at + 2 : end].decode()
        (nv,) = struct.unpack_from("<H", data, end + 1)
        at, variables = end + 3, []
        for _ in range(nv):
            end = data.index(b"\0", at)
            spec = data[at:end].decode()
            variables.append((spec[:-3], spec[-2]))
            at = end + 1
        events[eid] = (name, variables, struct.Struct("<" + "".join(c for _, c in variables)))
    out = {name: {"t": []} | {v: [] for v, _ in variables} for name, variables, _ in events.values()}
    while at < len(data) - 4:
        eid, t = struct.unpack_from("<HQ", data, at)
        name, variables, body = events[eid]
        values = body.unpack_from(data, at + 10)
        out[name]["t"].append(t)
        for (v, _), x in zip(variables, values):
            out[name][v].append(x)
        at += 10 + body.size
    assert at == len(data) - 4 and version == 2
    return {k: {c: np.array(v) for c, v in cols.items()} for k, cols in out.items()}


# ------------------------------------------------------------------ writer
def test_the_layout_is_the_firmwares(tmp_path, flight):
    path = tmp_path / "log00"
    writers.write("cf-usd", flight, path)
    data = path.read_bytes()
    assert registry.detect(path) == "cf-usd"
    assert struct.unpack("<I", data[-4:])[0] == zlib.crc32(data[:-4])
    assert b"estPose\0" in data and b"locSrv.qw(f)\0" in data and b"fixedFrequency\0" in data
    got = _decode_independently(data)
    seen = np.all(np.isfinite(flight.position), axis=1)
    origin = origin_ns(flight)
    np.testing.assert_array_equal(got["estPose"]["t"], to_ulog_us(flight.t_ns[seen], origin))
    enu = np.column_stack([got["estPose"][f"locSrv.{a}"] for a in "xyz"])
    np.testing.assert_allclose(position_to_paper("enu", enu), flight.position[seen], rtol=0, atol=F32)
    t_ff = got["fixedFrequency"]["t"]
    assert np.all(np.diff(t_ff) == 10_000)  # 100 Hz


def test_writer_is_deterministic(tmp_path, flight):
    a, b = tmp_path / "a", tmp_path / "b"
    writers.write("cf-usd", flight, a)
    writers.write("cf-usd", flight, b)
    assert a.read_bytes() == b.read_bytes()


# ------------------------------------------------------------------ reader
def test_round_trip_enu_against_the_paper_frame(tmp_path, flight):
    path = tmp_path / "log00"
    writers.write("cf-usd", flight, path)
    log = cfusd.read(path)
    seen = np.all(np.isfinite(flight.position), axis=1)
    origin = origin_ns(flight)
    assert log.frame == "enu" and log.pose.source == "estPose:locSrv" and not log.warnings
    np.testing.assert_array_equal(log.pose.t_ns, to_ulog_us(flight.t_ns[seen], origin).astype(np.int64) * 1000)
    np.testing.assert_allclose(position_to_paper("enu", log.pose.position), flight.position[seen], rtol=0, atol=F32)
    q = quaternion_to_paper("enu", log.pose.quaternion)
    q *= np.sign(np.sum(q * flight.quaternion[seen], axis=1))[:, None]
    np.testing.assert_allclose(q, flight.quaternion[seen], rtol=0, atol=1e-6)
    ref = log.reference
    assert ref.source == "fixedFrequency:ctrltarget"
    t_flight = origin + (ref.t_ns - BOOT_US * 1000) + 500
    np.testing.assert_array_equal(position_to_paper("enu", ref.position),
                                  held_reference(t_flight, flight.ref_t_ns, flight.ref_position))
    assert ref.t_ns.size == flight.ref_t_ns.size  # the change points of the 100 Hz samples: one per publication


def test_position_only_mocap_is_an_estposition_event(tmp_path, flight):
    import dataclasses

    pos_only = dataclasses.replace(flight, quaternion=np.full_like(flight.quaternion, np.nan))
    path = tmp_path / "log00"
    writers.write("cf-usd", pos_only, path)
    log = cfusd.read(path)
    assert log.pose.source == "estPosition:locSrv" and np.isnan(log.pose.quaternion).all()
    names = [c.name for c in cfusd.list_channels(path)]
    assert "estPosition" in names  # the event's payload (source)
    with pytest.raises(LogFormatError, match="holds no x, y, z, not a position"):
        cfusd.read(path, pose_topic="estPosition")


def test_pose_choices(tmp_path, flight):
    path = tmp_path / "log00"
    writers.write("cf-usd", flight, path)
    est = cfusd.read(path, pose_topic="fixedFrequency:stateEstimate")
    assert est.pose.source == "fixedFrequency:stateEstimate"
    with pytest.raises(LogFormatError, match="holds a setpoint, not a position"):
        cfusd.read(path, pose_topic="fixedFrequency:ctrltarget")
    with pytest.raises(LogFormatError, match="no variable group 'estPose:stateEstimate'.*estPose:locSrv"):
        cfusd.read(path, pose_topic="estPose:stateEstimate")
    with pytest.raises(LogFormatError, match="is not a setpoint group"):
        cfusd.read(path, ref_topic="estPose:locSrv")


def test_onboard_estimate_only_when_there_is_no_mocap_and_said(tmp_path, flight):
    path = tmp_path / "log00"
    writers.write("cf-usd", flight, path)
    data = path.read_bytes().replace(b"locSrv.", b"locSrX.")  # the mocap variables renamed away
    other = tmp_path / "log01"
    other.write_bytes(data)
    log = cfusd.read(other)
    assert log.pose.source == "fixedFrequency:stateEstimate"
    assert any("the onboard estimate" in w for w in log.warnings)
    assert any("CRC" in w for w in log.warnings)  # the bytes changed: the CRC says so


def test_a_log_cut_by_a_power_loss_is_read_up_to_the_last_whole_record(tmp_path, flight):
    full, cut = tmp_path / "log00", tmp_path / "log01"
    writers.write("cf-usd", flight, full)
    writers.write("cf-usd", flight, cut, closed=False)
    a, b = cfusd.read(full), cfusd.read(cut)
    assert any("no valid CRC" in w for w in b.warnings) and any("cut off" in w for w in b.warnings)
    n = b.pose.t_ns.size
    assert n >= a.pose.t_ns.size - 1
    np.testing.assert_array_equal(b.pose.position, a.pose.position[:n])


def test_no_setpoint_says_how_to_log_it(tmp_path, flight):
    path = tmp_path / "log00"
    writers.write("cf-usd", flight, path)
    other = tmp_path / "log01"
    other.write_bytes(path.read_bytes().replace(b"ctrltarget.", b"ctrltargeX."))
    with pytest.raises(LogFormatError, match="holds no setpoint.*config.txt.*reference=FILE"):
        cfusd.read(other)
    side = tmp_path / "side.csv"
    side.write_text("time,ref_x,ref_y,ref_z\n20.0,0,0,1.2\n21.0,0,0.5,1.2\n22.5,-0.3,0.5,1.0\n24.0,0,0,1.2\n")
    log = cfusd.read(other, reference=str(side))
    assert log.reference.t_ns.size == 4
    with pytest.raises(InputError, match="replaces the reference topic"):
        cfusd.read(path, reference=str(side), ref_topic="fixedFrequency:ctrltarget")


# ------------------------------------------------------------------ ingest, CLI
def test_ingest_cli_gives_identification_ready_segments_as_from_mcap(tmp_path, step_flight, capsys):
    ds, ref = ingested_beside_mcap(tmp_path, "cf-usd", step_flight, "log00", capsys)
    assert ds.metadata["frame"]["source"] == "enu"
    assert ds.metadata["topics"] == {"pose": "estPose:locSrv", "reference": "fixedFrequency:ctrltarget"}
    n = min(ds.t.size, ref.t.size)
    np.testing.assert_allclose(ds.position[:n], ref.position[:n], rtol=0, atol=2e-6)  # ENU -> paper as the MCAP's


def test_simulate_format_cf_usd_then_list(tmp_path, capsys):
    path = tmp_path / "log00"
    assert main(["simulate", "--out", str(path), "--format", "cf-usd", "--scenario", "hover", "--seed", "2",
                 "--duration", "10"]) == 0  # 10 s of the 30: the listing needs no more
    capsys.readouterr()
    rows, out = listed(path, capsys)
    assert rows["estPose:locSrv"]["PICKED"] == "pose"
    assert rows["fixedFrequency:ctrltarget"]["PICKED"] == "reference"
    assert rows["fixedFrequency:ctrltarget"]["CARRIES"] == "position,velocity,acceleration"
    assert float(rows["fixedFrequency:stateEstimate"]["RATE_HZ"]) == pytest.approx(100.0)
    assert "frame: enu" in out


@pytest.mark.parametrize("content, problem", [
    (b"", "file is empty"),
    (b"\xbc\x07\x00\x01\x00", "uSD log version 7"),
    (b"\xbc\x02\x00\x01\x00\xff\xffname", "has no end"),
    (b"\xbc\x02\x00\x01\x00\x01\x00ev\x00\x01\x00x(q)\x00", "is not NAME(T)"),
])
def test_bad_files_fail_in_one_line_without_output(tmp_path, capsys, content, problem):
    path = tmp_path / "log00"
    path.write_bytes(content)
    line = one_line_exit_2(["ingest", path, "--format", "cf-usd", "--out", tmp_path / "ds"], capsys, tmp_path / "ds")
    assert str(path) in line and problem in line
