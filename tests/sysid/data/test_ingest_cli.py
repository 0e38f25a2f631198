"""``sysid ingest`` on real files: output layout, --list, and every bad input of issue 3.

Each bad input exits with code 2 and one stderr line naming the file and the
problem, without a traceback, and leaves no artifact behind.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from sysid.cli import main
from sysid.data.dataset import Dataset
from sysid.data.logs import registry
from sysid.ownership import RECORD
from sysid.sim.scenarios import simulate_scenario
from sysid.data import writers


@pytest.fixture(scope="module")
def flight():
    return simulate_scenario("paper-steps", 3, amplitudes=(0.5,), holds=(3.0,), takeoff_hold=4.0, landing_hold=4.0)


@pytest.fixture(scope="module")
def logs(flight, tmp_path_factory):
    d = tmp_path_factory.mktemp("logs")
    writers.write("mcap", flight, d / "flight.mcap")
    writers.write("csv", flight, d / "flight.csv")
    writers.write("motive-csv", flight, d / "take.csv")
    return d


def _run(argv, capsys):
    code = main(["ingest", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def _bad(argv, out_dir, capsys):
    code, out, err = _run([*argv, "--out", out_dir], capsys)
    assert code == 2
    assert not out_dir.exists()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    return lines[0]


def _csv_edit(src, dst, edit):
    lines = src.read_text().splitlines()
    header = lines[0].split(",")
    rows = [line.split(",") for line in lines[1:]]
    edit(header, rows)
    dst.write_text("\n".join([",".join(header)] + [",".join(r) for r in rows]) + "\n")
    return dst


# -- good input --------------------------------------------------------------------------
def test_one_log_writes_the_dataset_to_out(logs, tmp_path, capsys):
    out = tmp_path / "ds"
    code, stdout, err = _run([logs / "flight.mcap", "--out", out], capsys)
    assert code == 0 and err == ""
    ds = Dataset.load(out)
    assert ds.metadata["format"] == "mcap" and ds.metadata["source"] == str(logs / "flight.mcap")
    assert stdout.startswith(f"{out}: {ds.t.size} samples at 120.00 Hz, 0 gap(s), 0 frozen run(s), segments: seg0[xyz]")


def test_several_logs_write_one_subdirectory_each(logs, tmp_path, capsys):
    out = tmp_path / "all"
    code, stdout, _ = _run([logs / "flight.mcap", logs / "take.csv", "--out", out], capsys)
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == [RECORD, "flight", "take"]  # the record of what ingest wrote
    a, b = Dataset.load(out / "flight"), Dataset.load(out / "take")
    assert (a.metadata["format"], b.metadata["format"]) == ("mcap", "motive-csv")
    # same stems: the full file names are used
    out2 = tmp_path / "same"
    assert _run([logs / "flight.mcap", logs / "flight.csv", "--out", out2], capsys)[0] == 0
    assert sorted(p.name for p in out2.iterdir()) == [RECORD, "flight.csv", "flight.mcap"]
    # re-running over earlier ingest output replaces it
    assert _run([logs / "flight.mcap", "--out", out2], capsys)[0] == 0
    assert (out2 / "dataset.json").is_file() and not (out2 / "flight.csv").exists()


def test_list_prints_channels_and_picks(logs, capsys):
    code, stdout, _ = _run(["--list", logs / "flight.mcap"], capsys)
    assert code == 0
    lines = stdout.splitlines()
    assert lines[0] == f"{logs / 'flight.mcap'} (mcap):"
    assert lines[1].split() == ["TOPIC/COLUMN", "TYPE", "COUNT", "RATE_HZ", "PICKED", "CARRIES"]
    rows = {ln.split()[0]: ln.split() for ln in lines[2:]}
    assert rows["/mocap/drone/pose"][1] == "geometry_msgs/msg/PoseStamped"
    assert rows["/mocap/drone/pose"][4] == "pose" and rows["/reference"][4] == "reference"
    assert rows["/status"][4] == "-"
    assert float(rows["/mocap/drone/pose"][3]) == pytest.approx(120.0, rel=0.01)


def _real_setup(flight):
    """``flight`` as a real setup logs it: position-only mocap that freezes, setpoints with feed-forward."""
    pos = flight.position.copy()
    k = int(np.flatnonzero(flight.truth_position[:, 2] < -0.5)[0]) + 200  # airborne
    pos[k + 1 : k + 5] = pos[k]  # a 4-frame freeze
    velocity = np.gradient(flight.ref_position, axis=0)
    return dataclasses.replace(flight, position=pos, quaternion=np.full_like(flight.quaternion, np.nan),
                               ref_velocity=velocity)  # fmt: skip


def test_real_setup_summary_and_list(flight, tmp_path, capsys):
    log = tmp_path / "cf.mcap"
    writers.write("mcap", _real_setup(flight), log)
    code, stdout, _ = _run(["--list", log], capsys)
    rows = {ln.split()[0]: ln.split() for ln in stdout.splitlines()[2:]}
    assert rows["/mocap/drone/pose"][1:] == ["geometry_msgs/msg/PointStamped", rows["/mocap/drone/pose"][2],
                                             rows["/mocap/drone/pose"][3], "pose", "position"]  # fmt: skip
    assert rows["/reference"][1] == "trajectory_msgs/msg/MultiDOFJointTrajectory"
    assert rows["/reference"][4:] == ["reference", "position,velocity,acceleration"]
    out = tmp_path / "ds"
    code, stdout, err = _run([log, "--out", out], capsys)
    assert code == 0, err
    ds = Dataset.load(out)
    assert ds.metadata["quality"]["frozen"]["runs"] == 1 and ds.reference_velocity is not None
    assert ", 1 gap(s), 1 frozen run(s) (4 frames, longest 0.03" in stdout  # the freeze is a short, interpolated gap
    assert "position-only pose, reference position + velocity, segments:" in stdout


def test_field_options_need_their_topic(logs, tmp_path, capsys):
    assert _bad([logs / "flight.mcap", "--ref-velocity-field", "twist.linear"], tmp_path / "out", capsys) == (
        "sysid ingest: error: --ref-velocity-field: needs --ref-topic naming the topic it applies to"
    )
    assert _bad([logs / "flight.csv", "--ref-velocity-field", "v"], tmp_path / "out", capsys) == (
        f"sysid ingest: error: --ref-velocity-field: does not apply to csv logs ({logs / 'flight.csv'})"
    )
    assert _bad([logs / "flight.mcap", "--freeze-max", "-1"], tmp_path / "out", capsys) == (
        "sysid ingest: error: --freeze-max: must be a duration >= 0 in seconds, got -1.0"
    )


def test_time_source_log_and_velocity_filter_are_recorded(logs, tmp_path, capsys):
    out = tmp_path / "ds"
    code, _, _ = _run([logs / "flight.mcap", "--out", out, "--time-source", "log", "--velocity", "filter"], capsys)
    assert code == 0
    meta = json.loads((out / "dataset.json").read_text())["metadata"]
    assert meta["time_source"] == "log" and meta["velocity"]["method"] == "filter"


def test_truncated_mcap_is_read_up_to_the_cut_with_a_warning(logs, tmp_path, capsys):
    data = (logs / "flight.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 3 // 4])
    out = tmp_path / "ds"
    code, _, err = _run([cut, "--out", out], capsys)
    assert code == 0
    assert err.startswith(f"sysid ingest: warning: {cut}: ")
    assert "truncated" in err
    meta = json.loads((out / "dataset.json").read_text())["metadata"]
    assert len(meta["reader_warnings"]) == 1 and "truncated" in meta["reader_warnings"][0]
    assert meta["reader_warnings"][0] in meta["warnings"]
    full = Dataset.load(_ok(logs / "flight.mcap", tmp_path / "full", capsys))
    part = Dataset.load(out)
    assert 0 < part.t.size < full.t.size
    n = part.t.size
    np.testing.assert_allclose(part.position[:n], full.position[:n], rtol=0, atol=5e-5)  # period re-estimated
    np.testing.assert_array_equal(part.reference[:n], full.reference[:n])


def _ok(log, out, capsys):
    assert _run([log, "--out", out], capsys)[0] == 0
    return out


def test_drop_duplicates_turns_the_error_into_a_warning(flight, tmp_path, capsys):
    t = flight.t_ns.copy()
    t[40] = t[39]
    log = tmp_path / "dup.mcap"
    writers.write("mcap", dataclasses.replace(flight, t_ns=t), log)
    out = tmp_path / "ds"
    code, _, err = _run([log, "--out", out, "--drop-duplicates"], capsys)
    assert code == 0
    assert err.strip() == (
        f"sysid ingest: warning: {log}: dropped 1 pose frame(s) with a duplicate timestamp (first at sample index 40)"
    )


# -- bad input -----------------------------------------------------------------------------
def test_empty_file(tmp_path, capsys):
    log = tmp_path / "empty.mcap"
    log.write_bytes(b"")
    assert _bad([log], tmp_path / "out", capsys) == f"sysid ingest: error: {log}: file is empty"


def test_mcap_cut_before_any_message(logs, tmp_path, capsys):
    log = tmp_path / "cut.mcap"
    log.write_bytes((logs / "flight.mcap").read_bytes()[:40])
    line = _bad([log], tmp_path / "out", capsys)
    assert line.startswith(f"sysid ingest: error: {log}: ")


def test_unknown_topic(logs, tmp_path, capsys):
    log = logs / "flight.mcap"
    assert _bad([log, "--pose-topic", "/nope"], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: unknown topic '/nope' given by --pose-topic; topics: "
        "/mocap/drone/pose (geometry_msgs/msg/PoseStamped), /reference (geometry_msgs/msg/PointStamped), "
        "/status (std_msgs/msg/String)"
    )


def test_wrong_message_type(logs, tmp_path, capsys):
    log = logs / "flight.mcap"
    assert _bad([log, "--ref-topic", "/status"], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: topic '/status' given by --ref-topic has type std_msgs/msg/String, "
        "which cannot carry the reference (expected one of geometry_msgs/msg/PointStamped, "
        "geometry_msgs/msg/PoseStamped, trajectory_msgs/msg/MultiDOFJointTrajectory, mavros_msgs/msg/PositionTarget, "
        "px4_msgs/msg/TrajectorySetpoint, nav_msgs/msg/Odometry); if its messages hold it, name the field with "
        "--ref-field PATH"
    )


def test_no_reference_topic(flight, tmp_path, capsys):
    log = tmp_path / "noref.mcap"
    empty = dataclasses.replace(flight, ref_t_ns=flight.ref_t_ns[:0], ref_position=flight.ref_position[:0])
    writers.write("mcap", empty, log)
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: no reference topic (expected a message of type geometry_msgs/msg/PointStamped, "
        "geometry_msgs/msg/PoseStamped, trajectory_msgs/msg/MultiDOFJointTrajectory, mavros_msgs/msg/PositionTarget, px4_msgs/msg/TrajectorySetpoint besides the pose topic '/mocap/drone/pose'); topics: "
        "/mocap/drone/pose (geometry_msgs/msg/PoseStamped), /reference (geometry_msgs/msg/PointStamped), "
        "/status (std_msgs/msg/String); "
        "identification needs the commanded reference: name its topic with --ref-topic TOPIC, point at its x, y, z "
        "inside a topic of another type with --ref-topic TOPIC --ref-field FIELD, or give a side CSV with "
        "--reference FILE (columns time,ref_x,ref_y,ref_z; time on the log's clock)"
    )


def test_nan_in_reference(flight, tmp_path, capsys):
    log = tmp_path / "nanref.mcap"
    ref = flight.ref_position.copy()
    ref[5, 0] = np.nan  # the writer's rotation to ENU spreads it to every component
    writers.write("mcap", dataclasses.replace(flight, ref_position=ref), log)
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: reference x is NaN at reference sample index 5"
    )


def test_inf_in_pose(logs, tmp_path, capsys):
    def edit(header, rows):
        rows[20][header.index("pz")] = "inf"

    log = _csv_edit(logs / "flight.csv", tmp_path / "inf.csv", edit)
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: pose position z is +Inf at sample index 20"
    )


def test_duplicate_timestamp(flight, tmp_path, capsys):
    t = flight.t_ns.copy()
    t[40] = t[39]
    log = tmp_path / "dup.mcap"
    writers.write("mcap", dataclasses.replace(flight, t_ns=t), log)
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: duplicate pose timestamp at sample index 40 ({t[40]} ns, same as sample 39); "
        "pass --drop-duplicates to drop repeated frames"
    )


def test_backwards_timestamp(logs, tmp_path, capsys):
    def edit(header, rows):
        rows[60], rows[61] = rows[61], rows[60]

    log = _csv_edit(logs / "flight.csv", tmp_path / "back.csv", edit)
    rows = [r.split(",") for r in log.read_text().splitlines()[1:]]
    t61, t60 = (int(round(float(rows[i][0]) * 1e9)) for i in (61, 60))
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: pose timestamps go backwards at sample index 61 ({t61} ns after {t60} ns)"
    )


def test_motive_missing_rigid_body(logs, tmp_path, capsys):
    log = logs / "take.csv"
    assert _bad([log, "--rigid-body", "quad"], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: no rigid body named 'quad'; rigid bodies: drone"
    )


def test_csv_in_millimetres(logs, tmp_path, capsys):
    def edit(header, rows):
        for r in rows:
            for c in ("px", "py", "pz", "ref_x", "ref_y", "ref_z"):
                j = header.index(c)
                if r[j]:
                    r[j] = repr(float(r[j]) * 1000.0)

    log = _csv_edit(logs / "flight.csv", tmp_path / "mm.csv", edit)
    table = np.genfromtxt(log, delimiter=",", names=True)
    p = np.column_stack([table["px"], table["py"], table["pz"]])  # plain CSV is in the paper frame
    i, j = np.argwhere(np.abs(p) == np.nanmax(np.abs(p)))[0]
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: pose position {'xyz'[j]} reaches {p[i, j]:.6g} at sample index {i}, "
        "beyond 50 m of the origin: not a drone arena, or not metres (convert a log in millimetres or centimetres "
        "to metres)"
    )


def test_csv_missing_column(logs, tmp_path, capsys):
    def edit(header, rows):
        j = header.index("pz")
        del header[j]
        for r in rows:
            del r[j]

    log = _csv_edit(logs / "flight.csv", tmp_path / "nocol.csv", edit)
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: missing column(s) pz; map them with --columns NAME=COLUMN"
    )


def test_wrong_frame_says_which_flag(logs, tmp_path, capsys):
    log = logs / "flight.mcap"
    line = _bad([log, "--frame", "ned"], tmp_path / "out", capsys)
    assert line.startswith(f"sysid ingest: error: {log}: the drone is never airborne")
    assert line.endswith("check --frame")


@pytest.mark.parametrize(
    "extra,message",
    [
        (["--columns", "t"], "--columns: expected KEY=COLUMN pairs separated by commas, got 't'"),
        (["--frame", "xyz"], "--frame: unknown frame 'xyz'; expected one of ned, enu, nwu, motive-yup"),
        (["--format", "hdf5"], f"--format: unknown log format 'hdf5'; expected one of {', '.join(registry.FORMATS)}"),
        (["--time-source", "wall"], "--time-source: must be one of header, log, got 'wall'"),
        (["--gap-max", "-1"], "--gap-max: must be a positive number, got -1.0"),
    ],
)
def test_bad_options(logs, tmp_path, capsys, extra, message):
    assert _bad([logs / "flight.mcap", *extra], tmp_path / "out", capsys) == f"sysid ingest: error: {message}"


def test_option_of_another_format(logs, tmp_path, capsys):
    log = logs / "flight.csv"
    assert _bad([log, "--rigid-body", "drone"], tmp_path / "out", capsys) == (
        f"sysid ingest: error: --rigid-body: does not apply to csv logs ({log})"
    )


def test_out_is_never_a_users_file_or_directory(logs, tmp_path, capsys):
    keep = tmp_path / "notes"
    keep.mkdir()
    (keep / "todo.txt").write_text("mine")
    code, _, err = _run([logs / "flight.mcap", "--out", keep], capsys)
    assert code == 2 and (keep / "todo.txt").read_text() == "mine"
    assert err.strip() == f"sysid ingest: error: {keep}: --out exists and is not a dataset directory; refusing to overwrite it"
    code, _, err = _run([logs / "flight.mcap", "--out", logs], capsys)
    assert code == 2 and "overlaps the input log" in err
    assert (logs / "flight.mcap").is_file()


def _tree(root):
    """Every file under ``root`` with its bytes (symbolic links as their target)."""
    return {str(p.relative_to(root)): (os.readlink(p) if p.is_symlink() else p.read_bytes())
            for p in sorted(root.rglob("*")) if p.is_file() or p.is_symlink()}


def _refused(argv, capsys, root, *fragments):
    """``ingest argv`` exits 2 with one line holding every fragment, and no file under ``root`` changed."""
    before = _tree(root)
    code, _, err = _run(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert all(f in lines[0] for f in fragments), lines[0]
    assert _tree(root) == before


def test_a_user_file_inside_an_earlier_output_blocks_its_replacement(logs, tmp_path, capsys):
    # issue 26: the earlier output of two logs, with the user's notes in one dataset's directory
    two = [logs / "flight.mcap", logs / "take.csv"]
    out = tmp_path / "all"
    assert _run([*two, "--out", out], capsys)[0] == 0
    assert _run([*two, "--out", out], capsys)[0] == 0  # its own earlier output: replaced
    (out / "flight" / "notes.txt").write_text("mine")
    _refused([*two, "--out", out], capsys, tmp_path, str(out), "flight/notes.txt, which sysid did not write")
    _refused([logs / "flight.mcap", "--out", out], capsys, tmp_path, str(out), "flight/notes.txt")
    one = tmp_path / "one"
    assert _run([logs / "flight.mcap", "--out", one], capsys)[0] == 0
    (one / "notes.txt").write_text("mine")
    _refused([logs / "flight.mcap", "--out", one], capsys, tmp_path, str(one), "notes.txt")


def test_an_edited_dataset_is_the_users(logs, tmp_path, capsys):
    out = tmp_path / "ds"
    assert _run([logs / "flight.mcap", "--out", out], capsys)[0] == 0
    doc = json.loads((out / "dataset.json").read_text())
    doc["metadata"]["note"] = "checked by hand"
    (out / "dataset.json").write_text(json.dumps(doc))
    _refused([logs / "flight.mcap", "--out", out], capsys, tmp_path, str(out),
             "dataset.json, changed since sysid wrote it")


def test_a_reference_inside_out_is_refused(logs, tmp_path, capsys):
    # issue 26: `--reference FILE --out DIR` with FILE in DIR would lose FILE when DIR is replaced
    out = tmp_path / "ds"
    assert _run([logs / "take.csv", "--out", out], capsys)[0] == 0
    shutil.copy(logs / "take.reference.csv", out / "ref.csv")
    _refused([logs / "take.csv", "--reference", out / "ref.csv", "--out", out], capsys, tmp_path,
             str(out), f"--out holds the reference {out / 'ref.csv'}")


def test_out_that_is_a_symbolic_link_is_refused(logs, tmp_path, capsys):
    real = tmp_path / "real"
    assert _run([logs / "flight.mcap", "--out", real], capsys)[0] == 0
    os.symlink(real, tmp_path / "link")
    _refused([logs / "flight.mcap", "--out", tmp_path / "link"], capsys, tmp_path,
             str(tmp_path / "link"), "symbolic link")
    assert (tmp_path / "link").is_symlink()


def test_a_bad_log_among_several_writes_nothing(logs, tmp_path, capsys):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    line = _bad([logs / "flight.mcap", empty], tmp_path / "out", capsys)
    assert line == f"sysid ingest: error: {empty}: file is empty"


def test_real_process_exit_code_and_single_line(tmp_path):
    log = tmp_path / "empty.bag"
    log.write_bytes(b"")
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "sysid", "ingest", str(log), "--out", str(out)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr == f"sysid ingest: error: {log}: file is empty\n"
    assert proc.stdout == "" and not out.exists()


def test_ambiguous_topics_name_the_flag_and_the_flags_resolve_it(flight, tmp_path, capsys):
    log = tmp_path / "amb.mcap"
    writers.write("mcap", flight, log, pose_topic="/a", ref_topic="/b", ref_type="geometry_msgs/msg/PoseStamped")
    assert _bad([log], tmp_path / "out", capsys) == (
        f"sysid ingest: error: {log}: ambiguous pose topic: /a, /b could all be the pose; pass --pose-topic"
    )
    out = tmp_path / "ds"
    assert _run([log, "--pose-topic", "/a", "--ref-topic", "/b", "--out", out], capsys)[0] == 0
    meta = Dataset.load(out).metadata
    assert meta["topics"] == {"pose": "/a", "reference": "/b"}
    assert meta["types"]["reference"] == "geometry_msgs/msg/PoseStamped"


def test_list_shows_the_topics_forced_by_flags(flight, tmp_path, capsys):
    log = tmp_path / "amb.mcap"
    writers.write("mcap", flight, log, pose_topic="/a", ref_topic="/b", ref_type="geometry_msgs/msg/PoseStamped")
    code, stdout, _ = _run(["--list", log], capsys)
    assert code == 0
    picked = {ln.split()[0]: ln.split()[4] for ln in stdout.splitlines()[2:] if ln.split()[0].startswith("/")}
    assert picked == {"/a": "-", "/b": "-", "/status": "-"}  # ambiguous: nothing picked
    code, stdout, _ = _run(["--list", log, "--pose-topic", "/a", "--ref-topic", "/b"], capsys)
    picked = {ln.split()[0]: ln.split()[4] for ln in stdout.splitlines()[2:] if ln.split()[0].startswith("/")}
    assert picked == {"/a": "pose", "/b": "reference", "/status": "-"}
