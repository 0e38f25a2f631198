"""ArduPilot DataFlash: our writer read back by pymavlink's DFReader, the reader, ingest to segments, bad input.

pymavlink is the independent reader here: what it reads from our files (message names,
instances, values) is what ArduPilot's own tools see.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from helpers.log_formats import ingested_beside_mcap, listed, one_line_exit_2, short_step_flight
from helpers.mcap_flight import make_flight
from pymavlink import DFReader

from sysid.cli import main
from sysid.data import writers
from sysid.data.logs import dataflash, registry
from sysid.data.writers import dataflash as dataflash_writer
from sysid.data.writers.csvlog import held_reference
from sysid.data.writers.ulog import BOOT_US, origin_ns, to_ulog_us
from sysid.errors import InputError, LogFormatError

F32 = 2e-6  # float32 metres at a few metres


@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=3)


@pytest.fixture(scope="module")
def step_flight():
    return short_step_flight()


def _with_feed_forward(flight):
    m = flight.ref_t_ns.size
    v = np.round(np.column_stack([0.1 * np.arange(m), -0.2 * np.ones(m), 0.05 * np.arange(m)]), 3)
    a = np.column_stack([np.zeros(m), 0.3 * np.ones(m), -0.1 * np.ones(m)])
    return dataclasses.replace(flight, ref_velocity=v, ref_acceleration=a)


def _seen(flight):
    return np.all(np.isfinite(flight.position), axis=1)


# ------------------------------------------------------------------ writer, through pymavlink
def test_pymavlink_reads_what_we_write(tmp_path, flight):
    path = tmp_path / "flight.bin"
    writers.write("dataflash", flight, path)
    data = path.read_bytes()
    assert data.startswith(dataflash.MAGIC) and registry.detect(path) == "dataflash"
    log = DFReader.DFReader_binary(str(path))
    names = {log.formats[t].name for t in log.formats}
    assert {"FMT", "FMTU", "UNIT", "MULT", "PARM", "MSG", "XKF1", "VISP", "PSCN", "PSCE", "PSCD"} <= names
    seen = _seen(flight)
    assert log.counts[log.name_to_id["VISP"]] == seen.sum()
    assert log.counts[log.name_to_id["XKF1"]] == 2 * flight.t_ns.size
    first = log.recv_match(type="VISP")
    k = np.flatnonzero(seen)[0]
    assert first.TimeUS == to_ulog_us(flight.t_ns[k : k + 1], origin_ns(flight))[0]
    assert (first.PX, first.PY, first.PZ) == pytest.approx(tuple(flight.position[k]), abs=F32)
    log.rewind()
    cores = {log.recv_match(type="XKF1").C for _ in range(4)}
    assert cores == {0, 1} and {"XKF1[0]", "XKF1[1]"} <= set(log.messages)  # FMTU's '#': instances
    log.rewind()
    psc = log.recv_match(type="PSCD")
    assert psc.TPD == pytest.approx(flight.ref_position[0, 2], abs=F32)
    log.rewind()
    assert "ArduCopter" in log.recv_match(type="MSG").Message


def test_writer_is_deterministic(tmp_path, flight):
    a, b = tmp_path / "a.bin", tmp_path / "b.bin"
    writers.write("dataflash", flight, a)
    writers.write("dataflash", flight, b)
    assert a.read_bytes() == b.read_bytes()


# ------------------------------------------------------------------ reader
@pytest.mark.parametrize("layout", list(dataflash_writer.SETPOINT_LAYOUTS))
def test_round_trip_in_every_firmware_layout(tmp_path, flight, layout):
    flight = _with_feed_forward(flight)
    path = tmp_path / "flight.bin"
    writers.write("dataflash", flight, path, layout=layout)
    log = dataflash.read(path)
    seen = _seen(flight)
    origin = origin_ns(flight)
    assert log.frame == "ned" and log.format == "dataflash" and log.pose.source == "VISP"
    np.testing.assert_array_equal(log.pose.t_ns, to_ulog_us(flight.t_ns[seen], origin).astype(np.int64) * 1000)
    np.testing.assert_allclose(log.pose.position, flight.position[seen], rtol=0, atol=F32)
    q = log.pose.quaternion * np.sign(np.sum(log.pose.quaternion * flight.quaternion[seen], axis=1))[:, None]
    np.testing.assert_allclose(q, flight.quaternion[seen], rtol=0, atol=1e-5)
    ref = log.reference
    assert ref.source == ("PSC/PSCZ" if layout == "4.0" else "PSCN/PSCE/PSCD")
    t_flight = origin + (ref.t_ns - BOOT_US * 1000) + 500  # TimeUS rounds to the nearest us
    np.testing.assert_array_equal(ref.position, held_reference(t_flight, flight.ref_t_ns, flight.ref_position))
    if layout == "4.0":
        assert ref.velocity is None and ref.acceleration is None
    else:
        np.testing.assert_array_equal(ref.velocity, held_reference(t_flight, flight.ref_t_ns, flight.ref_velocity))
        np.testing.assert_allclose(ref.acceleration, held_reference(t_flight, flight.ref_t_ns, flight.ref_acceleration),
                                   rtol=0, atol=1e-7)
    assert not log.warnings


def test_the_ekf_estimate_when_there_is_no_vision_position_and_said(tmp_path, flight):
    path = tmp_path / "ekf.bin"
    writers.write("dataflash", flight, path, vision=False)
    log = dataflash.read(path)
    assert log.pose.source == "XKF1[0]"
    assert any("the EKF's estimate" in w and "no VISP" in w for w in log.warnings)
    assert any("2 EKF cores" in w and "XKF1[1]" in w for w in log.warnings)
    np.testing.assert_allclose(log.pose.position, flight.truth_position, rtol=0, atol=F32)
    other = dataflash.read(path, pose_topic="XKF1[1]")
    assert other.pose.source == "XKF1[1]" and other.pose.t_ns.size == flight.t_ns.size


def test_pose_choices_are_positions_or_refused(tmp_path, flight):
    path = tmp_path / "flight.bin"
    writers.write("dataflash", flight, path)
    with pytest.raises(LogFormatError, match=r"XKF1 is logged in 2 instances \(XKF1\[0\], XKF1\[1\]\)"):
        dataflash.read(path, pose_topic="XKF1")
    with pytest.raises(LogFormatError, match="VISO holds visual odometry: position changes in the body frame"):
        dataflash.read(path, pose_topic="VISO")
    with pytest.raises(LogFormatError, match="no message 'GPS'.*messages with a position: XKF1"):
        dataflash.read(path, pose_topic="GPS")
    with pytest.raises(LogFormatError, match="message PSCN .* has no position columns"):
        dataflash.read(path, pose_topic="PSCN")
    with pytest.raises(LogFormatError, match="not a complete setpoint layout"):
        dataflash.read(path, ref_topic="PSC")


def test_a_log_without_setpoints_says_how_to_give_them(tmp_path, flight):
    path, stripped = tmp_path / "flight.bin", tmp_path / "stripped.bin"
    writers.write("dataflash", flight, path)
    writers.write("dataflash", flight, stripped, layout=None)  # a flight without position control
    with pytest.raises(LogFormatError, match="holds no position setpoints on all three axes.*NTUN bit of LOG_BITMASK.*"
                                             "reference=FILE"):
        dataflash.read(stripped)
    side = tmp_path / "side.csv"
    side.write_text("time,ref_x,ref_y,ref_z\n20.0,0,0,-1.2\n21.0,0.5,0,-1.2\n22.5,0.5,-0.3,-1.0\n24.0,0,0,-1.2\n")
    log = dataflash.read(stripped, reference=str(side))
    np.testing.assert_array_equal(log.reference.t_ns, np.array([20, 21, 22.5, 24]) * 1e9)
    with pytest.raises(InputError, match="replaces the reference topic"):
        dataflash.read(path, reference=str(side), ref_topic="PSCN")


def test_pose_frames_without_setpoints_are_missing():
    t_ref = np.arange(0, 20) * 100_000_000  # 10 Hz for 2 s, then nothing
    t_ref = np.concatenate([t_ref, 5_000_000_000 + np.arange(10) * 100_000_000])
    t = np.arange(0, 6_000_000_000, 10_000_000)
    pose = dataflash.PoseStream(t, np.zeros((t.size, 3)), np.full((t.size, 4), np.nan), "VISP", "VISP")
    masked, n = dataflash._mask_gaps(pose, t_ref)
    gone = np.isnan(masked.position[:, 0])
    assert n == gone.sum() > 0
    assert not gone[t <= 2_000_000_000].any() and gone[(t > 2_060_000_000) & (t < 5_000_000_000)].all()
    assert not gone[(t >= 5_000_000_000) & (t < 6_000_000_000)].any()


def test_truncated_log_is_read_up_to_the_cut(tmp_path, flight):
    path = tmp_path / "flight.bin"
    writers.write("dataflash", flight, path)
    data = path.read_bytes()
    full = dataflash.read(path)
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[: int(len(data) * 0.7) + 7])
    log = dataflash.read(cut)
    n = log.pose.t_ns.size
    assert 0.5 * full.pose.t_ns.size < n < full.pose.t_ns.size
    np.testing.assert_array_equal(log.pose.position, full.pose.position[:n])
    assert any("ends inside" in w for w in log.warnings)


# ------------------------------------------------------------------ ingest, CLI
def test_ingest_cli_gives_identification_ready_segments_as_from_mcap(tmp_path, step_flight, capsys):
    ds, ref = ingested_beside_mcap(tmp_path, "dataflash", step_flight, "flight.bin", capsys)
    assert ds.metadata["frame"]["source"] == "ned"
    assert ds.metadata["topics"] == {"pose": "VISP", "reference": "PSCN/PSCE/PSCD"}
    n = min(ds.t.size, ref.t.size)
    # the paper frame (NED) against the MCAP's ENU ground truth, converted by its own reader
    np.testing.assert_allclose(ds.position[:n], ref.position[:n], rtol=0, atol=2e-6)


def test_simulate_format_dataflash_then_list(tmp_path, capsys):
    path = tmp_path / "hover.bin"
    assert main(["simulate", "--out", str(path), "--format", "dataflash", "--scenario", "hover", "--seed", "2",
                 "--duration", "10"]) == 0  # 10 s of the 30: the listing needs no more
    capsys.readouterr()
    rows, out = listed(path, capsys)
    assert rows["VISP"]["PICKED"] == "pose" and rows["VISP"]["CARRIES"] == "position,orientation"
    assert rows["PSCN"]["PICKED"] == "reference" and rows["PSCD"]["PICKED"] == "reference"
    assert rows["XKF1[0]"]["PICKED"] == "-" and rows["XKF1[1]"]["PICKED"] == "-"
    assert float(rows["VISP"]["RATE_HZ"]) == pytest.approx(120.0, rel=0.01)
    assert "frame: ned" in out


@pytest.mark.parametrize("content, problem", [
    (b"", "file is empty"),
    (b"t,px,py,pz\n0,1,2,3\n", "not an ArduPilot DataFlash log"),
    (dataflash.MAGIC + bytes(86), "no data message"),
])
def test_bad_files_fail_in_one_line_without_output(tmp_path, capsys, content, problem):
    path = tmp_path / "bad.bin"
    path.write_bytes(content)
    line = one_line_exit_2(["ingest", path, "--format", "dataflash", "--out", tmp_path / "ds"], capsys, tmp_path / "ds")
    assert str(path) in line and problem in line


def test_bad_choices_fail_in_one_line(tmp_path, flight, capsys):
    path = tmp_path / "flight.bin"
    writers.write("dataflash", flight, path)
    out = tmp_path / "ds"
    line = one_line_exit_2(["ingest", path, "--pose-topic", "VISV", "--out", out], capsys, out)
    assert "VISV holds vision velocity, not a position" in line and "--pose-topic" in line
    line = one_line_exit_2(["ingest", path, "--rigid-body", "drone", "--out", out], capsys, out)
    assert "--rigid-body" in line and "dataflash" in line
