"""Vicon Nexus CSV exports: Nexus's blocks; a segment's position and helical orientation (round trip
against the simulator's ground truth), its angles checked against the subject's markers (Euler angles
detected and left out); a Trajectories-only subject fitted as a rigid body (one or two markers:
position only); subjects chosen with ``rigid_body``; ``sysid ingest --list``; one-line refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from sysid.cli import main
from sysid.data import writers
from sysid.data.frames import position_to_paper, quaternion_to_paper
from sysid.data.ingest import ingest
from sysid.data.logs import registry, vicon
from sysid.data.logs.sideref import change_points
from sysid.data.writers.vicon import MARKERS_M
from sysid.errors import InputError, LogFormatError
from helpers import flights as _flights
from helpers.log_formats import listed, one_line_exit_2

PRECISION = 0.5e-5  # six significant digits of up to ~2000 mm [m]


@pytest.fixture(scope="module")
def flight():
    return _flights.takes_off_and_lands()


@pytest.fixture(scope="module")
def turning(flight):
    """The flight with the drone turning 180 deg in yaw over the trial (about the vertical, positions kept)."""
    t = (flight.t_ns - flight.t_ns[0]) / (flight.t_ns[-1] - flight.t_ns[0])
    q = flight.quaternion.copy()
    seen = np.all(np.isfinite(q), axis=1)
    q[seen] = (Rotation.from_euler("z", np.pi * t[seen, None]) * Rotation.from_quat(q[seen])).as_quat()  # z down: yaw
    return dataclasses.replace(flight, quaternion=q)


@pytest.fixture
def export(flight, tmp_path):
    path = tmp_path / "trial01.csv"
    writers.write("vicon-csv", flight, path)
    return path


def _angle_deg(q_read, q_truth) -> np.ndarray:
    return np.degrees((Rotation.from_quat(q_read).inv() * Rotation.from_quat(q_truth)).magnitude())


def test_layout_is_nexuss(flight, export):
    lines = export.read_text().split("\n")
    n = flight.n_samples
    assert lines[:5] == ["Segments", "120", ",,drone:drone,,,,,", "Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ",
                         ",,deg,deg,deg,mm,mm,mm"]
    assert lines[5].startswith("1,0,") and lines[4 + n].startswith(f"{n},0,") and lines[5 + n] == ""
    assert lines[6 + n:9 + n] == ["Trajectories", "120", ",,drone:m1,,,drone:m2,,,drone:m3,,,drone:m4,,"]
    lost = int(np.flatnonzero(~np.all(np.isfinite(flight.position), axis=1))[0])
    assert lines[5 + lost] == f"{lost + 1},0,,,,,,"  # blank cells where the segment was not reconstructed
    assert registry.detect(export) == "vicon-csv"


@pytest.mark.parametrize("which", ["flight", "turning"])
def test_round_trip_against_the_simulators_ground_truth(which, request, tmp_path):
    f = request.getfixturevalue(which)
    path = tmp_path / "trial01.csv"
    writers.write("vicon-csv", f, path)
    log = vicon.read(path)
    assert (log.format, log.frame, log.pose.source) == ("vicon-csv", "enu", "drone:drone")
    assert log.warnings == ()  # the helical angles checked against the markers: nothing to say
    np.testing.assert_array_equal(np.isnan(log.pose.position), np.isnan(f.position))
    assert np.nanmax(np.abs(position_to_paper("enu", log.pose.position) - f.position)) <= PRECISION
    # the orientation is the segment's, absolute: the simulator's attitude to six digits of the degrees
    seen = np.all(np.isfinite(f.quaternion), axis=1)
    np.testing.assert_array_equal(np.all(np.isfinite(log.pose.quaternion), axis=1), seen)
    assert _angle_deg(quaternion_to_paper("enu", log.pose.quaternion[seen]), f.quaternion[seen]).max() < 1e-3
    # independently of the reader: pandas on the Segments block, millimetres, east-north-up
    table = pd.read_csv(path, skiprows=3, nrows=f.n_samples + 1, header=0).iloc[1:]  # below the units
    east_north_up = f.position[:, [1, 0, 2]] * [1, 1, -1]
    np.testing.assert_allclose(table[["TX", "TY", "TZ"]].to_numpy(dtype=float) / 1e3, east_north_up, atol=PRECISION,
                               rtol=0)
    # frames are numbered from 1 at the nominal rate: time (k - 1) / 120 s on the trial's clock
    np.testing.assert_array_equal(log.pose.t_ns, np.round(np.arange(f.n_samples) * 1e9 / 120).astype(np.int64))
    ref_t, ref_p = change_points(f.ref_t_ns - f.t_ns[0], f.ref_position)
    np.testing.assert_array_equal(log.reference.t_ns, ref_t)
    np.testing.assert_allclose(position_to_paper("enu", log.reference.position), ref_p, atol=1e-6)


def test_ingest_keeps_the_orientation(export):
    ds = ingest([export])[0]
    assert ds.metadata["frame"]["source"] == "enu" and ds.metadata["format"] == "vicon-csv"
    assert ds.has_orientation and not any("orientation" in w for w in ds.metadata["warnings"])


def _euler(path, seq="xyz"):
    """The export with each segment's RX RY RZ replaced by Euler angles ``seq`` of the same rotation [deg]."""
    lines = path.read_text().split("\n")
    out = lines[:5]
    for line in lines[5:lines.index("")]:
        cells = line.split(",")
        if cells[2]:
            rotvec = np.array([float(c) for c in cells[2:5]])
            cells[2:5] = [f"{v:.6g}" for v in Rotation.from_rotvec(rotvec, degrees=True).as_euler(seq, degrees=True)]
        out.append(",".join(cells))
    path.write_text("\n".join(out + lines[lines.index(""):]))


def test_euler_angles_are_found_by_the_markers_and_left_out(turning, tmp_path, capsys):
    path = tmp_path / "euler.csv"
    writers.write("vicon-csv", turning, path)
    _euler(path, "xyz")
    log = vicon.read(path)
    assert np.isnan(log.pose.quaternion).all()  # left out, not read wrong
    assert np.nanmax(np.abs(position_to_paper("enu", log.pose.position) - turning.position)) <= PRECISION
    (warning,) = log.warnings
    assert warning.startswith("'drone:drone': its 4 markers turn by ")
    assert "read as Euler angles 'xyz' (scipy's notation), so the angles are not helical; the orientation is left " \
           "out (positions read)" in warning
    turned = float(warning.split("turn by ")[1].split(" deg")[0])
    assert turned > vicon.TURN_TOLERANCE_DEG
    rows, out = listed(path, capsys)
    assert rows["drone:drone"]["CARRIES"] == "position"
    assert f"  orientation: left out: {warning}" in out.splitlines()
    assert warning in ingest([path])[0].metadata["warnings"]


def test_angles_without_markers_are_read_unchecked_and_said(flight, export, tmp_path):
    path = tmp_path / "segments.csv"
    text = export.read_text()
    path.write_text(text[:text.index("\n\nTrajectories")] + "\n")
    log = vicon.read(path, reference=str(tmp_path / "trial01.reference.csv"))
    assert log.warnings == ("'drone:drone': RX RY RZ read as Nexus's global helical angles (the rotation axis "
                            "scaled by the angle, segment to lab), unchecked: the export has no marker(s) of 'drone' "
                            "to check them against",)
    seen = np.all(np.isfinite(flight.quaternion), axis=1)
    assert _angle_deg(quaternion_to_paper("enu", log.pose.quaternion[seen]), flight.quaternion[seen]).max() < 1e-3


def test_a_trajectories_only_export_is_read_as_a_rigid_body(turning, tmp_path, capsys):
    path = tmp_path / "markers.csv"
    writers.write("vicon-csv", turning, path, segments=False)
    assert path.read_text().startswith("Trajectories\n120\n,,drone:m1,")
    assert registry.detect(path) == "vicon-csv"
    log = vicon.read(path)
    assert (log.pose.source, log.pose.type_name, log.warnings) == ("drone", "vicon markers (4)", ())
    seen = np.all(np.isfinite(turning.position), axis=1)
    np.testing.assert_array_equal(np.all(np.isfinite(log.pose.position), axis=1), seen)
    # the markers are centred on the body's origin: their fit is the body's position
    assert np.abs(position_to_paper("enu", log.pose.position[seen]) - turning.position[seen]).max() < 1e-5
    # independently of the reader: pandas on the Trajectories block, the markers' mean
    table = pd.read_csv(path, skiprows=3, header=0).iloc[1:].to_numpy(dtype=float)[:, 2:] / 1e3
    mean = np.stack([table[:, 3 * k:3 * k + 3] for k in range(4)]).mean(axis=0)
    np.testing.assert_allclose(log.pose.position[seen], mean[seen], atol=1e-5, rtol=0)
    # the orientation: the simulator's attitude relative to the first frame that saw every marker
    k0 = int(np.flatnonzero(seen)[0])
    truth = Rotation.from_quat(turning.quaternion[seen]) * Rotation.from_quat(turning.quaternion[k0]).inv()
    assert _angle_deg(quaternion_to_paper("enu", log.pose.quaternion[seen]), truth.as_quat()).max() < 1e-2
    rows, out = listed(path, capsys)
    assert rows["drone"]["TYPE"] == "vicon markers (4)" and rows["drone"]["CARRIES"] == "position,orientation"
    assert rows["drone"]["PICKED"] == "pose" and "Trajectories block" not in rows
    assert "  orientation: its 4 markers fitted as a rigid body (relative to the first frame that saw every " \
           "marker)" in out.splitlines()
    assert main(["ingest", str(path), "--out", str(tmp_path / "ds")]) == 0
    assert "segments: seg0[" in capsys.readouterr().out


@pytest.mark.parametrize("markers", [1, 2])
def test_one_or_two_markers_give_a_position_only_with_a_warning(flight, tmp_path, capsys, markers):
    path = tmp_path / "few.csv"
    writers.write("vicon-csv", flight, path, segments=False, markers=markers)
    log = vicon.read(path)
    assert np.isnan(log.pose.quaternion).all()
    what = "their mean" if markers == 2 else "its position"
    assert log.warnings == (f"'drone' has no segment and {markers} marker{'s' if markers > 1 else ''}: the pose is "
                            f"{what}, position only (3 markers or more give an orientation)",)
    seen = np.all(np.isfinite(flight.position), axis=1)
    mean = MARKERS_M[:markers].mean(axis=0)
    truth = flight.position[seen] + Rotation.from_quat(flight.quaternion[seen]).apply(mean)
    assert np.abs(position_to_paper("enu", log.pose.position[seen]) - truth).max() < 1e-5
    rows, out = listed(path, capsys)
    assert rows["drone"]["CARRIES"] == "position" and "  orientation: none: the mean of" in out


def _merged(tmp_path, flight, first, second, segments=False):
    """One export holding the Trajectories (and Segments) of two subjects, and its side reference file."""
    parts = []
    for name in (first, second):
        writers.write("vicon-csv", flight, tmp_path / f"{name}.csv", subject=name, segments=segments)
        parts.append((tmp_path / f"{name}.csv").read_text().split("\n"))
    a, b = parts
    out = [x if k < 2 or x == "" or x in ("Segments", "Trajectories", "120") else x + "," + y.split(",", 2)[2]
           for k, (x, y) in enumerate(zip(a, b))]
    path = tmp_path / "two.csv"
    path.write_text("\n".join(out))
    (tmp_path / "two.reference.csv").write_text((tmp_path / f"{first}.reference.csv").read_text())
    return path


@pytest.mark.parametrize("segments", [False, True])
def test_several_subjects_are_refused_naming_rigid_body(flight, tmp_path, capsys, segments):
    path = _merged(tmp_path, flight, "drone", "wand", segments=segments)
    with pytest.raises(LogFormatError) as info:
        vicon.read(path)
    assert str(info.value) == (f"{path}: holds several subjects (drone, wand); pass rigid_body=SUBJECT to pick "
                               "the drone's")
    line = one_line_exit_2(["ingest", path, "--out", tmp_path / "out"], capsys, tmp_path / "out")
    assert line.endswith("holds several subjects (drone, wand); pass --rigid-body SUBJECT to pick the drone's")
    for name in ("drone", "wand"):
        log = vicon.read(path, rigid_body=name)
        assert log.pose.source == (f"{name}:{name}" if segments else name) and log.warnings == ()
    if segments:
        assert vicon.read(path, rigid_body="drone:drone").pose.source == "drone:drone"
    with pytest.raises(LogFormatError, match="no subject, segment or marker named 'cf1' .*; subjects: drone, wand"):
        vicon.read(path, rigid_body="cf1")
    with pytest.raises(InputError, match="pose_topic does not apply: a Nexus export has subjects, not topics; pick "
                                         "the subject with rigid_body=SUBJECT"):
        vicon.read(path, pose_topic="drone")
    rows, out = listed(path, capsys)
    assert {"drone", "wand"} <= {n.split(":")[0] for n in rows} and "  subject: pick one with --rigid-body " \
                                                                      "SUBJECT" in out.splitlines()


@pytest.mark.parametrize("edit, problem", [
    (lambda s: s.replace(",,deg,deg,deg,mm,mm,mm", ",,deg,deg,deg,in,in,in", 1),
     "'drone:drone': position units in, in, in; expected one of mm, cm, m"),
    (lambda s: s.replace(",,deg,deg,deg,mm,mm,mm", ",,grad,grad,grad,mm,mm,mm", 1),
     "'drone:drone': angle units grad, grad, grad; expected one of deg, rad"),
    (lambda s: s.replace("Segments\n120\n", "Segments\nfast\n", 1), "line 2: the Segments block's frame rate is not a number"),
    (lambda s: s.replace("\n2,0,", "\n2,0,0,0,0,x,", 1), "line 7: cell 'x' of the Segments block is not a number"),
    (lambda s: s.replace("\n3,0,", "\n1,0,", 1), "line 8: frame 1 of the Segments block does not follow frame 2"),
    (lambda s: "Header\n" + s, "line 1 is not the start of a Nexus block"),
])
def test_refusals_name_the_file_and_the_problem(export, tmp_path, capsys, edit, problem):
    path = tmp_path / "bad.csv"
    path.write_text(edit(export.read_text()))
    with pytest.raises(LogFormatError) as info:
        vicon.read(path, reference=str(export.parent / "trial01.reference.csv"))
    assert str(info.value).startswith(f"{path}: {problem}")
    line = one_line_exit_2(["ingest", path, "--format", "vicon-csv", "--reference", export.parent / "trial01.reference.csv", "--out",
                            tmp_path / "out"], capsys, tmp_path / "out")
    assert f"{path}: {problem}" in line


def test_missing_side_reference(export):
    (export.parent / "trial01.reference.csv").unlink()
    with pytest.raises(LogFormatError, match=r"trial01.reference.csv is missing \(Nexus does not record the "
                                             r"reference\); give the reference in that file or with reference=FILE"):
        vicon.read(export)


def test_the_writer_refuses_what_nexus_would_not_write(rng, tmp_path):
    f = _flights.make_flight(rng)
    f.quaternion[:] = np.nan
    with pytest.raises(InputError, match="has no orientation; a Nexus segment always has one"):
        writers.write("vicon-csv", f, tmp_path / "f.csv")
    with pytest.raises(InputError, match="markers: must be 1 to 4, not 0"):
        writers.write("vicon-csv", _flights.make_flight(rng), tmp_path / "f.csv", markers=0)


def test_ingest_list_shows_segments_blocks_reference_frame(export, capsys):
    rows, out = listed(export, capsys)
    assert out.splitlines()[0] == f"{export} (vicon-csv):"
    assert rows["drone:drone"]["TYPE"] == "vicon segment" and rows["drone:drone"]["PICKED"] == "pose"
    assert rows["drone:drone"]["CARRIES"] == "position,orientation"
    assert rows["Trajectories block"]["PICKED"] == "-"
    assert rows["trial01.reference.csv"]["PICKED"] == "reference"
    assert out.splitlines()[-4:] == [
        "  pose: drone:drone: the export's only subject, 'drone'",
        "  frame: enu (the Vicon lab frame, Z up; --frame F if the lab was calibrated otherwise)",
        "  units: mm (the units line), read as m",
        "  orientation: RX RY RZ read as Nexus's global helical angles (the rotation axis scaled by the angle, "
        "segment to lab); checked: its 4 markers turn by 0.00 deg RMS in the segment"]
