"""TUM trajectory text: the benchmark's layout, round trip against ENU ground truth, the frame
inferred (never assumed), side reference, refusals, ``sysid ingest --list``, and a real file."""

from __future__ import annotations


import numpy as np
import pytest

from sysid.cli import main
from sysid.data import writers
from sysid.data.frames import position_to_paper, quaternion_to_paper
from sysid.data.ingest import ingest
from sysid.data.logs.sideref import change_points
from sysid.data.logs import registry, tum
from sysid.errors import InputError, LogFormatError
from helpers import flights as _flights

PRECISION = 0.5e-4  # the benchmark's 4 decimals [m], [s]


@pytest.fixture(scope="module")
def flight():
    return _flights.takes_off_and_lands()


@pytest.fixture
def written(flight, tmp_path):
    path = tmp_path / "groundtruth.txt"
    writers.write("tum", flight, path)
    return path


def _lines(path):
    return path.read_text().splitlines()


def _quaternions_equal(q, truth, atol):
    sign = np.sign(np.sum(q * truth, axis=1, keepdims=True))
    np.testing.assert_allclose(q * sign, truth, atol=atol)


def test_layout_is_the_benchmarks(flight, written):
    lines = _lines(written)
    assert lines[:3] == ["# ground truth trajectory", "# file: 'groundtruth.txt'", "# timestamp tx ty tz qx qy qz qw"]
    rows = [line.split(" ") for line in lines[3:]]
    assert all(len(r) == 8 for r in rows)
    assert all(len(cell.split(".")[1]) == 4 for r in rows for cell in r)  # 4 decimals, as groundtruth.txt
    seen = np.all(np.isfinite(flight.position), axis=1)
    assert len(rows) == seen.sum() < flight.n_samples  # frames the mocap lost are left out
    assert registry.detect(written) == "tum"
    assert (written.parent / "groundtruth.reference.csv").read_text().startswith("time,ref_x,ref_y,ref_z\n")


def test_round_trip_against_enu_ground_truth(flight, written):
    log = tum.read(written)
    assert (log.format, log.frame) == ("tum", "enu")
    assert log.warnings[0].startswith("frame enu inferred from the data (the format states none): the pose rises "
                                      "along +z")
    seen = np.all(np.isfinite(flight.position), axis=1)
    assert np.abs(log.pose.t_ns - flight.t_ns[seen]).max() <= PRECISION * 1e9
    # independently of the reader: numpy on the text, then ENU -> the paper frame
    table = np.loadtxt(written, comments="#")
    np.testing.assert_array_equal(table[:, 1:4], log.pose.position)
    np.testing.assert_allclose(position_to_paper("enu", table[:, 1:4]), flight.position[seen], atol=PRECISION, rtol=0)
    east_north_up = flight.position[seen][:, [1, 0, 2]] * [1, 1, -1]
    np.testing.assert_allclose(log.pose.position, east_north_up, atol=PRECISION, rtol=0)
    _quaternions_equal(quaternion_to_paper("enu", log.pose.quaternion), flight.quaternion[seen], 2e-4)
    ref_t, ref_p = change_points(flight.ref_t_ns, flight.ref_position)  # the side file's rows, repeats dropped
    np.testing.assert_array_equal(log.reference.t_ns, ref_t)
    np.testing.assert_allclose(position_to_paper("enu", log.reference.position), ref_p, atol=1e-6)


def test_ingested_like_the_flight_and_the_frame_said(flight, written):
    ds = ingest([written])[0]
    assert ds.metadata["format"] == "tum" and ds.metadata["frame"]["source"] == "enu"
    assert any(w.startswith("frame enu inferred from the data") for w in ds.metadata["warnings"])
    ok = ds.valid & ~ds.interpolated
    t = ds.metadata["t0_ns"] + np.rint(ds.t * 1e9).astype(np.int64)
    truth = np.column_stack([np.interp(t[ok], flight.t_ns, flight.truth_position[:, a]) for a in range(3)])
    assert np.sqrt(np.mean((ds.position[ok] - truth) ** 2)) < 2e-3  # 1 mm mocap noise, 0.1 mm of decimals


@pytest.mark.parametrize("frame", ["motive-yup", "ned"])
def test_the_frame_is_inferred_whatever_it_was_written_in(flight, tmp_path, frame):
    path = tmp_path / "t.tum"
    writers.write("tum", flight, path, frame=frame)
    log = tum.read(path)
    assert log.frame == frame
    seen = np.all(np.isfinite(flight.position), axis=1)
    np.testing.assert_allclose(position_to_paper(frame, log.pose.position), flight.position[seen], atol=PRECISION)


def test_a_trajectory_that_shows_no_up_axis_has_no_frame_and_ingest_asks_for_it(rng, tmp_path, capsys):
    path = tmp_path / "hover.txt"
    writers.write("tum", _flights.make_flight(rng, n=1200), path)  # starts and stays in the air
    log = tum.read(path)
    assert log.frame is None
    assert log.warnings == ("the format states no frame and the data do not show which axis is up (the trajectory "
                            "does not take off from a level, stay above it and land)",)
    assert main(["ingest", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "--frame" in err[0] and "states no frame" in err[0]
    assert not (tmp_path / "out").exists()
    with pytest.raises(LogFormatError, match=r"states no frame.*; pass frame="):
        ingest([path])
    ds = ingest([path], frame="enu")[0]  # asked for: the frame given is the one used
    assert ds.metadata["frame"]["source"] == "enu" and ds.metadata["frame"]["declared"] is None


def test_sysid_ingest_says_the_frame_in_its_summary_and_warnings(written, tmp_path, capsys):
    assert main(["ingest", str(written), "--out", str(tmp_path / "ds")]) == 0
    out, err = capsys.readouterr()
    assert out.strip().endswith("; frame enu (inferred from the data)") and len(out.strip().splitlines()) == 1
    assert f"sysid ingest: warning: {written}: frame enu inferred from the data (the format states none)" in err


def test_ingest_list_shows_the_trajectory_the_reference_and_the_frame(written, capsys):
    assert main(["ingest", "--list", str(written)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"{written} (tum):"
    rows = {line.split()[0]: line.split() for line in out[2:4]}
    assert rows["groundtruth.txt"][1:3] == ["tum", "trajectory"] and rows["groundtruth.txt"][-2:] == [
        "pose", "position,orientation"]
    assert rows["groundtruth.reference.csv"][-2:] == ["reference", "position"]
    assert out[-1].startswith("  frame: enu inferred from the data (the format states none)")


def test_a_header_row_nan_lines_tabs_and_nanosecond_stamps(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("timestamp tx ty tz qx qy qz qw\n"
                    "1700000000000000000\t1.0 2.0 3.0 0 0 0 1\n"
                    "1700000000010000000 nan nan nan nan nan nan nan\n"
                    "1700000000020000000 1.5 2.5 3.5 0 0 0.70710678 0.70710678\n")
    assert registry.detect(path) == "tum"
    with pytest.raises(LogFormatError, match="beyond the int64 ns range; check time_unit"):
        tum.read(path, reference=str(path))
    log = tum.read(path, time_unit="ns", reference=str(_side(tmp_path, "1700000000000000000")))  # in ns too
    np.testing.assert_array_equal(log.pose.t_ns, [1700000000000000000, 1700000000010000000, 1700000000020000000])
    assert np.isnan(log.pose.position[1]).all() and np.isnan(log.pose.quaternion[1]).all()
    np.testing.assert_array_equal(log.pose.position[2], [1.5, 2.5, 3.5])


def _side(tmp_path, time="1700000000.0"):
    side = tmp_path / "side.csv"
    side.write_text(f"time,ref_x,ref_y,ref_z\n{time},1.0,2.0,3.0\n")
    return side


@pytest.mark.parametrize("text, problem", [
    ("# t x y z\n1 2 3 4 5 6 7\n", "line 2 holds 7 fields; a TUM trajectory has 8 a line (timestamp tx ty tz qx qy qz "
                                   "qw)"),
    ("1700000000.0,1,2,3,0,0,0,1\n", "line 1 holds 1 field (separated by commas: read a CSV table with format=csv)"),
    ("1700000000.0 1 2 3 0 0 0 1\n1700000000.1 1 2 x 0 0 0 1\n", "line 2 holds 'x', not a number"),
    ("1700000000.0 1 2 3 0 0 0 2\n", "pose line 1 has a quaternion of norm 2; a TUM line ends with a unit quaternion"),
    ("# only comments\n", "holds no pose line"),
])
def test_refusals_name_the_file_and_the_problem(tmp_path, text, problem):
    path = tmp_path / "bad.tum"
    path.write_text(text)
    with pytest.raises(LogFormatError) as info:
        tum.read(path)
    assert str(info.value).startswith(f"{path}: {problem}")


def test_a_txt_that_is_not_tum_is_not_read_as_tum(tmp_path):
    for text in ("t,x,y,z\n0.0,1,2,3\n", "hello world\n", "0 1 2 3 4 5 6 7\n", "1 2 3\n4 5 6\n"):
        path = tmp_path / "notes.txt"
        path.write_text(text)
        with pytest.raises(LogFormatError, match=r"its content is not that of a tum log \(suffix '.txt'\); pass "
                                                 r"format=mcap\|"):
            registry.detect(path)


def test_missing_side_reference_and_topics(written, tmp_path):
    (written.parent / "groundtruth.reference.csv").unlink()
    with pytest.raises(LogFormatError) as info:
        tum.read(written)
    assert str(info.value) == (f"{written}: side reference file {written.parent / 'groundtruth.reference.csv'} is "
                               "missing (a TUM trajectory holds no reference); give the reference in that file or "
                               "with reference=FILE (columns time,ref_x,ref_y,ref_z)")
    with pytest.raises(InputError, match="pose_topic does not apply: a TUM trajectory has one pose stream"):
        tum.read(written, pose_topic="/pose")
    with pytest.raises(TypeError, match="the tum reader takes no option 'rigid_body'"):
        tum.read(written, rigid_body="drone")


def test_a_position_only_flight_is_refused_by_the_writer(rng, tmp_path):
    f = _flights.make_flight(rng)
    f.quaternion[:] = np.nan
    with pytest.raises(InputError, match="has no orientation; every line of a TUM trajectory holds a quaternion"):
        writers.write("tum", f, tmp_path / "t.txt")
    assert not (tmp_path / "t.txt").exists()
