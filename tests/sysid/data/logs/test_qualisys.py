"""Qualisys Track Manager 6D TSV exports: QTM's layout, round trip against ENU ground truth,
bodies, untracked frames (NaN and zeros), Euler-only exports, refusals and ``sysid ingest --list``."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from sysid.cli import main
from sysid.data import writers
from sysid.data.frames import position_to_paper, quaternion_to_paper
from sysid.data.ingest import ingest
from sysid.data.logs.sideref import change_points
from sysid.data.logs import qualisys, registry
from sysid.errors import InputError, LogFormatError
from helpers import flights as _flights

PRECISION = 0.5e-5 * 1e-3 * 1.001  # QTM's 5 decimals of a millimetre [m]


@pytest.fixture(scope="module")
def flight():
    return _flights.takes_off_and_lands()


@pytest.fixture
def export(flight, tmp_path):
    path = tmp_path / "flight_6D.tsv"
    writers.write("qualisys-tsv", flight, path, wand=True)
    return path


def _rows(path):
    return [line.split("\t") for line in path.read_text().split("\n")[:-1]]


def test_layout_is_qtms(flight, export):
    rows = _rows(export)
    assert [r[0] for r in rows[:10]] == ["NO_OF_FRAMES", "NO_OF_CAMERAS", "NO_OF_BODIES", "FREQUENCY", "NO_OF_ANALOG",
                                         "ANALOG_FREQUENCY", "DESCRIPTION", "TIME_STAMP", "DATA_INCLUDED",
                                         "BODY_NAMES"]
    assert rows[0][1] == str(flight.n_samples) and rows[2][1] == "2" and rows[3][1] == "120"
    assert rows[8][1] == "6D" and rows[9][1:] == ["drone", "wand"]
    body = ["X", "Y", "Z", "Roll", "Pitch", "Yaw", "Residual", *(f"Rot[{k}]" for k in range(9))]
    assert rows[10] == ["Frame", "Time", "drone X", *body[1:], "wand X", *body[1:], ""]  # a tab ends every line
    assert len(rows) == 11 + flight.n_samples and all(len(r) == 2 + 2 * 16 + 1 for r in rows[10:])
    assert rows[11][:2] == ["1", rows[11][1]] and len(rows[11][1].split(".")[1]) == 5
    lost = int(np.flatnonzero(~np.all(np.isfinite(flight.position), axis=1))[0])
    assert rows[11 + lost][2:18] == ["NaN"] * 16 and rows[11 + lost][18] != "NaN"  # the wand was still tracked
    assert registry.detect(export) == "qualisys-tsv"


def test_rotation_matrix_is_column_by_column_and_matches_the_euler_angles(export):
    """QTM's Rot[3 j + i] is R[i, j]; Roll, Pitch, Yaw its default rotated-axes X-Y-Z angles (as a real export
    shows: a -0.66 deg roll has Rot[5] = -sin(0.66 deg))."""
    table = pd.read_csv(export, sep="\t", skiprows=10).iloc[:, :-1].dropna()
    matrix = table[[f"Rot[{k}]" for k in range(9)]].to_numpy().reshape(-1, 3, 3).transpose(0, 2, 1)
    angles = Rotation.from_matrix(matrix).as_euler("XYZ", degrees=True)
    np.testing.assert_allclose(angles, table[["Roll", "Pitch", "Yaw"]].to_numpy(), atol=2e-3)
    roll = Rotation.from_euler("X", -0.6563, degrees=True).as_matrix()
    assert roll[2, 1] < 0  # R[2, 1] = sin(roll): Rot[5] in QTM's order, -0.01145 in the real export


def test_round_trip_against_enu_ground_truth(flight, export):
    log = qualisys.read(export, rigid_body="drone")
    assert (log.format, log.frame, log.pose.source, log.warnings) == ("qualisys-tsv", "enu", "drone", ())
    np.testing.assert_array_equal(np.isnan(log.pose.position), np.isnan(flight.position))
    assert np.nanmax(np.abs(position_to_paper("enu", log.pose.position) - flight.position)) <= PRECISION
    # independently of the reader: pandas on the table, millimetres, east-north-up
    table = pd.read_csv(export, sep="\t", skiprows=10)
    mm = table[["drone X", "Y", "Z"]].to_numpy()
    east_north_up = flight.position[:, [1, 0, 2]] * [1, 1, -1]
    np.testing.assert_allclose(mm / 1e3, east_north_up, atol=PRECISION, rtol=0)
    ok = np.all(np.isfinite(flight.quaternion), axis=1)
    q = quaternion_to_paper("enu", log.pose.quaternion[ok])
    sign = np.sign(np.sum(q * flight.quaternion[ok], axis=1, keepdims=True))
    np.testing.assert_allclose(q * sign, flight.quaternion[ok], atol=2e-5)
    assert np.abs(log.pose.t_ns - flight.t_ns).max() <= 5_000  # 5 decimals of a second
    ref_t, ref_p = change_points(flight.ref_t_ns, flight.ref_position)  # the side file's rows, repeats dropped
    np.testing.assert_array_equal(log.reference.t_ns, ref_t)
    np.testing.assert_allclose(position_to_paper("enu", log.reference.position), ref_p, atol=1e-6)
    ds = ingest([export], rigid_body="drone")[0]
    assert ds.metadata["format"] == "qualisys-tsv" and ds.metadata["frame"]["source"] == "enu"


def test_untracked_frames_written_as_zeros_are_missing_not_at_the_origin(flight, tmp_path):
    path = tmp_path / "old_6D.tsv"
    writers.write("qualisys-tsv", flight, path, occluded="zero")
    lost = ~np.all(np.isfinite(flight.position), axis=1)
    assert "NaN" not in path.read_text() and lost.any()
    log = qualisys.read(path)
    np.testing.assert_array_equal(np.isnan(log.pose.position).any(axis=1), lost)
    assert np.isnan(log.pose.quaternion[lost]).all()


def test_a_body_is_chosen_with_rigid_body(export):
    with pytest.raises(LogFormatError) as info:
        qualisys.read(export)
    assert str(info.value) == f"{export}: several 6DOF bodies (drone, wand); pass rigid_body=NAME to pick one"
    with pytest.raises(LogFormatError, match=r"no 6DOF body named 'cf1'; 6DOF bodies: drone, wand"):
        qualisys.read(export, rigid_body="cf1")
    wand = qualisys.read(export, rigid_body="wand")
    assert wand.pose.source == "wand" and np.isfinite(wand.pose.position).all()
    with pytest.raises(InputError, match="pose_topic does not apply: a QTM export has bodies, not topics; pick the "
                                         "body with rigid_body=NAME"):
        qualisys.read(export, pose_topic="drone")


def test_an_export_with_euler_angles_alone_is_read_for_its_positions(flight, export, tmp_path):
    table = pd.read_csv(export, sep="\t", skiprows=10, dtype=str, keep_default_na=False)
    keep = [c for c in table.columns[:-1] if not c.startswith("Rot")]
    head = export.read_text().split("\n")[:10]
    path = tmp_path / "euler_6D.tsv"
    path.write_text("\n".join(head) + "\n" + table[keep].to_csv(sep="\t", index=False))
    (tmp_path / "euler_6D.reference.csv").write_text((export.parent / "flight_6D.reference.csv").read_text())
    log = qualisys.read(path, rigid_body="drone")
    assert np.isnan(log.pose.quaternion).all()
    assert np.nanmax(np.abs(position_to_paper("enu", log.pose.position) - flight.position)) <= PRECISION
    assert log.warnings == ("body 'drone' has Euler angles (Roll, Pitch, Yaw) but no rotation matrix; their definition "
                            "is a QTM setting the file does not state, so the orientation is left out (positions "
                            "read)",)


def _replace_header(export, tmp_path, key, value):
    lines = export.read_text().split("\n")
    lines = [f"{key}\t{value}" if line.startswith(key + "\t") else line for line in lines]
    path = tmp_path / "edited.tsv"
    path.write_text("\n".join(lines))
    return path


def test_refusals_name_the_file_and_the_problem(export, tmp_path):
    marker = _replace_header(export, tmp_path, "DATA_INCLUDED", "3D")
    with pytest.raises(LogFormatError) as info:
        qualisys.read(marker)
    assert str(info.value) == (f"{marker}: is a QTM 3D export (DATA_INCLUDED '3D'), not 6DOF data: export the rigid "
                               "bodies from QTM as 6D data (TSV export, 6D)")
    bodiless = _replace_header(export, tmp_path, "BODY_NAMES", "")
    with pytest.raises(LogFormatError, match=r"holds no 6DOF body \(BODY_NAMES is empty; NO_OF_BODIES 2\)"):
        qualisys.read(bodiless)
    text = export.read_text().replace("\t1.00000\t", "\tone\t", 1)
    (tmp_path / "text_6D.tsv").write_text(text)
    with pytest.raises(LogFormatError, match=r"non-numeric cell 'one' in data line 1"):
        qualisys.read(tmp_path / "text_6D.tsv", rigid_body="drone")
    (export.parent / "flight_6D.reference.csv").unlink()
    with pytest.raises(LogFormatError, match=r"reference.csv is missing \(QTM does not record the reference\)"):
        qualisys.read(export, rigid_body="drone")
    tsv = tmp_path / "other.tsv"
    tsv.write_text("a\tb\n1\t2\n")
    with pytest.raises(LogFormatError, match=r"its content is not that of a qualisys-tsv log \(suffix '.tsv'\)"):
        registry.detect(tsv)


def test_a_truncated_export_warns(export, tmp_path):
    lines = export.read_text().split("\n")
    path = tmp_path / "cut_6D.tsv"
    path.write_text("\n".join(lines[:-200]) + "\n")
    (tmp_path / "cut_6D.reference.csv").write_text((export.parent / "flight_6D.reference.csv").read_text())
    log = qualisys.read(path, rigid_body="drone")
    assert any("data lines but NO_OF_FRAMES is" in w for w in log.warnings)


def test_a_position_only_flight_is_refused_by_the_writer(rng, tmp_path):
    f = _flights.make_flight(rng)
    f.quaternion[:] = np.nan
    with pytest.raises(InputError, match="has no orientation; a QTM 6DOF body always has one"):
        writers.write("qualisys-tsv", f, tmp_path / "f.tsv")


def test_ingest_list_shows_the_bodies_the_reference_and_the_frame(export, capsys):
    assert main(["ingest", "--list", str(export), "--rigid-body", "drone"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{export} (qualisys-tsv):"
    rows = {line.split()[0]: line.split() for line in out[2:5]}
    assert rows["drone"][-2:] == ["pose", "position,orientation"] and rows["wand"][-2:] == ["-", "-"]
    assert rows["flight_6D.reference.csv"][-2:] == ["reference", "position"]
    assert out[-1] == ("  frame: enu (QTM's lab frame, Z up as QTM calibrates it; --frame F if the lab was "
                       "calibrated otherwise); positions in mm, read as m")
    assert main(["ingest", "--list", str(export)]) == 0  # no body picked among two: none marked
    assert "pose" not in capsys.readouterr().out.split("PICKED", 1)[1].split("reference")[0]
