"""``sysid ingest`` on logs as other projects write them (issue 12): every real log of
``../shared/real-logs/``, EuRoC-style nanosecond CSVs, ``/tf`` trees, truncated and oddly
named bags, Git LFS pointers.  Every bad input is one stderr line naming its file once.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sysid.cli import main
from sysid.data.ingest import ingest
from sysid.data.logs import motive, registry, rosbag1
from sysid.data.logs.rosmsg import median_rate
from helpers.flights import shared_flight
from sysid.data import writers

REAL_LOGS = Path(__file__).resolve().parents[3] / ".." / "shared" / "real-logs"
SUPPLY = "identification needs the commanded reference"
NO_POSE = "no pose topic (expected a message of type geometry_msgs/msg/PoseStamped"
REAL = {  # entry of ../shared/real-logs: (format, what ingest must say)
    "pyulog_sample_log_small.ulg": ("ulog", ("holds no usable position reference", "trajectory_setpoint", SUPPLY)),
    "foxglove_test_ulog.ulg": ("ulog", ("holds no usable position reference", "vehicle_local_position_setpoint",
                                        SUPPLY)),
    "rosbag2_sqlite3_talker": ("bag2", (NO_POSE, "pass --pose-topic TOPIC (with --pose-field PATH")),
    "rosbag2_mcap_cdr_test": ("bag2", (NO_POSE, "/array_topic (test_msgs/msg/Arrays)")),
    "SOURCES.md": (None, ("unrecognised log format (suffix '.md'); pass --format "
                          f"{'|'.join(registry.FORMATS)}",)),
}


@pytest.fixture(scope="module")
def flight():
    return shared_flight("paper-steps", 9, amplitudes=(0.5,), holds=(3.0,), takeoff_hold=4.0, landing_hold=4.0)


def _run(argv, capsys):
    code = main(["ingest", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def _one_error(argv, capsys, tmp_path, source):
    out_dir = tmp_path / "out"
    code, out, err = _run([*argv, "--out", out_dir], capsys)
    assert code == 2 and out == "" and not out_dir.exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"sysid ingest: error: {source}: ") and lines[0].count(str(source)) == 1
    return lines[0]


# -- the real logs ----------------------------------------------------------------------------
def test_every_real_log_is_covered_here():
    assert sorted(p.name for p in REAL_LOGS.iterdir()) == sorted(REAL)


@pytest.mark.parametrize("name", sorted(REAL))
def test_real_log_lists_and_fails_in_one_line_saying_what_is_missing(name, capsys, tmp_path):
    fmt, says = REAL[name]
    log = REAL_LOGS / name
    code, out, err = _run(["--list", log], capsys)
    if fmt is None:
        assert code == 2 and out == "" and err.count("\n") == 1 and says[0] in err
    else:
        assert code == 0 and err == ""
        assert out.startswith(f"{log} ({fmt}):\n  TOPIC/COLUMN")
    line = _one_error([log], capsys, tmp_path, log)
    for fragment in says:
        assert fragment in line


def test_real_talker_bag_is_counted_by_reading_and_its_files_mean_the_bag(capsys):
    bag = REAL_LOGS / "rosbag2_sqlite3_talker"
    for given in (bag, bag / "talker.db3", bag / "metadata.yaml"):
        code, out, err = _run(["--list", given], capsys)
        assert code == 0 and err == ""
        rows = {line.split()[0]: line.split() for line in out.splitlines()[2:]}
        assert rows["/topic"][1:4] == ["std_msgs/msg/String", "10", "2.00"]
        assert rows["/rosout"][2] == "10"
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "talker.db3"]  # nothing left beside it


# -- EuRoC-style nanosecond CSV, --list before any mapping, side reference ---------------------
EUROC = {"t": "#timestamp", "px": "p_RS_R_x [m]", "py": "p_RS_R_y [m]", "pz": "p_RS_R_z [m]",
         "qw": "q_RS_w []", "qx": "q_RS_x []", "qy": "q_RS_y []", "qz": "q_RS_z []"}  # fmt: skip


@pytest.fixture(scope="module")
def euroc(flight, tmp_path_factory):
    d = tmp_path_factory.mktemp("euroc")
    writers.write("csv", flight, d / "plain.csv", time_unit="ns", reference=False)
    table = pd.read_csv(d / "plain.csv", dtype=str, keep_default_na=False).rename(columns=EUROC)
    table = table[list(EUROC.values())]
    table["v_RS_R_x [m s^-1]"] = "0.0"
    table.to_csv(d / "data.csv", index=False)
    pd.DataFrame({"time": [str(t) for t in flight.ref_t_ns], **{
        c: [repr(float(v)) for v in flight.ref_position[:, k]] for k, c in enumerate(("ref_x", "ref_y", "ref_z"))
    }}).to_csv(d / "ref.csv", index=False)  # fmt: skip
    writers.write("mcap", flight, d / "same.mcap")
    return d


def test_ns_csv_lists_columns_mapping_rate_and_what_is_missing(euroc, flight, capsys):
    code, out, err = _run(["--list", euroc / "data.csv"], capsys)
    assert code == 0 and err == ""
    lines = out.splitlines()
    pose = next(line for line in lines if "pose" in line.split())
    tracked = np.all(np.isfinite(flight.position), axis=1)
    assert f"{median_rate(flight.t_ns[tracked]):.2f}" in pose.split()  # the rate, from the int64 ns stamps
    mapping = ("mapping: --columns 't=#timestamp,px=p_RS_R_x [m],py=p_RS_R_y [m],pz=p_RS_R_z [m],"
               "qx=q_RS_x [],qy=q_RS_y [],qz=q_RS_z [],qw=q_RS_w []'")  # fmt: skip
    assert "  " + mapping in lines
    assert "  time: column '#timestamp' in ns (detected; --time-unit to override)" in lines
    missing = next(line for line in lines if line.startswith("  missing: "))
    assert missing.startswith("  missing: ref_x, ref_y, ref_z: the commanded reference") and "--reference FILE" in missing


def test_ns_csv_with_a_side_reference_equals_the_mcap_of_the_same_flight(euroc, capsys, tmp_path):
    line = _one_error([euroc / "data.csv"], capsys, tmp_path, euroc / "data.csv")
    assert "missing column(s) ref_x, ref_y, ref_z" in line and "--reference FILE" in line
    code, out, err = _run([euroc / "data.csv", "--reference", euroc / "ref.csv", "--out", tmp_path / "ds"], capsys)
    assert (code, err) == (0, "")
    meta = json.loads((tmp_path / "ds" / "dataset.json").read_text())["metadata"]
    ds = ingest([euroc / "data.csv"], reference=str(euroc / "ref.csv"))[0]
    ref = ingest([euroc / "same.mcap"])[0]
    assert ds.metadata["t0_ns"] == ref.metadata["t0_ns"] == meta["t0_ns"]  # full ns precision of the epoch stamps
    assert ds.t.size == ref.t.size
    np.testing.assert_allclose(ds.position, ref.position, atol=1e-9, equal_nan=True)
    np.testing.assert_array_equal(ds.reference, ref.reference)
    with_unit = ingest([euroc / "data.csv"], reference=str(euroc / "ref.csv"), time_unit="ns")[0]
    np.testing.assert_array_equal(with_unit.position, ds.position)


# -- /tf ------------------------------------------------------------------------------------
def test_tf_list_marks_the_child_frame_and_ingest_records_the_parent(flight, capsys, tmp_path):
    log = tmp_path / "tf.bag"
    writers.write("bag1", flight, log, pose_type="TFMessage")
    code, out, _ = _run(["--list", log, "--child-frame", "drone"], capsys)
    assert code == 0
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:]}
    assert rows["/tf[drone]"][:4] == ["/tf[drone]", "child", "of", "world"] and rows["/tf[drone]"][-2] == "pose"
    assert rows["/tf[wand]"][-2:] == ["-", "-"] and rows["/tf[drone/camera]"][3] == "drone"
    line = _one_error([log], capsys, tmp_path, log)
    assert line.endswith("TF topic '/tf' carries several bodies (drone (parent world), wand (parent world)); "
                         "pass --child-frame NAME")  # fmt: skip
    code, out, err = _run([log, "--child-frame", "drone", "--out", tmp_path / "ds"], capsys)
    assert (code, err) == (0, "")
    meta = json.loads((tmp_path / "ds" / "dataset.json").read_text())["metadata"]
    assert meta["pose_frames"] == {"parent": "world", "child": "drone"}
    assert meta["reader_options"] == {"child_frame": "drone"}


# -- bags as they come ------------------------------------------------------------------------
def test_truncated_ros1_bag_without_suffix_is_salvaged_with_one_warning(flight, capsys, tmp_path):
    full = tmp_path / "full.bag"
    writers.write("bag1", flight, full, chunk_size=32 * 1024)
    data = full.read_bytes()
    cut = tmp_path / "recording"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    code, out, err = _run([cut, "--format", "bag1", "--out", tmp_path / "ds"], capsys)
    assert code == 0
    (warning,) = err.strip().splitlines()
    assert warning.startswith(f"sysid ingest: warning: {cut}: file is truncated at byte ") and warning.count(str(cut)) == 1
    part, whole = rosbag1.read(cut), rosbag1.read(full)
    n = part.pose.t_ns.size
    assert 0.4 * whole.pose.t_ns.size < n < 0.7 * whole.pose.t_ns.size  # every complete chunk
    np.testing.assert_array_equal(part.pose.t_ns, whole.pose.t_ns[:n])
    np.testing.assert_array_equal(part.pose.position, whole.pose.position[:n])
    (tmp_path / "empty.bag").write_bytes(data[:5000])
    line = _one_error([tmp_path / "empty.bag"], capsys, tmp_path, tmp_path / "empty.bag")
    assert "not a readable ROS 1 bag (" in line and line.endswith(
        "and no complete chunk to salvage before byte 4109 (recording stopped mid-write before its first chunk "
        "was written?)"
    )


# -- messages ---------------------------------------------------------------------------------
LFS = "version https://git-lfs.github.com/spec/v1\noid sha256:" + "0" * 64 + "\nsize 1234567\n"


@pytest.mark.parametrize("name", ["flight.mcap", "flight.bag", "flight.csv", "flight.ulg", "take"])
@pytest.mark.parametrize("fmt", [None, "mcap", "csv", "motive-csv", "bag1", "ulog", "mcap-json"])
def test_git_lfs_pointer_is_recognised_for_every_format(name, fmt, capsys, tmp_path):
    log = tmp_path / name
    log.write_text(LFS)
    argv = [log] + ([] if fmt is None else ["--format", fmt])
    line = _one_error(argv, capsys, tmp_path, log)
    assert line.endswith("is a Git LFS pointer file, not the log itself; run git lfs pull to fetch it")


def test_directory_given_with_a_file_format_says_directory(capsys, tmp_path):
    d = tmp_path / "logs"
    d.mkdir()
    line = _one_error([d, "--format", "mcap"], capsys, tmp_path, d)
    assert line.endswith("is a directory; --format mcap reads a file (only a ROS 2 bag, --format bag2, is a directory)")


def test_motive_list_honours_rigid_body_and_reference_and_refuses_markers_only(flight, capsys, tmp_path):
    take = tmp_path / "take.csv"
    writers.write("motive-csv", flight, take)
    side = tmp_path / "other_ref.csv"
    side.write_text(motive.reference_path(take).read_text())
    rows = {c.name: c.role for c in motive.list_channels(take, rigid_body="drone", reference=side)}
    assert rows["drone"] == "pose" and rows["other_ref.csv"] == "reference"
    code, out, err = _run(["--list", take, "--rigid-body", "quad"], capsys)
    assert code == 2 and err.strip() == f"sysid ingest: error: {take}: no rigid body named 'quad'; rigid bodies: drone"
    lines = take.read_text().splitlines()
    lines[2] = ",".join("Marker" if t == "Rigid Body" else t for t in lines[2].split(","))
    markers = tmp_path / "markers.csv"
    markers.write_text("\n".join(lines) + "\n")
    code, out, err = _run(["--list", markers], capsys)
    assert code == 2 and err.strip() == (
        f"sysid ingest: error: {markers}: export holds no rigid body, only markers "
        "(re-export from Motive with Rigid Bodies enabled)"
    )
