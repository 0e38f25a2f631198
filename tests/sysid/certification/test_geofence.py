"""Tests of sysid.certification.geofence: TOML parsing and validation."""

from __future__ import annotations

from pathlib import Path

import pytest

from sysid.errors import GeofenceError
from sysid.certification.geofence import Cylinder, Geofence, Wall, load_geofence, parse_geofence

ROOT = Path(__file__).resolve().parents[3]

WALL = '[[wall]]\nname = "net"\nc = [1.0, 1.0, 0.0]\nd = 1.0\n'
PIPE = '[[cylinder]]\nname = "pipe"\ncenter = [-0.6, 0.6]\nradius = 0.045\n'


def write(tmp_path, text, name="fence.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_paper_geofences_load():
    one = load_geofence(ROOT / "pipelines/geofences/paper-1.toml")
    two = load_geofence(ROOT / "pipelines/geofences/paper-2.toml")
    assert one.walls == (Wall("net", (1.0, 1.0, 0.0), 1.0),)
    assert one.cylinders == ()
    assert two.cylinders == (Cylinder("pipe", (-0.6, 0.6), 0.045),)
    assert two.start == (0.0, 0.0, 0.0)
    assert [c.name for c in two.constraints] == ["net", "pipe"]


def test_wall_normalisation_and_margin():
    wall = Wall("w", (3.0, 4.0, 0.0), 10.0)
    assert wall.norm == pytest.approx(5.0)
    assert wall.d_hat == pytest.approx(2.0)
    assert wall.margin((0.0, 0.0, 0.0)) == pytest.approx(2.0)
    assert wall.margin((-1.2, -1.6, 7.0)) == pytest.approx(0.0)


def test_dict_round_trip(tmp_path):
    fence = load_geofence(write(tmp_path, "start = [0.0, 0.0, -1.0]\n" + WALL + PIPE))
    again = parse_geofence(fence.to_dict(), source="mem")
    assert again == fence
    assert isinstance(again, Geofence)


@pytest.mark.parametrize(
    "text, needle",
    [
        (WALL.replace("1.0, 1.0, 0.0", "0.0, 0.0, 0.0"), "cannot be normalised"),
        (WALL.replace("d = 1.0", "d = nan"), "finite"),
        (WALL.replace("d = 1.0", "d = inf"), "finite"),
        (WALL.replace("d = 1.0", 'd = "one"'), "must be a number"),
        (WALL.replace("[1.0, 1.0, 0.0]", "[1.0, 1.0]"), "list of 3"),
        (WALL.replace("d = 1.0", "d = 1.0\nnormal = 2"), "unknown key"),
        (WALL.replace('name = "net"\n', ""), "missing key"),
        (WALL + WALL, "duplicate"),
        (PIPE.replace("0.045", "-0.1"), "radius must be > 0"),
        (WALL + PIPE.replace("[-0.6, 0.6]", "[-0.99, 0.0]"), "not entirely on the admissible side"),
        ("start = [-2.0, -2.0, 0.0]\n" + WALL, "not admissible"),
        ("start = [-0.6, 0.61, 0.0]\n" + WALL + PIPE, "violates 'pipe'"),
        (WALL + '[[wall]]\nname = "other"\nc = [-1.0, -1.0, 0.0]\nd = -3.0\n', "no common admissible"),
        ("", "nothing to certify"),
        ("[[walls]]\nname='x'\n", "unknown key"),
        ("[[wall]\n", "not valid TOML"),
    ],
)
def test_bad_geofences_are_refused(tmp_path, text, needle):
    path = write(tmp_path, text)
    with pytest.raises(GeofenceError) as info:
        load_geofence(path)
    assert needle in str(info.value)
    assert str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(GeofenceError, match="cannot read"):
        load_geofence(tmp_path / "absent.toml")


def test_floor_does_not_cut_a_cylinder(tmp_path):
    floor = '[[wall]]\nname = "floor"\nc = [0.0, 0.0, -1.0]\nd = 0.0\n'
    fence = load_geofence(write(tmp_path, floor + PIPE))
    assert len(fence.constraints) == 2
