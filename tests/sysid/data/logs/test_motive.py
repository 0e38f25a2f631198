"""OptiTrack Motive CSV export: writer layout, reader, units, rigid bodies, bad input."""

from __future__ import annotations

import csv

import numpy as np
import pandas as pd
import pytest

from sysid.errors import LogFormatError
from sysid.data.frames import position_to_paper, quaternion_to_paper
from sysid.data.logs import motive
from sysid.data import writers
from helpers import flights as _flights


def make_flight(rng, n=480, rate=120.0, gaps=((50, 53), (200, 201))):
    return _flights.make_flight(rng, n, rate, gaps, t_offset_ns=123_456_789,
                                ref_t_ns=(0, 1_000_000_000, 2_500_000_000))


@pytest.fixture
def flight(rng):
    return make_flight(rng)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_layout_is_motives(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path, wand=True)
    rows = _rows(path)
    meta = dict(zip(rows[0][::2], rows[0][1::2]))
    assert rows[0][:2] == ["Format Version", "1.23"]
    assert meta["Rotation Type"] == "Quaternion" and meta["Length Units"] == "Meters"
    assert meta["Coordinate Space"] == "Global"
    assert float(meta["Capture Frame Rate"]) == pytest.approx(120.0, rel=1e-3)
    assert meta["Total Frames in Take"] == meta["Total Exported Frames"] == str(flight.n_samples)
    assert rows[1] == []
    assert rows[2] == ["", "Type"] + ["Rigid Body"] * 14
    assert rows[3] == ["", "Name"] + ["drone"] * 7 + ["wand"] * 7
    assert rows[4] == ["", "ID"] + ["1"] * 7 + ["2"] * 7
    assert rows[5] == ["", ""] + (["Rotation"] * 4 + ["Position"] * 3) * 2
    assert rows[6] == ["Frame", "Time (Seconds)"] + list("XYZWXYZ") * 2
    assert len(rows) == 7 + flight.n_samples
    assert rows[7 + 50][2:9] == [""] * 7  # occluded frame: blank cells, row kept
    assert rows[7 + 50][9] != ""  # the wand was still tracked


def test_round_trip_with_pandas_and_reader(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)

    # independently of the reader: pandas on the data rows below the Frame row
    table = pd.read_csv(path, skiprows=6)
    pos_src = table.iloc[:, 6:9].to_numpy(dtype=float)
    np.testing.assert_allclose(position_to_paper("motive-yup", pos_src), flight.position, atol=5e-7, rtol=0)
    np.testing.assert_array_equal(np.isnan(pos_src), np.isnan(flight.position))

    log = motive.read(path)
    assert (log.format, log.frame, log.pose.source) == ("motive-csv", "motive-yup", "drone")
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position), flight.position, atol=5e-7, rtol=0)
    ok = np.all(np.isfinite(flight.quaternion), axis=1)
    q = quaternion_to_paper("motive-yup", log.pose.quaternion)
    sign = np.sign(np.sum(q[ok] * flight.quaternion[ok], axis=1, keepdims=True))
    np.testing.assert_allclose(q[ok] * sign, flight.quaternion[ok], atol=2e-6)
    assert np.all(np.isnan(log.pose.quaternion[~ok]))
    # nanosecond times survive: epoch from Capture Start Time + Time (Seconds)
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns)
    assert log.pose.t_ns.dtype == np.int64
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.reference.position), flight.ref_position, atol=5e-7)
    assert log.warnings == ()


def test_millimetres_scaled_to_metres(flight, tmp_path):
    path = tmp_path / "take_mm.csv"
    writers.write("motive-csv", flight, path, units="Millimeters")
    rows = _rows(path)
    k = 10
    px_mm = float(rows[7 + k][6])
    # the file holds millimetres; Motive's X is the paper's x
    assert px_mm == pytest.approx(flight.position[k, 0] * 1000.0, abs=1e-6)
    log = motive.read(path)
    assert log.pose.position[k, 0] == pytest.approx(px_mm / 1000.0, abs=1e-12)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position), flight.position, atol=1e-9)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.reference.position), flight.ref_position, atol=1e-9)


def test_pick_rigid_body(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path, wand=True)
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    assert str(err.value) == f"{path}: several rigid bodies (drone, wand); pass rigid_body=NAME to pick one"
    log = motive.read(path, rigid_body="drone")
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position), flight.position, atol=5e-7)
    wand = motive.read(path, pose_topic="wand")
    assert wand.pose.source == "wand" and np.all(np.isfinite(wand.pose.position))


def test_missing_rigid_body(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path, wand=True)
    with pytest.raises(LogFormatError) as err:
        motive.read(path, rigid_body="quad")
    assert str(err.value) == f"{path}: no rigid body named 'quad'; rigid bodies: drone, wand"


def test_frame_row_located_not_assumed(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    lines = path.read_text().splitlines(keepends=True)
    # an export with an extra header row (e.g. a marker-quality row) above the Frame row
    lines.insert(5, ",Quality,,,,,,,\n")
    path.write_text("".join(lines))
    log = motive.read(path)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position), flight.position, atol=5e-7)


def _euler(path):
    """The export at ``path`` as Motive writes Euler angles: Rotation Type XYZ, Rotation X, Y, Z columns
    (the W column dropped; the angles left as they are, never read)."""
    lines = path.read_text().splitlines()
    w = lines[6].split(",").index("W")
    rows = [lines[0].replace("Rotation Type,Quaternion", "Rotation Type,XYZ", 1), lines[1]]
    rows += [",".join(c for j, c in enumerate(line.split(",")) if j != w) for line in lines[2:]]
    path.write_text("\n".join(rows) + "\n")


def test_euler_rotation_is_left_out_and_positions_read(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    _euler(path)
    log = motive.read(path)
    assert np.isnan(log.pose.quaternion).all()
    tracked = np.all(np.isfinite(flight.position), axis=1)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position[tracked]), flight.position[tracked], atol=5e-7)
    assert "Rotation Type is 'XYZ'; only quaternions are read, so the orientation is left out (positions only)" in log.warnings


def test_euler_rotation_type_over_quaternion_columns_is_refused(flight, tmp_path):
    # issue 26: "Rotation Type,XYZ" above Rotation X, Y, Z, W columns: which one is right is not in the file
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    path.write_text(path.read_text().replace("Rotation Type,Quaternion", "Rotation Type,XYZ", 1))
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    assert str(err.value) == (f"{path}: Rotation Type is 'XYZ' (Euler angles), but rigid body 'drone' has Rotation "
                              "columns X, Y, Z, W (a quaternion): the header contradicts itself; re-export it")


def test_missing_reference_file(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    motive.reference_path(path).unlink()
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    assert str(err.value) == (
        f"{path}: side reference file {tmp_path / 'take.reference.csv'} is missing "
        "(Motive does not record the reference)"
    )


def test_empty_file_and_not_motive(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text("")
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    assert str(err.value) == f"{path}: file is empty"
    other = tmp_path / "plain.csv"
    other.write_text("t,px\n0,1\n")
    with pytest.raises(LogFormatError) as err:
        motive.read(other)
    assert str(err.value) == f"{other}: no 'Frame,Time (Seconds),...' header row; not a Motive CSV export"


def test_list_channels(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path, wand=True)
    drone, wand, ref = motive.list_channels(path)
    assert (drone.name, drone.count, drone.role) == ("drone", int(np.isfinite(flight.position[:, 0]).sum()), "")
    assert (wand.name, wand.count) == ("wand", flight.n_samples)
    assert (ref.name, ref.role, ref.count) == ("take.reference.csv", "reference", 3)
    assert drone.rate_hz == pytest.approx(120.0, rel=0.01)


def test_deterministic(flight, tmp_path):
    writers.write("motive-csv", flight, tmp_path / "a.csv", wand=True)
    writers.write("motive-csv", flight, tmp_path / "b.csv", wand=True)
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_simulated_flight_round_trip_and_seeds(tmp_path):
    from sysid.sim.scenarios import simulate_scenario

    flights = [simulate_scenario("random-steps", seed=s, duration=4.0, dropout_probability=0.05) for s in (3, 3, 4)]
    paths = [tmp_path / f"{i}.csv" for i in range(3)]
    for f, p in zip(flights, paths):
        writers.write("motive-csv", f, p)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != paths[2].read_bytes()
    flight = flights[0]
    assert np.isnan(flight.position[:, 0]).any()
    table = pd.read_csv(paths[0], skiprows=6)
    src = table.iloc[:, 6:9].to_numpy(dtype=float)
    np.testing.assert_allclose(position_to_paper("motive-yup", src), flight.position, atol=5e-7, rtol=0)
    log = motive.read(paths[0])
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position), flight.position, atol=5e-7, rtol=0)
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns)


def test_extra_columns_as_motive_adds_them(flight, tmp_path):
    """Mean Marker Error and rigid-body marker columns (Motive's optional extras) are skipped."""
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    rows = _rows(path)
    extra = {
        2: ["Rigid Body", "Rigid Body Marker", "Rigid Body Marker", "Rigid Body Marker"],
        3: ["drone", "drone:Marker1", "drone:Marker1", "drone:Marker1"],
        4: ["1", "2", "2", "2"],
        5: ["Mean Marker Error", "Position", "Position", "Position"],
        6: ["", "X", "Y", "Z"],
    }
    for i, cells in extra.items():
        rows[i] = rows[i] + cells
    for row in rows[7:]:
        row += ["0.000100", "9.0", "9.0", "9.0"]
    with open(path, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)
    log = motive.read(path)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position), flight.position, atol=5e-7)
    assert [c.name for c in motive.list_channels(path)] == ["drone", "take.reference.csv"]


def test_truncated_export_warns(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-100]))
    log = motive.read(path)
    assert log.warnings == (
        f"{flight.n_samples - 100} data rows but Total Exported Frames is {flight.n_samples} (truncated export?)",
    )
    assert log.pose.t_ns.size == flight.n_samples - 100


def test_frame_rate_mismatch_warns(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path, frame_rate=240.0)
    (warning,) = motive.read(path).warnings
    assert warning.startswith("frames come at 1") and warning.endswith("Hz, the metadata row says 240.000 Hz")


# -- position-only rigid bodies and reference velocity ---------------------------------
def _position_only(flight, rng):
    from dataclasses import replace

    m = flight.ref_t_ns.size
    return replace(flight, quaternion=np.full_like(flight.quaternion, np.nan), ref_velocity=rng.normal(size=(m, 3)))


def test_position_only_body_beside_a_tracked_wand(flight, rng, tmp_path):
    f = _position_only(flight, rng)
    path = tmp_path / "take.csv"
    writers.write("motive-csv", f, path, wand=True)
    rows = _rows(path)
    frame_row = next(i for i, r in enumerate(rows) if r and r[0] == "Frame")
    names, kinds = rows[frame_row - 3], rows[frame_row - 1]
    assert [k for n, k in zip(names, kinds) if n == "drone"] == ["Position"] * 3
    assert [k for n, k in zip(names, kinds) if n == "wand"] == ["Rotation"] * 4 + ["Position"] * 3
    log = motive.read(path, rigid_body="drone")
    assert np.isnan(log.pose.quaternion).all()
    tracked = np.all(np.isfinite(f.position), axis=1)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.pose.position[tracked]), f.position[tracked], atol=5e-7)
    assert np.isnan(log.pose.position[~tracked]).all()
    np.testing.assert_allclose(position_to_paper("motive-yup", log.reference.velocity), f.ref_velocity, atol=5e-7)
    wand = motive.read(path, rigid_body="wand")
    assert np.isfinite(wand.pose.quaternion).all()
    carries = {c.name: c.carries for c in motive.list_channels(path)}
    assert carries == {"drone": ("position",), "wand": ("position", "orientation"), "take.reference.csv": ("position", "velocity")}


def test_reference_velocity_in_export_units(flight, rng, tmp_path):
    f = _position_only(flight, rng)
    path = tmp_path / "take.csv"
    writers.write("motive-csv", f, path, units="Millimeters")
    side = pd.read_csv(motive.reference_path(path))
    assert list(side.columns) == ["time", "ref_x", "ref_y", "ref_z", "ref_vx", "ref_vy", "ref_vz"]
    log = motive.read(path)
    np.testing.assert_allclose(position_to_paper("motive-yup", log.reference.velocity), f.ref_velocity, atol=5e-9)
    side.drop(columns=["ref_vy"]).to_csv(motive.reference_path(path), index=False)
    with pytest.raises(LogFormatError, match=r"take.reference.csv: reference velocity column\(s\) ref_vy missing beside ref_vx, ref_vz"):
        motive.read(path)


# -- units and conventions are read from the file or refused (issue 26) -----------------------------------
def test_an_export_that_states_no_length_units_is_refused(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    path.write_text(path.read_text().replace(",Length Units,Meters", "", 1))
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    assert str(err.value) == (f"{path}: the metadata row states no Length Units, so the unit of the positions is "
                              "unknown; re-export it from Motive (which writes one of Meters, Centimeters, Millimeters)")


@pytest.mark.parametrize("units", ["Centimeters", "Millimeters"])
def test_an_export_in_other_units_is_read_in_metres(flight, tmp_path, units):
    writers.write("motive-csv", flight, tmp_path / "m.csv")
    writers.write("motive-csv", flight, tmp_path / "x.csv", units=units)
    m, x = motive.read(tmp_path / "m.csv"), motive.read(tmp_path / "x.csv")
    np.testing.assert_allclose(x.pose.position, m.pose.position, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(x.reference.position, m.reference.position, atol=1e-6)


def test_a_metre_side_reference_beside_a_millimetre_export_is_refused(flight, tmp_path):
    writers.write("motive-csv", flight, tmp_path / "m.csv")
    path = tmp_path / "mm.csv"
    writers.write("motive-csv", flight, path, units="Millimeters")
    motive.reference_path(path).write_text(motive.reference_path(tmp_path / "m.csv").read_text())
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    message = str(err.value)
    assert message.startswith(f"{motive.reference_path(path)}: its values are not in the length unit of {path} "
                              "(Millimeters) (it looks like metres): the reference tracks the pose when multiplied by 1000")


def test_a_side_reference_in_milliseconds_is_refused(flight, tmp_path):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    ref = motive.reference_path(path)
    table = pd.read_csv(ref, dtype=str)
    table["time"] = [f"{float(t) * 1000:.3f}" for t in table["time"]]
    table.to_csv(ref, index=False)
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    assert str(err.value).startswith(f"{ref}: its time column is in ms, not in s like that of {path}: the reference "
                                     "tracks the pose with its times x 0.001")


@pytest.mark.parametrize("text", ["NA", "null", "None", "-"])
def test_a_text_cell_is_an_error_not_an_occluded_frame(flight, tmp_path, text):
    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    lines = path.read_text().splitlines()
    cells = lines[7 + 100].split(",")
    cells[6] = text  # position X of data row 101
    lines[7 + 100] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError) as err:
        motive.read(path)
    assert str(err.value) == f"{path}: non-numeric cell {text!r} in data row 101"


def test_a_byte_order_mark_does_not_hide_the_format(flight, tmp_path):
    from sysid.data.logs import registry

    path = tmp_path / "take.csv"
    writers.write("motive-csv", flight, path)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    assert registry.detect(path) == "motive-csv"
    assert motive.read(path).pose.t_ns.size == flight.n_samples
