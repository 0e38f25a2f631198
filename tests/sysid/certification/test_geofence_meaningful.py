"""Meaningful geofences (issue 17, item 3): every degenerate geofence is one line and exit 2.

One row per hostile geofence: its TOML text and a phrase the one-line error must
contain.  `sysid synthesize` reads the geofence before any solve, so each row costs
milliseconds.  Adding a case is one line.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from sysid.cli import main
from sysid.errors import GeofenceError
from sysid.certification.geofence import DEFAULT_ALTITUDE, c_identifier, load_geofence

ROOT = Path(__file__).resolve().parents[3]
MODEL = ROOT / "pipelines/models/paper-appendix.json"

WALL = '[[wall]]\nname = "{n}"\nc = {c}\nd = {d}\n'
CYL = '[[cylinder]]\nname = "{n}"\ncenter = {o}\nradius = {r}\n'
FAM = '[[family]]\nkind = "wall"\nnormals = "any"\n[[family]]\nkind = "cylinder"\n'
BOX = '[[cell]]\nname = "{n}"\nmin = {lo}\nmax = {hi}\n'
L_ROOM = (BOX.format(n="hall", lo="[-1.0, -1.0, -2.5]", hi="[3.0, 1.0, 0.0]")
          + BOX.format(n="wing", lo="[1.0, -1.0, -2.5]", hi="[3.0, 4.0, 0.0]"))
TILTED = WALL.format(n="slope", c="[1.0, 0.0, 0.5]", d=0.3) + CYL.format(n="pipe", o="[0.5, 0.0]", r=0.1)

CASES = [
    ("zero width", WALL.format(n="a", c="[1.0, 0.0, 0.0]", d=0.0) + WALL.format(n="b", c="[-1.0, 0.0, 0.0]", d=0.0),
     "without interior"),
    ("negative width", WALL.format(n="a", c="[1.0, 0.0, 0.0]", d=-1.0) + WALL.format(n="b", c="[-1.0, 0.0, 0.0]", d=0.0),
     "no common admissible point"),
    ("tilted wall cuts a pipe above z = 0", TILTED, "at z = -3"),
    ("NUL in a name", WALL.format(n="ne\\u0000t", c="[1.0, 1.0, 0.0]", d=1.0), "NUL"),
    ("bell in a name", WALL.format(n="ne\\u0007t", c="[1.0, 1.0, 0.0]", d=1.0), "non-printable"),
    ("blank name", WALL.format(n="  ", c="[1.0, 1.0, 0.0]", d=1.0), "non-empty"),
    ("name too long", WALL.format(n="w" * 65, c="[1.0, 1.0, 0.0]", d=1.0), "at most 64"),
    ("name shared by a wall and a cylinder", WALL.format(n="x", c="[1.0, 1.0, 0.0]", d=1.0)
     + CYL.format(n="x", o="[2.0, 2.0]", r=0.1), "duplicate"),
    ("names with one C identifier", WALL.format(n="net-1", c="[1.0, 1.0, 0.0]", d=1.0)
     + WALL.format(n="net 1", c="[1.0, 0.0, 0.0]", d=1.0), "same C identifier"),
    ("start on the wrong side", "start = [-2.0, -2.0, 0.0]\n" + WALL.format(n="n", c="[1.0, 1.0, 0.0]", d=1.0),
     "not admissible"),
    ("a pipe wider than the room", WALL.format(n="a", c="[1.0, 0.0, 0.0]", d=0.1)
     + WALL.format(n="b", c="[-1.0, 0.0, 0.0]", d=0.1) + WALL.format(n="c", c="[0.0, 1.0, 0.0]", d=0.1)
     + WALL.format(n="e", c="[0.0, -1.0, 0.0]", d=0.1) + WALL.format(n="f", c="[0.0, 0.0, 1.0]", d=3.0)
     + WALL.format(n="g", c="[0.0, 0.0, -1.0]", d=0.0) + CYL.format(n="o", o="[0.0, 0.0]", r=0.5),
     "(from the floor and ceiling walls)"),
    ("altitude reversed", "altitude = [0.0, -2.0]\n" + WALL.format(n="n", c="[1.0, 1.0, 0.0]", d=1.0), "z_min < z_max"),
    ("unknown family kind", '[[family]]\nkind = "sphere"\n', "kind must be"),
    ("unknown normals", '[[family]]\nkind = "wall"\nnormals = "vertical"\n', "normals must be one of"),
    ("normals on a cylinder family", '[[family]]\nkind = "cylinder"\nnormals = "any"\n' + L_ROOM, "walls only"),
    ("family twice", FAM + FAM + L_ROOM, "family declared twice"),
    ("cell upside down", FAM + BOX.format(n="c", lo="[1.0, 0.0, 0.0]", hi="[0.0, 1.0, 1.0]"), "below max"),
    ("cell with box and walls", FAM + '[[cell]]\nname = "c"\nmin = [0.0, 0.0, 0.0]\nmax = [1.0, 1.0, 1.0]\n'
     'walls = [{c = [1.0, 0.0, 0.0], d = 0.0}]\n', "either 'min' and 'max'"),
    ("cell of zero width", FAM + '[[cell]]\nname = "c"\nwalls = [{c = [1.0, 0.0, 0.0], d = 0.0}, '
     '{c = [-1.0, 0.0, 0.0], d = 0.0}]\n', "cell 'c' leave an admissible set without interior"),
    ("cells that only touch", FAM + BOX.format(n="a", lo="[0.0, 0.0, -2.0]", hi="[1.0, 1.0, 0.0]")
     + BOX.format(n="b", lo="[1.0, 0.0, -2.0]", hi="[2.0, 1.0, 0.0]"), "must be connected"),
    ("cell walls in no family", '[[family]]\nkind = "cylinder"\n' + L_ROOM, "in no certified family"),
    ("start outside every cell", "start = [0.0, 3.0, -1.0]\n" + FAM + L_ROOM, "inside no cell"),
    ("nothing at all", "", "nothing to certify"),
]


def run_synthesize(path, out):
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        code = main(["synthesize", str(MODEL), "--geofence", str(path), "--out", str(out)])
    return code, err.getvalue()


@pytest.mark.parametrize("name, text, needle", CASES, ids=[c[0] for c in CASES])
def test_bad_geofence_is_one_line_exit_2(tmp_path, name, text, needle):
    path = tmp_path / "fence.toml"
    path.write_text(text, encoding="utf-8")
    code, err = run_synthesize(path, tmp_path / "certs")
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0] and needle in lines[0], lines[0]
    assert not (tmp_path / "certs").exists()


def test_non_utf8_geofence_is_refused(tmp_path):
    path = tmp_path / "fence.toml"
    path.write_bytes(b'[[wall]]\nname = "n\xff"\nc = [1.0, 1.0, 0.0]\nd = 1.0\n')
    code, err = run_synthesize(path, tmp_path / "certs")
    assert code == 2 and "not UTF-8" in err and len(err.strip().splitlines()) == 1


def test_tilted_wall_check_names_the_altitude_range(tmp_path):
    path = tmp_path / "fence.toml"
    path.write_text(TILTED)
    with pytest.raises(GeofenceError, match=r"assumed") as info:
        load_geofence(path)
    assert f"[{DEFAULT_ALTITUDE[0]:g}, {DEFAULT_ALTITUDE[1]:g}]" in str(info.value)
    # flown only from 1 m up to the ground, the wall passes 0.3 m from the pipe's axis at z = -1: admissible
    path.write_text("altitude = [-1.0, 0.0]\n" + TILTED)
    fence = load_geofence(path)
    assert fence.altitude_range()[0] == (-1.0, 0.0)
    # a floor and a ceiling bound the altitude instead
    path.write_text(TILTED + WALL.format(n="floor", c="[0.0, 0.0, -1.0]", d=0.0)
                    + WALL.format(n="ceiling", c="[0.0, 0.0, 1.0]", d=0.5))
    assert load_geofence(path).altitude_range()[0] == (-0.5, 0.0)


def test_good_cells_and_families_parse_with_their_overlap(tmp_path):
    path = tmp_path / "fence.toml"
    path.write_text("start = [0.0, 0.0, -1.0]\n" + FAM + L_ROOM)
    fence = load_geofence(path)
    assert [c.name for c in fence.cells] == ["hall", "wing"]
    (o,) = fence.overlaps
    assert o.cells == (0, 1)
    assert o.clearance > 0.5
    for cell in fence.cells:  # the portal lies inside both cells, at its clearance from every wall
        assert cell.margin(o.portal) >= o.clearance - 1e-9


@pytest.mark.parametrize("name", ["net", "net-1", "1st wall", "ü", "a\"b", "x" * 64])
def test_c_identifiers_are_valid_c(name):
    ident = c_identifier(name)
    assert ident[0].isalpha() and all(ch.isascii() and (ch.isalnum() or ch == "_") for ch in ident)
