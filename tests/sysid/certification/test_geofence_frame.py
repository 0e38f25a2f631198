"""Geofence files that declare their frame (``frame = "enu"`` etc.): converted into the paper frame at
parse time, validated there, and recorded (declared frame, rotation, the file as written) in
certificates.json, which reads back to the same geofence."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from sysid.certification.geofence import load_geofence, parse_geofence
from sysid.data.frames import rotation
from sysid.errors import GeofenceError

ROOM = """
frame = "{frame}"
start = {start}
altitude = [0.0, 2.5]
[[wall]]
name = "a"
c = [-1.0, 0.0, 0.0]
d = 2.0
[[cylinder]]
name = "pillar"
center = [0.5, 0.7]
radius = 0.1
[[family]]
kind = "wall"
normals = "any"
[[cell]]
name = "box"
min = {lo}
max = {hi}
"""


def _fence(frame, start, lo, hi):
    return parse_geofence(tomllib.loads(ROOM.format(frame=frame, start=start, lo=lo, hi=hi)), "room.toml",
                          toml_layout=True)


def test_enu_room_is_rotated_into_ned():
    f = _fence("enu", [0.0, 0.0, 1.0], [-3.0, -3.0, 0.0], [3.0, 4.0, 2.5])
    M = rotation("enu")
    assert f.frame == "enu" and np.allclose(f.walls[0].c, M @ [-1.0, 0.0, 0.0]) and f.walls[0].d == 2.0
    assert f.cylinders[0].center == (0.7, 0.5)  # (east 0.5, north 0.7) -> (north, east)
    assert f.start == (0.0, 0.0, -1.0) and f.altitude == (-2.5, 0.0)
    box = f.cells[0]
    inside = [[3.9, 2.9, -2.4], [-2.9, -2.9, -0.1]]  # NED points inside the ENU box
    for p in inside:
        assert box.margin(p) > 0
    assert box.margin([0.0, 3.5, -1.0]) < 0  # 3.5 m east: outside (east only up to 3)


def test_motive_cylinder_centre_is_its_floor_plane():
    f = _fence("motive-yup", [0.0, 1.0, 0.0], [-3.0, 0.0, -3.0], [3.0, 2.5, 3.0])
    assert f.cylinders[0].center == (0.5, 0.7)  # motive (x, z) -> ned (x, y) = (x, z)
    assert f.start == (0.0, 0.0, -1.0) and f.altitude == (-2.5, 0.0)


def test_declared_frame_round_trips_through_the_json_layout():
    f = _fence("nwu", [0.0, 0.0, 1.0], [-3.0, -3.0, 0.0], [3.0, 3.0, 2.5])
    doc = f.to_dict()
    assert doc["frame"]["declared"] == "nwu" and doc["frame"]["as_written"]["wall"][0]["c"] == [-1.0, 0.0, 0.0]
    g = parse_geofence(doc, "certificates.json")
    assert g == f and g.frame == "nwu"
    plain = _fence("ned", [0.0, 0.0, -1.0], [-3.0, -3.0, -2.5], [3.0, 3.0, 0.0])
    assert plain.declared is None and "frame" not in plain.to_dict()


def test_bad_frames_are_one_clear_line(tmp_path):
    with pytest.raises(GeofenceError, match="frame must be one of"):
        _fence("ecef", [0.0, 0.0, 1.0], [-3.0, -3.0, 0.0], [3.0, 3.0, 2.5])
    # a start that is admissible only if the frame were ignored: checked after conversion
    with pytest.raises(GeofenceError, match="after converting frame 'enu'"):
        _fence("enu", [0.0, 0.0, -1.0], [-3.0, -3.0, 0.0], [3.0, 3.0, 2.5])
    path = tmp_path / "g.toml"
    path.write_text('frame = "enu"\n[[wall]]\nname = "w"\nc = [1.0, 0.0, 0.0]\nd = 1.0\n')
    assert load_geofence(path).walls[0].c == (0.0, 1.0, 0.0)
    with pytest.raises(GeofenceError, match="'frame' must be the record"):
        parse_geofence({"walls": [{"name": "w", "c": [1.0, 0.0, 0.0], "d": 1.0}], "frame": "enu"}, "x.json")
