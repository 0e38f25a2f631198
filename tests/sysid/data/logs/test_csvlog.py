"""Plain CSV log: writer, reader, column mapping and bad input."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysid.errors import InputError, LogFormatError
from sysid.data.frames import position_to_paper
from sysid.data.logs import csvlog
from sysid.data.logs.rosmsg import median_rate
from sysid.data import writers
from sysid.data.writers import csvlog as csvlog_writer
from helpers import flights as _flights


def make_flight(rng, n=600, rate=120.0, gaps=((100, 104), (300, 301))):
    return _flights.make_flight(
        rng, n, rate, gaps, ref_t_ns=(-5_000_000, 1_000_000_000, 2_500_000_000, 4_000_000_000),
        ref_position=((0.0, 0.0, -1.0), (0.5, 0.0, -1.0), (0.5, -0.4, -1.2), (0.0, 0.0, -1.0)))


@pytest.fixture
def flight(rng):
    return make_flight(rng)


def test_round_trip_with_pandas_and_reader(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)

    table = pd.read_csv(path)
    assert list(table.columns) == ["t", *csvlog.POSITION, *csvlog.QUATERNION, *csvlog.REFERENCE]
    assert len(table) == flight.n_samples
    pos = table[["px", "py", "pz"]].to_numpy()
    np.testing.assert_array_equal(np.isnan(pos), np.isnan(flight.position))
    np.testing.assert_array_equal(position_to_paper("ned", pos), flight.position)
    t_ns = np.round(table["t"].to_numpy() * 1e9).astype(np.int64)
    np.testing.assert_array_equal(t_ns, flight.t_ns - flight.t_ns[0])

    log = csvlog.read(path)
    assert log.format == "csv" and log.frame == "ned"
    np.testing.assert_array_equal(log.pose.t_ns, flight.t_ns - flight.t_ns[0])
    np.testing.assert_array_equal(log.pose.position, flight.position)
    np.testing.assert_array_equal(log.pose.quaternion, flight.quaternion)
    assert log.pose.t_ns.dtype == np.int64 and log.pose.position.shape == (flight.n_samples, 3)


def test_reference_is_the_held_reference(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    table = pd.read_csv(path)
    np.testing.assert_array_equal(table[["ref_x", "ref_y", "ref_z"]].to_numpy(), flight.truth_reference)

    log = csvlog.read(path)
    # held at the read-back times, the change-point reference equals the per-row reference
    held = csvlog_writer.held_reference(log.pose.t_ns, log.reference.t_ns, log.reference.position)
    np.testing.assert_array_equal(held, flight.truth_reference)
    np.testing.assert_array_equal(log.reference.position, flight.ref_position)


def test_sha256_and_determinism(flight, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    writers.write("csv", flight, a)
    writers.write("csv", flight, b)
    assert a.read_bytes() == b.read_bytes()
    import hashlib

    assert csvlog.read(a).sha256 == hashlib.sha256(a.read_bytes()).hexdigest()


def test_column_mapping_for_a_users_csv(flight, tmp_path):
    path = tmp_path / "mine.csv"
    writers.write("csv", flight, path)
    table = pd.read_csv(path)
    renamed = {c: f"my_{c}" for c in (*csvlog.REQUIRED, *csvlog.QUATERNION)}
    table.rename(columns=renamed).assign(battery=12.0).to_csv(path, index=False)

    log = csvlog.read(path, columns=renamed)
    np.testing.assert_array_equal(log.pose.position, flight.position)
    assert log.pose.source == "my_px,my_py,my_pz"

    names = [c.name for c in csvlog.list_channels(path, columns=renamed)]
    assert "battery" in names


def test_list_channels(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    pose, ref = csvlog.list_channels(path)
    valid = int(np.all(np.isfinite(flight.position), axis=1).sum())
    assert (pose.role, pose.count) == ("pose", valid)
    assert (ref.role, ref.count) == ("reference", flight.n_samples)
    assert pose.rate_hz == pytest.approx(120.0, rel=0.01)


def test_missing_column(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    pd.read_csv(path).drop(columns=["pz", "ref_y"]).to_csv(path, index=False)
    with pytest.raises(LogFormatError) as err:
        csvlog.read(path)
    assert str(err.value) == (
        f"{path}: missing column(s) pz, ref_y; map them with columns=NAME=COLUMN; identification needs the "
        "commanded reference: map its columns with columns=ref_x=COLUMN,ref_y=COLUMN,ref_z=COLUMN, or give a "
        "side CSV with reference=FILE (columns time,ref_x,ref_y,ref_z; time as in this file)"
    )


def test_missing_mapped_column(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    with pytest.raises(LogFormatError) as err:
        csvlog.read(path, columns={"t": "time"})
    assert str(err.value) == f"{path}: missing column(s) t (as 'time'); map them with columns=NAME=COLUMN"


def test_empty_file(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text("")
    with pytest.raises(LogFormatError) as err:
        csvlog.read(path)
    assert str(err.value) == f"{path}: file is empty"


def test_header_only(tmp_path):
    path = tmp_path / "header.csv"
    path.write_text(",".join(csvlog.CANONICAL) + "\n")
    with pytest.raises(LogFormatError) as err:
        csvlog.read(path)
    assert str(err.value) == f"{path}: file has a header but no data rows"


def test_non_numeric_cell(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    table = pd.read_csv(path)
    table["px"] = table["px"].astype(object)
    table.loc[7, "px"] = "oops"
    table.to_csv(path, index=False)
    with pytest.raises(LogFormatError) as err:
        csvlog.read(path)
    assert str(err.value) == f"{path}: column 'px' holds a non-numeric value 'oops' (data row 8)"


def test_topic_flags_rejected(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    with pytest.raises(InputError) as err:
        csvlog.read(path, pose_topic="/mocap")
    assert str(err.value) == f"{path}: pose_topic does not apply to a plain CSV log; map columns with columns"
    with pytest.raises(TypeError):
        csvlog.read(path, colums={"t": "t"})


def test_simulated_flight_round_trip_and_seeds(tmp_path):
    from sysid.sim.scenarios import simulate_scenario

    flights = [simulate_scenario("random-steps", seed=s, duration=4.0, dropout_probability=0.05) for s in (3, 3, 4)]
    paths = [tmp_path / f"{i}.csv" for i in range(3)]
    for f, p in zip(flights, paths):
        writers.write("csv", f, p)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert paths[0].read_bytes() != paths[2].read_bytes()
    flight = flights[0]
    assert np.isnan(flight.position[:, 0]).any()
    table = pd.read_csv(paths[0])
    np.testing.assert_array_equal(table[["px", "py", "pz"]].to_numpy(), flight.position)
    log = csvlog.read(paths[0])
    np.testing.assert_array_equal(log.pose.position, flight.position)


def test_infinite_values_are_kept_for_ingest_to_flag(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    table = pd.read_csv(path)
    table.loc[20, "py"] = np.inf
    table.to_csv(path, index=False)
    log = csvlog.read(path)
    assert log.pose.position[20, 1] == np.inf and np.isfinite(log.pose.quaternion[20]).all()
    assert np.isnan(log.pose.position[100]).all()  # a blank (occluded) row stays missing


# -- position-only mocap and reference velocity ----------------------------------------
def test_quaternion_columns_are_optional_and_blank_or_nan_quaternions_keep_the_frame(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    table = pd.read_csv(path)
    table.drop(columns=list(csvlog.QUATERNION)).to_csv(tmp_path / "noq.csv", index=False)
    log = csvlog.read(tmp_path / "noq.csv")
    assert np.isnan(log.pose.quaternion).all() and log.pose.quaternion.shape == (len(table), 4)
    np.testing.assert_array_equal(log.pose.position, flight.position)
    blank = table.copy()
    blank[list(csvlog.QUATERNION)] = np.nan  # every quaternion cell empty ("nan" written by pandas: NaN too)
    blank.loc[5, "qx"] = 0.1  # a partly blank quaternion is no attitude for that frame
    blank.to_csv(tmp_path / "blankq.csv", index=False)
    log = csvlog.read(tmp_path / "blankq.csv")
    assert np.isnan(log.pose.quaternion).all()
    np.testing.assert_array_equal(log.pose.position, flight.position)
    pose, _ = csvlog.list_channels(tmp_path / "noq.csv")
    assert pose.name == "px,py,pz" and pose.carries == ("position",)


def test_reference_velocity_columns_and_their_mapping(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    table = pd.read_csv(path)
    ref = table[["ref_x", "ref_y", "ref_z"]].to_numpy()
    table = table.assign(vx=2 * ref[:, 0], vy=2 * ref[:, 1], vz=2 * ref[:, 2])
    table.to_csv(path, index=False)
    plain = csvlog.read(path)
    assert plain.reference.velocity is None and "vx" in [c.name for c in csvlog.list_channels(path)]
    mapping = {"ref_vx": "vx", "ref_vy": "vy", "ref_vz": "vz"}
    log = csvlog.read(path, columns=mapping)
    np.testing.assert_array_equal(log.reference.velocity, 2 * log.reference.position)
    assert log.reference.acceleration is None
    _, ch = csvlog.list_channels(path, columns=mapping)[:2]
    assert ch.carries == ("position", "velocity") and ch.name == "ref_x,ref_y,ref_z,vx,vy,vz"
    # a velocity change alone is a change point of the held reference
    table.loc[300:, "vx"] = 9.0
    table.to_csv(path, index=False)
    log = csvlog.read(path, columns=mapping)
    assert 9.0 in log.reference.velocity[:, 0] and log.reference.t_ns.size == plain.reference.t_ns.size + 1


def test_partial_optional_groups_are_errors(flight, tmp_path):
    path = tmp_path / "flight.csv"
    writers.write("csv", flight, path)
    table = pd.read_csv(path)
    table.drop(columns=["qw"]).to_csv(path, index=False)
    with pytest.raises(LogFormatError, match=r"missing column\(s\) qw; map them"):
        csvlog.read(path)
    table.assign(ref_vx=0.0, ref_vy=0.0).to_csv(path, index=False)
    with pytest.raises(LogFormatError, match=r"missing column\(s\) ref_vz; map them"):
        csvlog.read(path)
    table.to_csv(path, index=False)
    with pytest.raises(LogFormatError, match=r"missing column\(s\) ref_ax \(as 'ax'\), ref_ay, ref_az; map them"):
        csvlog.read(path, columns={"ref_ax": "ax"})
    v = table.assign(ref_vx=0.0, ref_vy=0.0, ref_vz=0.0)
    v.loc[10, "ref_vz"] = np.nan
    v.to_csv(path, index=False)
    with pytest.raises(LogFormatError, match=r"reference velocity columns ref_vx, ref_vy, ref_vz are blank in data row 11"):
        csvlog.read(path)


@pytest.mark.parametrize("unit", ["ns", "us", "ms"])
def test_integer_epoch_time_columns_read_back_exactly(flight, tmp_path, unit):
    path = tmp_path / f"{unit}.csv"
    writers.write("csv", flight, path, time_unit=unit)
    text = path.read_text().splitlines()[1].split(",")[0]
    assert text.isdigit() and len(text) == {"ns": 19, "us": 16, "ms": 13}[unit]  # integers since the epoch
    log = csvlog.read(path)
    f = {"ns": 1, "us": 1_000, "ms": 1_000_000}[unit]
    np.testing.assert_array_equal(log.pose.t_ns, (flight.t_ns + f // 2) // f * f)
    writers.write("csv", flight, tmp_path / "s.csv")
    seconds = csvlog.read(tmp_path / "s.csv")
    np.testing.assert_array_equal(log.pose.position, seconds.pose.position)
    np.testing.assert_array_equal(seconds.pose.t_ns, flight.t_ns - flight.t_ns[0])
    (pose, _) = csvlog.list_channels(path)[:2]
    tracked = np.all(np.isfinite(log.pose.position), axis=1)
    assert pose.rate_hz == median_rate(log.pose.t_ns[tracked]) == pytest.approx(120.0, rel=0.05)  # ms: 8 or 9 ms
    with pytest.raises(LogFormatError, match="beyond the int64 ns range; check time_unit$"):
        csvlog.read(path, time_unit="s")


def test_pose_only_csv_lists_and_takes_a_side_reference(flight, tmp_path):
    path = tmp_path / "pose.csv"
    writers.write("csv", flight, path, time_unit="ns", reference=False)
    assert "ref_x" not in path.read_text().splitlines()[0]
    notes = csvlog.list_notes(path)
    assert notes[1] == "mapping: columns=t=t,px=px,py=py,pz=pz,qx=qx,qy=qy,qz=qz,qw=qw"
    assert notes[-1].startswith("missing: ref_x, ref_y, ref_z: the commanded reference")
    side = tmp_path / "ref.csv"
    side.write_text("time,ref_x,ref_y,ref_z\n" + "".join(
        f"{t},{p[0]!r},{p[1]!r},{p[2]!r}\n" for t, p in zip(flight.ref_t_ns.tolist(), flight.ref_position.tolist())))
    log = csvlog.read(path, reference=side)
    np.testing.assert_array_equal(log.reference.t_ns, flight.ref_t_ns)
    np.testing.assert_array_equal(log.reference.position, flight.ref_position)
    with pytest.raises(InputError, match="^reference: replaces the reference columns; do not map ref_\\* columns with columns too$"):
        csvlog.read(path, reference=side, columns={"ref_x": "px"})


# -- a cell is a number or blank; a column is one quantity (issue 26) --------------------------------------
@pytest.mark.parametrize("text", ["NA", "N/A", "null", "None", "#N/A", "abc"])
@pytest.mark.parametrize("column", ["py", "qx", "ref_x"])
def test_a_text_cell_is_an_error_naming_it(flight, tmp_path, text, column):
    path = tmp_path / "log.csv"
    writers.write("csv", flight, path)
    lines = path.read_text().splitlines()
    names = lines[0].split(",")
    cells = lines[200].split(",")
    cells[names.index(column)] = text
    lines[200] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(LogFormatError) as err:
        csvlog.read(path)
    assert str(err.value) == f"{path}: column {column!r} holds a non-numeric value {text!r} (data row 200)"


@pytest.mark.parametrize("missing", ["", "nan", "NaN"])
def test_a_blank_or_nan_pose_cell_is_an_occluded_frame(flight, tmp_path, missing):
    path = tmp_path / "log.csv"
    writers.write("csv", flight, path)
    lines = path.read_text().splitlines()
    cells = lines[200].split(",")
    cells[2] = missing  # py
    lines[200] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    log = csvlog.read(path)
    assert np.isnan(log.pose.position[199]).all() and np.isfinite(log.pose.position[198]).all()


@pytest.mark.parametrize("columns", [{"py": "px"}, {"px": "pz", "pz": "pz"}, {"ref_x": "px"}])
def test_one_column_mapped_to_two_quantities_is_refused(flight, tmp_path, columns):
    path = tmp_path / "log.csv"
    writers.write("csv", flight, path)
    for fn in (csvlog.read, csvlog.list_channels, csvlog.proposed_mapping):
        with pytest.raises(InputError) as err:
            fn(path, columns=columns)
        assert str(err.value).startswith("columns: column ") and "is mapped to both " in str(err.value)
