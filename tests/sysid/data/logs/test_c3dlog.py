"""C3D: our writer read back by the c3d package, the rigid fit, the frame from the data, bad input.

``../shared/real-logs/`` holds no C3D file yet; ezc3d's MIT test files (Vicon Nexus, Qualisys QTM, NDI
Optotrak) were tried by hand (issue 25's closing note) and are proposed for it.
"""

from __future__ import annotations

import dataclasses
import warnings

import c3d
import numpy as np
import pytest
from helpers.log_formats import ingested_beside_mcap, listed, one_line_exit_2, short_step_flight
from helpers.mcap_flight import make_flight

from sysid.cli import main
from sysid.data import writers
from sysid.data.frames import position_to_paper, quaternion_to_paper
from sysid.data.logs import c3dlog, registry
from sysid.data.logs.reader import ReaderOptions
from sysid.data.writers import c3dlog as c3d_writer
from sysid.data.writers.csvlog import held_reference
from sysid.errors import LogFormatError



@pytest.fixture(scope="module")
def flight():
    return make_flight(seed=3, duration=12.0)


@pytest.fixture(scope="module")
def step_flight():
    return short_step_flight()


def _frames(path):
    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = c3d.Reader(fh)
        labels = [s.strip() for s in r.point_labels]
        points = np.array([p.copy() for _, p, _ in r.read_frames()])
    return r, labels, points


# ------------------------------------------------------------------ writer, through the c3d package
def test_the_c3d_package_reads_what_we_write(tmp_path, step_flight):
    path = tmp_path / "flight.c3d"
    writers.write("c3d", step_flight, path, wand=True)
    assert registry.detect(path) == "c3d"
    r, labels, points = _frames(path)
    assert labels[:4] == ["drone:m1", "drone:m2", "drone:m3", "drone:m4"] and labels[4:7] == ["wand:w1", "wand:w2",
                                                                                              "wand:w3"]
    assert r.get("POINT:UNITS").string_value.strip() == "mm" and r.get_screen_axis() == ("+X", "+Z")
    assert r.get("POINT:ANGLES").string_value.strip() == "drone:Angles" and r.analog_used == 2
    assert points.shape[0] == step_flight.t_ns.size
    lost = points[:, :4, 3] < 0
    occluded = ~np.all(np.isfinite(step_flight.position), axis=1)
    assert lost[occluded].all() and 0 < lost[~occluded].mean() < 0.05  # one marker lost now and then
    assert np.all(points[:, :4, :3][lost] == 0)  # occluded markers are zeros, as Vicon writes them
    centroid = points[:, :4, :3].mean(axis=1) / 1000  # all four seen: the layout's centroid is the drone
    full = ~lost.any(axis=1)
    np.testing.assert_allclose(position_to_paper("enu", centroid[full]), step_flight.position[full], rtol=0, atol=1e-6)


def test_writer_is_deterministic(tmp_path, flight):
    a, b = tmp_path / "a.c3d", tmp_path / "b.c3d"
    writers.write("c3d", flight, a)
    writers.write("c3d", flight, b)
    assert a.read_bytes() == b.read_bytes()
    assert c3dlog.reference_path(a).read_text() == c3dlog.reference_path(b).read_text()


# ------------------------------------------------------------------ reader
@pytest.mark.parametrize("frame, units, point_scale", [("enu", "mm", -1.0), ("motive-yup", "m", -1.0),
                                                       ("enu", "mm", 0.05)])
def test_round_trip_against_the_paper_frame(tmp_path, step_flight, frame, units, point_scale):
    path = tmp_path / "flight.c3d"
    writers.write("c3d", step_flight, path, frame=frame, units=units, point_scale=point_scale, wand=False)
    log = c3dlog.read(path)
    assert log.frame == frame  # from the data alone: C3D states no up axis
    assert any(w.startswith(f"frame {frame} inferred from the data") for w in log.warnings)
    t0 = step_flight.t_ns[0]
    assert log.pose.t_ns[0] == 0 and abs(np.diff(log.pose.t_ns).mean() - np.diff(step_flight.t_ns).mean()) < 1
    seen = np.all(np.isfinite(log.pose.position), axis=1)
    occluded = ~np.all(np.isfinite(step_flight.position), axis=1)
    assert not seen[occluded].any() and seen[~occluded].all()  # missing where occluded, never zeros
    tol = 1e-6 if point_scale < 0 else 0.15e-3  # int16 storage: 0.05 mm steps, through the rigid fit
    np.testing.assert_allclose(position_to_paper(frame, log.pose.position[seen]), step_flight.position[seen],
                               rtol=0, atol=tol)
    # orientation: relative to the first frame that saw every marker
    k0 = np.flatnonzero(seen)[0]
    q = quaternion_to_paper(frame, log.pose.quaternion[seen])
    from scipy.spatial.transform import Rotation

    truth = Rotation.from_quat(step_flight.quaternion[seen]) * Rotation.from_quat(step_flight.quaternion[k0]).inv()
    angle = (Rotation.from_quat(q).inv() * truth).magnitude()
    assert angle.max() < (1e-5 if point_scale < 0 else 5e-3)
    ref = log.reference
    scale = {"mm": 1e-3, "m": 1.0}[units]
    expect = held_reference(t0 + ref.t_ns, step_flight.ref_t_ns, step_flight.ref_position)
    np.testing.assert_allclose(position_to_paper(frame, ref.position), expect, rtol=0, atol=scale * 1e-6)


def test_rigid_fit_survives_a_lost_marker_and_refuses_a_ghost(tmp_path, flight):
    path = tmp_path / "flight.c3d"
    writers.write("c3d", flight, path, dropout=0.2)
    log = c3dlog.read(path)
    seen = np.all(np.isfinite(log.pose.position), axis=1)
    occluded = ~np.all(np.isfinite(flight.position), axis=1)
    assert seen[~occluded].all()  # three markers of four are enough
    np.testing.assert_allclose(position_to_paper("enu", log.pose.position[seen]), flight.position[seen], rtol=0,
                               atol=1e-6)
    assert not any("do not fit" in w for w in log.warnings)
    xyz = np.repeat(c3d_writer.MARKERS[None], 5, axis=0)
    xyz[2, 1] += [0.05, 0, 0]  # a marker 5 cm off its place: not the rigid body
    pos, quat, found = c3dlog.rigid_pose("f", "drone:", xyz, np.ones((5, 4), dtype=bool))
    assert np.isnan(pos[2]).all() and np.isfinite(pos[[0, 1, 3, 4]]).all()
    assert "do not fit its layout" in found[0]


def test_marker_sets_models_outputs_and_choices(tmp_path, flight):
    path = tmp_path / "flight.c3d"
    writers.write("c3d", flight, path, wand=True)
    with pytest.raises(LogFormatError, match=r"several marker sets \(drone:, wand:\); pass rigid_body=PREFIX"):
        c3dlog.read(path)
    log = c3dlog.read(path, rigid_body="drone:")
    assert log.pose.source == "drone:" and log.pose.type_name == "c3d marker set (4 markers)"
    one = c3dlog.read(path, rigid_body="drone:m1")  # one marker: its position, no attitude
    assert np.isnan(one.pose.quaternion).all() and np.isfinite(one.pose.position).any()
    with pytest.raises(LogFormatError, match="no marker is named 'drone:Angles' or starts with it"):
        c3dlog.read(path, rigid_body="drone:Angles")  # a model output (POINT:ANGLES), not a marker
    rows = {c.name: c for c in c3dlog.list_channels(path, rigid_body="drone:")}
    assert rows["drone:"].role == "pose" and rows["drone:"].carries == ("position", "orientation")
    assert rows["wand:"].role == "" and rows["1 model outputs"].type_name.startswith("c3d angles")
    assert rows["2 analog channels"].type_name == "c3d analog (ignored)"
    assert rows[c3dlog.reference_path(path).name].role == "reference"


def test_no_up_axis_in_the_data_is_unknown_not_guessed(tmp_path, flight):
    airborne = dataclasses.replace(flight, position=flight.position - [0.0, 0.0, 5.0])  # starts and ends in the air
    hover = dataclasses.replace(airborne, position=np.where(np.isfinite(airborne.position),
                                                            np.array([0.0, 0.0, -2.0]) + 0 * airborne.position, np.nan))
    path = tmp_path / "hover.c3d"
    writers.write("c3d", hover, path)
    log = c3dlog.read(path)
    assert log.frame is None
    notes = c3dlog.list_notes(path)
    assert any(n.startswith("frame: unknown: C3D states no frame") and "frame=" in n for n in notes)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """``sysid simulate --format c3d --scenario NAME --seed 2 [--duration S]`` run once per module:
    ``simulated(scenario, duration)`` is the path of its log (read-only, shared by the tests)."""
    made = {}

    def get(scenario: str, duration: float | None = None):
        if (scenario, duration) not in made:
            path = tmp_path_factory.mktemp(f"simulated-{scenario}") / "flight.c3d"
            extra = [] if duration is None else ["--duration", str(duration)]
            assert main(["simulate", "--out", str(path), "--format", "c3d", "--scenario", scenario, "--seed", "2",
                         *extra]) == 0
            made[scenario, duration] = path
        return made[scenario, duration]

    return get


HOVER_S = 10.0
"""The hover flown by the command-line tests: its first 10 s (of 30) hold the level it hovers at, as the rest."""


def test_ingest_asks_for_the_frame_the_data_do_not_show(simulated, tmp_path, capsys):
    path = simulated("hover", HOVER_S)
    capsys.readouterr()
    line = one_line_exit_2(["ingest", path, "--out", tmp_path / "ds"], capsys, tmp_path / "ds")
    assert "the c3d log states no frame" in line and "--frame" in line
    assert main(["ingest", str(path), "--frame", "enu", "--out", str(tmp_path / "ds")]) == 0


def test_units_and_damage_are_refused_or_said(tmp_path, flight):
    path = tmp_path / "flight.c3d"
    writers.write("c3d", flight, path, units="cm")
    assert c3dlog.read(path).pose.position[np.isfinite(c3dlog.read(path).pose.position)].max() < 10  # metres
    data = path.read_bytes()
    cut = tmp_path / "cut.c3d"
    cut.write_bytes(data[: len(data) // 2])
    c3dlog.reference_path(path).replace(c3dlog.reference_path(cut))
    log = c3dlog.read(cut)
    assert any(w.startswith("truncated C3D: read") for w in log.warnings)
    stub = tmp_path / "stub.c3d"
    stub.write_bytes(data[:100])
    with pytest.raises(LogFormatError, match="the 512-byte header is cut at byte 100"):
        c3dlog.read(stub)


# ------------------------------------------------------------------ ingest, CLI
def test_ingest_cli_gives_identification_ready_segments_as_from_mcap(tmp_path, step_flight, capsys):
    ds, ref = ingested_beside_mcap(tmp_path, "c3d", step_flight, "flight.c3d", capsys, dt_rtol=1e-4)  # float32 rate
    assert ds.metadata["frame"]["source"] == "enu" and ds.metadata["topics"]["pose"] == "drone:"
    n = min(ds.t.size, ref.t.size)
    # the paper frame (NED) from the C3D's inferred Z-up against the MCAP's ENU ground truth
    # (C3D frames are uniform, the MCAP's carry the mocap's jitter: the grids differ by up to 0.2 ms)
    np.testing.assert_allclose(ds.position[:n], ref.position[:n], rtol=0, atol=2e-3)
    assert np.median(np.abs(ds.position[:n] - ref.position[:n])) < 1e-4


@pytest.mark.parametrize("scenario, duration, frame", [
    ("cf-random", None, "frame: enu inferred from the data"),  # takes off, moves, lands: its whole flight
    ("hover", HOVER_S, "frame: unknown: C3D states no frame"),
])
def test_simulate_format_c3d_then_list(simulated, capsys, scenario, duration, frame):
    path = simulated(scenario, duration)
    capsys.readouterr()
    rows, out = listed(path, capsys)
    assert rows["drone:"]["PICKED"] == "pose" and rows["flight.reference.csv"]["PICKED"] == "reference"
    assert "units: mm (POINT:UNITS)" in out and frame in out


@pytest.mark.parametrize("content, problem", [
    (b"", "file is empty"),
    (b"\x02P" + bytes(200), "the 512-byte header is cut"),
    (b"\x02Q" + bytes(1000), "not a C3D file"),
])
def test_bad_files_fail_in_one_line_without_output(tmp_path, capsys, content, problem):
    path = tmp_path / "bad.c3d"
    path.write_bytes(content)
    line = one_line_exit_2(["ingest", path, "--format", "c3d", "--out", tmp_path / "ds"], capsys, tmp_path / "ds")
    assert str(path) in line and problem in line


# ------------------------------------------------------------------ the real files
