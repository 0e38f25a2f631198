"""Geofence files: walls (half-spaces) and vertical cylinders (obstacles).

A geofence is read from TOML (format of ``../shared/DESIGN.md``)::

    start = [0.0, 0.0, 0.0]   # optional initial position [m]; must be admissible
    [[wall]]                  # admissible side: c . p + d >= 0
    name = "net"
    c = [1.0, 1.0, 0.0]
    d = 1.0
    [[cylinder]]              # vertical, infinite; admissible outside
    name = "pipe"
    center = [-0.6, 0.6]
    radius = 0.045
    altitude = [-3.0, 0.0]    # optional altitude range flown, z range [m] (z down)
    [[family]]                # certified for run-time updates (erg.Governor.update_geofence)
    kind = "wall"             # every wall with a horizontal normal ("any": every normal)
    normals = "horizontal"
    [[family]]
    kind = "cylinder"         # every vertical cylinder
    [[cell]]                  # the arena as a union of convex cells (non-convex rooms)
    name = "hall"
    min = [-2.0, -1.0, -2.5]  # an axis-aligned box ...
    max = [2.0, 1.0, 0.0]
    [[cell]]
    name = "wing"
    walls = [{c = [1.0, 0.0, 0.0], d = -1.0}, ...]   # ... or any convex polytope

Positions are in the paper frame (x north, y east, z down: ``ned``), metres, unless the
file declares its own frame with a top-level ``frame = "enu"`` (or ``"nwu"``, ``"motive-yup"``,
``"ned"``; :mod:`sysid.data.frames`).  A declared frame is converted at parse time with the
rotation ``M`` of :func:`sysid.data.frames.rotation` (``p_ned = M p_src``): wall normals
``c -> M c`` (``d`` unchanged), ``start -> M start``, box cells' corners rotated (the boxes stay
axis-aligned: every named frame is an axis permutation with signs), cylinder centres given in
the source frame's horizontal coordinates (``enu``/``nwu``/``ned``: ``(x, y)``; ``motive-yup``:
``(x, z)``, its floor plane) and ``altitude`` as the range of the source's vertical coordinate
(``enu``/``nwu``: ``z`` up; ``motive-yup``: ``y`` up).  The converted geofence carries
:attr:`Geofence.declared`: the frame name, ``M`` and the constraints as written, so
certificates.json records both (:meth:`Geofence.to_dict`, key ``frame``).  Validation rejects
non-finite numbers, a zero normal ``c``, a non-positive radius, empty,
non-printable (NUL included) or duplicate names, names whose C identifiers
(:func:`c_identifier`) collide, unknown keys, walls whose common admissible
set has no interior (e.g. two opposite walls leaving zero width), an obstacle
whose horizontal disk is not entirely on the admissible side of every wall at
EVERY altitude of the range flown (``altitude``; without it the range of the
floor and ceiling walls, else :data:`DEFAULT_ALTITUDE`, named in the message),
an inadmissible ``start`` (a start on the boundary, e.g. on the floor, is
admissible: the set around it has an interior), and for cells: a cell
or an overlap without interior, a disconnected cell graph, cell walls no
``[[family]]`` certifies, and a ``start`` outside every cell.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysid.errors import GeofenceError
from sysid.inputs import check_input

_TOP_KEYS = {"wall", "cylinder", "start", "description", "altitude", "family", "cell", "frame"}
_JSON_KEYS = {"walls", "cylinders", "start", "description", "altitude", "families", "cells", "frame"}
_WALL_KEYS = {"name", "c", "d"}
_CYLINDER_KEYS = {"name", "center", "radius"}
_FAMILY_KEYS = {"kind", "normals"}
_CELL_KEYS = {"name", "min", "max", "walls"}
NORMALS = ("horizontal", "any")
MAX_NAME = 64
"""Longest constraint or cell name [characters]."""
DEFAULT_ALTITUDE = (-3.0, 0.0)
"""Altitude range [m] (z down: 3 m up to the ground) assumed when neither ``altitude`` nor a
floor and a ceiling bound it."""
INTERIOR_TOL = 1e-6
"""Smallest inscribed-ball radius [m] for a set to count as having an interior."""


@dataclass(frozen=True)
class Wall:
    """Half-space constraint ``c . p + d >= 0``.

    Attributes
    ----------
    name : str
    c : tuple of 3 float, normal (not necessarily unit) [-]
    d : float, offset [m, scaled by ||c||]
    """

    name: str
    c: tuple[float, float, float]
    d: float

    @property
    def norm(self) -> float:
        """Euclidean norm of ``c``."""
        return float(np.linalg.norm(self.c))

    @property
    def c_hat(self) -> np.ndarray:
        """Unit normal ``c / ||c||``, shape (3,)."""
        return np.asarray(self.c, dtype=float) / self.norm

    @property
    def d_hat(self) -> float:
        """Offset of the normalised wall ``d / ||c||`` [m]."""
        return self.d / self.norm

    def margin(self, p) -> float:
        """Signed distance of position ``p`` (3,) [m] to the wall, >= 0 admissible."""
        return float(self.c_hat @ np.asarray(p, dtype=float) + self.d_hat)

    def to_dict(self) -> dict:
        return {"name": self.name, "c": list(self.c), "d": self.d}


@dataclass(frozen=True)
class Cylinder:
    """Vertical infinite cylinder; admissible outside ``||p_xy - center|| >= radius``.

    Attributes
    ----------
    name : str
    center : tuple of 2 float, (x, y) of the axis [m]
    radius : float [m], > 0
    """

    name: str
    center: tuple[float, float]
    radius: float

    def margin(self, p) -> float:
        """Horizontal distance of ``p`` (3,) [m] to the cylinder surface, >= 0 admissible."""
        p = np.asarray(p, dtype=float)
        return float(np.hypot(p[0] - self.center[0], p[1] - self.center[1]) - self.radius)

    def to_dict(self) -> dict:
        return {"name": self.name, "center": list(self.center), "radius": self.radius}


@dataclass(frozen=True)
class Family:
    """A family of constraints certified for run-time updates.

    Attributes
    ----------
    kind : {"wall", "cylinder"}
    normals : {"horizontal", "any"} or None, for walls: which unit normals the family covers
    """

    kind: str
    normals: str | None = None

    @property
    def key(self) -> str:
        """``"wall/horizontal"``, ``"wall/any"`` or ``"cylinder"``."""
        return self.kind if self.kind == "cylinder" else f"wall/{self.normals}"

    def covers_wall(self, c) -> bool:
        """Whether a wall of normal ``c`` (3,) belongs to this family."""
        if self.kind != "wall":
            return False
        c = np.asarray(c, dtype=float)
        return self.normals == "any" or abs(c[2]) <= 1e-12 * float(np.linalg.norm(c))

    def to_dict(self) -> dict:
        return {"kind": self.kind} if self.kind == "cylinder" else {"kind": self.kind, "normals": self.normals}


@dataclass(frozen=True)
class Cell:
    """A convex cell of the arena: the intersection of its walls.

    Attributes
    ----------
    name : str
    walls : tuple of Wall, admissible ``c . p + d >= 0`` each
    """

    name: str
    walls: tuple[Wall, ...]

    def margin(self, p) -> float:
        """Smallest signed distance [m] of ``p`` (3,) to the cell's walls (>= 0 inside)."""
        return min(w.margin(p) for w in self.walls)

    def to_dict(self) -> dict:
        return {"name": self.name, "walls": [w.to_dict() for w in self.walls]}


@dataclass(frozen=True)
class Overlap:
    """Two cells whose intersection has an interior, with a point deep inside it.

    Attributes
    ----------
    cells : tuple of 2 int, indices into :attr:`Geofence.cells`
    portal : tuple of 3 float, centre of the largest ball inside the overlap [m]
    clearance : float, radius of that ball [m]
    """

    cells: tuple[int, int]
    portal: tuple[float, float, float]
    clearance: float

    def to_dict(self) -> dict:
        return {"cells": list(self.cells), "portal": list(self.portal), "clearance": self.clearance}


@dataclass(frozen=True)
class Geofence:
    """A validated geofence.

    Attributes
    ----------
    walls : tuple of Wall
    cylinders : tuple of Cylinder
    start : tuple of 3 float or None, initial position [m]
    families : tuple of Family, certified for run-time updates
    cells : tuple of Cell, the arena as a union of convex cells (empty: no cells)
    altitude : tuple of 2 float or None, declared altitude range flown [z_min, z_max] [m]
    """

    walls: tuple[Wall, ...]
    cylinders: tuple[Cylinder, ...]
    start: tuple[float, float, float] | None = None
    families: tuple[Family, ...] = ()
    cells: tuple[Cell, ...] = ()
    altitude: tuple[float, float] | None = None
    declared: dict | None = None
    """None (written in the paper frame), or ``{"frame", "matrix", "geofence"}``: the frame the file
    declared, ``M`` (``p_ned = M p_src``) and the file's constraints as written (JSON layout)."""

    @property
    def frame(self) -> str:
        """The frame the geofence file was written in (``"ned"`` unless it declared another)."""
        return "ned" if self.declared is None else str(self.declared["frame"])

    @property
    def constraints(self) -> tuple:
        """Walls then cylinders, the order of certificates and bundles."""
        return self.walls + self.cylinders

    @property
    def overlaps(self) -> tuple[Overlap, ...]:
        """Pairs of cells whose intersection has an interior (the cell graph's edges)."""
        return cell_overlaps(self.cells)

    def altitude_range(self) -> tuple[tuple[float, float], str]:
        """The altitude range [m] the wall-cylinder check covers, and where it comes from."""
        return altitude_range(self)

    def to_dict(self) -> dict:
        """JSON-ready mapping (the ``constraints`` layout of the bundle, plus ``start``)."""
        doc = {
            "walls": [w.to_dict() for w in self.walls],
            "cylinders": [c.to_dict() for c in self.cylinders],
            "start": None if self.start is None else list(self.start),
        }
        if self.families:
            doc["families"] = [f.to_dict() for f in self.families]
        if self.cells:
            doc["cells"] = [c.to_dict() for c in self.cells]
        if self.altitude is not None:
            doc["altitude"] = list(self.altitude)
        if self.declared is not None:
            doc["frame"] = {"declared": self.declared["frame"], "target": "ned",
                            "matrix": [list(r) for r in self.declared["matrix"]],
                            "rule": "p_ned = M p_declared; c_ned = M c_declared",
                            "as_written": self.declared["geofence"]}
        return doc


def c_identifier(name: str, prefix: str = "ERG_") -> str:
    """A C identifier derived from a constraint name: ``prefix`` + upper-case ``[A-Z0-9_]``.

    Every other character becomes ``_`` (so ``"net-1"`` and ``"net 1"`` collide: the
    geofence check refuses such pairs).  Always a valid C99 identifier (the prefix
    starts with a letter).
    """
    body = "".join(ch if ("a" <= ch.lower() <= "z" or "0" <= ch <= "9") and ch.isascii() else "_"
                   for ch in name)
    return prefix + body.upper()


def load_geofence(path) -> Geofence:
    """Read and validate a geofence TOML file.

    Raises
    ------
    GeofenceError
        Naming the file and the problem.
    """
    path = check_input(Path(path), GeofenceError)  # a FIFO or a device is never opened
    try:
        text = path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise GeofenceError(path, f"cannot read geofence ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise GeofenceError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GeofenceError(path, f"not valid TOML: {exc}") from None
    return parse_geofence(doc, source=str(path), toml_layout=True)


def parse_geofence(doc: dict, source: str = "<geofence>", toml_layout: bool = False) -> Geofence:
    """Validate a geofence given as a mapping.

    Parameters
    ----------
    doc : dict
        Either the TOML layout (``wall``, ``cylinder``, ``family``, ``cell`` arrays of
        tables) when ``toml_layout`` is true, or the JSON layout of
        :meth:`Geofence.to_dict` (``walls``, ``cylinders``, ``families``, ``cells``).
    source : str
        Name of the file or artifact, used in error messages.
    """
    if not isinstance(doc, dict):
        raise GeofenceError(source, "geofence must be a table/mapping")
    if toml_layout:
        keys, wkey, ckey, fkey, cellkey = _TOP_KEYS, "wall", "cylinder", "family", "cell"
    else:
        keys, wkey, ckey, fkey, cellkey = _JSON_KEYS, "walls", "cylinders", "families", "cells"
    unknown = sorted(set(doc) - keys)
    if unknown:
        raise GeofenceError(source, f"unknown key(s) {unknown}; expected some of {sorted(keys)}")
    frame = doc.get("frame", "ned")
    if toml_layout and frame != "ned":
        return _converted(doc, frame, source)
    declared = None
    if not toml_layout and "frame" in doc:
        declared = _recorded_frame(doc["frame"], source)
    walls = tuple(_wall(t, i, source) for i, t in enumerate(_table_list(doc, wkey, source)))
    cylinders = tuple(_cylinder(t, i, source) for i, t in enumerate(_table_list(doc, ckey, source)))
    families = tuple(_family(t, i, source) for i, t in enumerate(_table_list(doc, fkey, source)))
    cells = tuple(_cell(t, i, source) for i, t in enumerate(_table_list(doc, cellkey, source)))
    start = doc.get("start")
    if start is not None:
        start = _vector(start, 3, "start", source)
    altitude = doc.get("altitude")
    if altitude is not None:
        altitude = _vector(altitude, 2, "altitude", source)
        if not altitude[0] < altitude[1]:
            raise GeofenceError(source, f"altitude must be [z_min, z_max] with z_min < z_max, got {list(altitude)}")
    fence = Geofence(walls=walls, cylinders=cylinders, start=start, families=families, cells=cells,
                     altitude=altitude, declared=declared)
    _check_consistent(fence, source)
    return fence


_HORIZONTAL = {"ned": (0, 1), "enu": (0, 1), "nwu": (0, 1), "motive-yup": (0, 2)}
"""Which source coordinates a cylinder centre gives (the source's floor plane)."""
_UP = {"enu": 2, "nwu": 2, "motive-yup": 1}
"""The source coordinate that points up (its altitude)."""


def _frame_matrix(frame, source) -> np.ndarray:
    from sysid.data.frames import FRAMES

    if not isinstance(frame, str) or frame not in FRAMES:
        raise GeofenceError(source, f"frame must be one of {sorted(FRAMES)}, got {frame!r}")
    return np.asarray(FRAMES[frame], dtype=float)


def _recorded_frame(entry, source) -> dict:
    """The ``frame`` record of a converted geofence (JSON layout, e.g. in certificates.json)."""
    if not isinstance(entry, dict) or not isinstance(entry.get("as_written"), dict):
        raise GeofenceError(source, "'frame' must be the record {declared, target, matrix, rule, as_written} "
                                    "of a converted geofence")
    M = _frame_matrix(entry.get("declared"), source)
    if entry.get("target") != "ned" or not np.array_equal(np.asarray(entry.get("matrix"), dtype=float), M):
        raise GeofenceError(source, f"frame record: target must be 'ned' and matrix the rotation of "
                                    f"{entry.get('declared')!r}")
    return {"frame": entry["declared"], "matrix": tuple(tuple(float(v) for v in r) for r in M),
            "geofence": entry["as_written"]}


def _converted(doc: dict, frame, source) -> Geofence:
    """A TOML geofence written in ``frame``: validated as written, then rotated into the paper frame."""
    M = _frame_matrix(frame, source)
    # every check (interior, wall-cylinder over the altitude flown, start, cells) runs on the
    # converted geofence, in the paper frame
    hx, hy = _HORIZONTAL[frame]
    up = _UP[frame]

    def rot_wall(w: Wall) -> Wall:
        return Wall(w.name, tuple(float(v) for v in M @ np.asarray(w.c, dtype=float)), w.d)

    walls = tuple(rot_wall(_wall(t, i, source)) for i, t in enumerate(_table_list(doc, "wall", source)))
    cyls = []
    for i, t in enumerate(_table_list(doc, "cylinder", source)):
        cyl = _cylinder(t, i, source)
        q = np.zeros(3)
        q[hx], q[hy] = cyl.center
        p = M @ q
        cyls.append(Cylinder(cyl.name, (float(p[0]), float(p[1])), cyl.radius))
    cells = []
    for i, t in enumerate(_table_list(doc, "cell", source)):
        if isinstance(t, dict) and "min" in t and "max" in t and "walls" not in t:
            what = f"cell #{i}"
            name = _keys(t, _CELL_KEYS, what, source, optional={"walls"})
            lo = np.asarray(_vector(t["min"], 3, f"cell '{name}' min", source))
            hi = np.asarray(_vector(t["max"], 3, f"cell '{name}' max", source))
            if not np.all(lo < hi):
                raise GeofenceError(source, f"cell '{name}': min {list(lo)} must be below max {list(hi)} on every axis")
            a, b = M @ lo, M @ hi
            cells.append(box_cell(name, np.minimum(a, b), np.maximum(a, b)))
        else:
            cell = _cell(t, i, source)
            cells.append(Cell(cell.name, tuple(rot_wall(w) for w in cell.walls)))
    families = tuple(_family(t, i, source) for i, t in enumerate(_table_list(doc, "family", source)))
    start = doc.get("start")
    if start is not None:
        start = tuple(float(v) for v in M @ np.asarray(_vector(start, 3, "start", source)))
    altitude = doc.get("altitude")
    if altitude is not None:
        lo, hi = _vector(altitude, 2, "altitude", source)
        if not lo < hi:
            raise GeofenceError(source, f"altitude must be [min, max] with min < max, got {[lo, hi]}")
        # z_ned = sign * up: the source's up coordinate maps to -z (every named frame has z down = -up)
        sign = float(M[2, up])
        altitude = tuple(v + 0.0 for v in sorted((sign * lo, sign * hi)))  # + 0.0: no -0.0
    written = {k: v for k, v in doc.items() if k != "frame"}
    declared = {"frame": frame, "matrix": tuple(tuple(float(v) for v in r) for r in M),
                "geofence": _plain(written)}
    fence = Geofence(walls=walls, cylinders=tuple(cyls), start=start, families=families, cells=tuple(cells),
                     altitude=altitude, declared=declared)
    try:
        _check_consistent(fence, source)
    except GeofenceError as exc:
        raise GeofenceError(source, f"{exc.problem} (after converting frame "
                                    f"{frame!r} to the paper frame ned)") from None
    return fence


def _plain(value):
    """A TOML value as plain JSON types (tables, arrays, numbers, strings)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return float(value) if isinstance(value, float) else value
    return str(value)


def _table_list(doc, key, source) -> list:
    tables = doc.get(key, [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise GeofenceError(source, f"'{key}' must be an array of tables")
    return tables


def _check_name(name, what, source) -> str:
    if not isinstance(name, str) or not name.strip():
        raise GeofenceError(source, f"{what}: 'name' must be a non-empty string")
    if "\x00" in name:
        raise GeofenceError(source, f"{what}: 'name' {name!r} contains a NUL character")
    if not name.isprintable():
        raise GeofenceError(source, f"{what}: 'name' {name!r} contains a non-printable character")
    if len(name) > MAX_NAME:
        raise GeofenceError(source, f"{what}: 'name' is {len(name)} characters long, at most {MAX_NAME}")
    return name


def _keys(table, allowed, what, source, optional=frozenset()):
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise GeofenceError(source, f"{what}: unknown key(s) {unknown}; expected {sorted(allowed)}")
    missing = sorted(allowed - set(table) - set(optional))
    if missing:
        raise GeofenceError(source, f"{what}: missing key(s) {missing}")
    return _check_name(table["name"], what, source) if "name" in allowed else None


def _number(value, what, source) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GeofenceError(source, f"{what} must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise GeofenceError(source, f"{what} must be finite, got {value!r}")
    return value


def _vector(value, length, what, source) -> tuple:
    if not isinstance(value, list) or len(value) != length:
        raise GeofenceError(source, f"{what} must be a list of {length} numbers, got {value!r}")
    return tuple(_number(v, f"{what}[{i}]", source) for i, v in enumerate(value))


def _wall(table, index, source, name=None) -> Wall:
    if name is None:
        name = _keys(table, _WALL_KEYS, f"wall #{index}", source)
    else:  # a cell's wall: its name is optional (default "<cell>.<index>")
        given = _keys(table, _WALL_KEYS, f"wall #{index} of cell '{name.rsplit('.', 1)[0]}'", source,
                      optional={"name"}) if "name" in table else None
        if given is None:
            _keys(table, {"c", "d"}, f"wall #{index} of cell '{name.rsplit('.', 1)[0]}'", source)
        name = given or name
    what = f"wall '{name}'"
    c = _vector(table["c"], 3, f"{what} c", source)
    norm = math.sqrt(sum(v * v for v in c))
    if not norm > 1e-12 or not math.isfinite(norm):
        raise GeofenceError(source, f"{what}: normal c = {list(c)} cannot be normalised")
    return Wall(name=name, c=c, d=_number(table["d"], f"{what} d", source))


def _cylinder(table, index, source) -> Cylinder:
    name = _keys(table, _CYLINDER_KEYS, f"cylinder #{index}", source)
    what = f"cylinder '{name}'"
    center = _vector(table["center"], 2, f"{what} center", source)
    radius = _number(table["radius"], f"{what} radius", source)
    if not radius > 0:
        raise GeofenceError(source, f"{what}: radius must be > 0, got {radius}")
    return Cylinder(name=name, center=center, radius=radius)


def _family(table, index, source) -> Family:
    what = f"family #{index}"
    _keys(table, _FAMILY_KEYS, what, source, optional={"normals"})
    kind = table["kind"]
    if kind == "cylinder":
        if "normals" in table:
            raise GeofenceError(source, f"{what}: 'normals' applies to walls only (vertical cylinders)")
        return Family("cylinder")
    if kind != "wall":
        raise GeofenceError(source, f"{what}: kind must be \"wall\" or \"cylinder\", got {kind!r}")
    normals = table.get("normals", "horizontal")
    if normals not in NORMALS:
        raise GeofenceError(source, f"{what}: normals must be one of {list(NORMALS)}, got {normals!r}")
    return Family("wall", normals)


def box_cell(name: str, lo, hi) -> Cell:
    """The axis-aligned box ``lo <= p <= hi`` [m] as a cell of six walls ``<name>.xmin`` ... ``<name>.zmax``."""
    walls = []
    for k, axis in enumerate("xyz"):
        e = [0.0, 0.0, 0.0]
        e[k] = 1.0
        walls.append(Wall(f"{name}.{axis}min", tuple(e), -float(lo[k])))
        e[k] = -1.0
        walls.append(Wall(f"{name}.{axis}max", tuple(e), float(hi[k])))
    return Cell(name, tuple(walls))


def _cell(table, index, source) -> Cell:
    what = f"cell #{index}"
    name = _keys(table, _CELL_KEYS, what, source, optional={"min", "max", "walls"})
    what = f"cell '{name}'"
    box = "min" in table or "max" in table
    if box == ("walls" in table) or (box and not ("min" in table and "max" in table)):
        raise GeofenceError(source, f"{what}: give either 'min' and 'max' (a box) or 'walls' (a polytope)")
    if box:
        lo = _vector(table["min"], 3, f"{what} min", source)
        hi = _vector(table["max"], 3, f"{what} max", source)
        if not all(a < b for a, b in zip(lo, hi)):
            raise GeofenceError(source, f"{what}: min {list(lo)} must be below max {list(hi)} on every axis")
        return box_cell(name, lo, hi)
    tables = table["walls"]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise GeofenceError(source, f"{what}: 'walls' must be a non-empty array of tables {{c, d}}")
    return Cell(name, tuple(_wall(t, i, source, name=f"{name}.{i}") for i, t in enumerate(tables)))


def _check_consistent(fence: Geofence, source: str) -> None:
    names = [c.name for c in fence.constraints] + [c.name for c in fence.cells]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise GeofenceError(source, f"duplicate constraint name(s) {dup}")
    idents: dict[str, str] = {}
    for n in names:
        ident = c_identifier(n)
        if ident in idents:
            raise GeofenceError(source, f"names '{idents[ident]}' and '{n}' give the same C identifier {ident}")
        idents[ident] = n
    keys = [f.key for f in fence.families]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise GeofenceError(source, f"family declared twice: {dup}")
    if not fence.constraints and not fence.cells:
        raise GeofenceError(source, "no [[wall]], [[cylinder]] or [[cell]]: nothing to certify")
    if fence.walls:
        _check_interior([(w.c_hat, w.d_hat) for w in fence.walls], source, "the walls")
    (z_lo, z_hi), why = altitude_range(fence)
    for cyl in fence.cylinders:
        for wall in fence.walls:
            c_xy = np.asarray(wall.c[:2])
            h = float(np.linalg.norm(c_xy))
            if h <= 1e-12 * wall.norm:
                continue  # horizontal plane (floor/ceiling): does not cut a vertical cylinder
            # signed horizontal distance of the axis to the wall's trace at altitude z (linear in z)
            for z in (z_lo, z_hi):
                dist = (c_xy @ np.asarray(cyl.center) + wall.c[2] * z + wall.d) / h
                if dist < cyl.radius:
                    raise GeofenceError(
                        source,
                        f"cylinder '{cyl.name}' (center {list(cyl.center)}, radius {cyl.radius}) is not "
                        f"entirely on the admissible side of wall '{wall.name}' at z = {z:g} "
                        f"(axis distance {dist:.6g} m < radius; altitude range [{z_lo:g}, {z_hi:g}] m {why})",
                    )
    if fence.start is not None:
        for con in fence.constraints:
            m = con.margin(fence.start)
            if m < 0:
                raise GeofenceError(
                    source,
                    f"start {list(fence.start)} is not admissible: violates '{con.name}' by {-m:.6g} m",
                )
    if fence.cells:
        _check_cells(fence, source)


def altitude_range(fence: Geofence) -> tuple[tuple[float, float], str]:
    """Altitude range [m] flown (z down): declared, else bounded by floor and ceiling walls, else the default.

    Returns
    -------
    (z_min, z_max), and a phrase saying where the range comes from
    """
    if fence.altitude is not None:
        return (float(fence.altitude[0]), float(fence.altitude[1])), "(declared 'altitude')"
    lo, hi = -math.inf, math.inf
    for w in fence.walls + tuple(w for cell in fence.cells for w in cell.walls):
        if abs(w.c[0]) + abs(w.c[1]) <= 1e-12 * w.norm:  # c = (0, 0, c_z): c_z z + d >= 0
            bound = -w.d / w.c[2]
            if w.c[2] > 0:
                lo = max(lo, bound)
            else:
                hi = min(hi, bound)
    if math.isfinite(lo) and math.isfinite(hi) and lo < hi:
        return (lo, hi), "(from the floor and ceiling walls)"
    lo = lo if math.isfinite(lo) else DEFAULT_ALTITUDE[0]
    hi = hi if math.isfinite(hi) else DEFAULT_ALTITUDE[1]
    if not lo < hi:
        lo, hi = DEFAULT_ALTITUDE
    return (lo, hi), "(assumed: no 'altitude' declared; declare one to change it)"


def _chebyshev(halfspaces, bound: float = 1e4):
    """Centre (3,) and radius [m] of the largest ball in ``{p : c_hat . p + d_hat >= 0}`` (radius capped at 10 m)."""
    from scipy.optimize import linprog

    c_hat = np.array([h[0] for h in halfspaces], dtype=float)
    d_hat = np.array([h[1] for h in halfspaces], dtype=float)
    # maximise t with c_hat p + d_hat >= t (unit normals: t is the distance to every wall)
    res = linprog(
        c=[0, 0, 0, -1.0],
        A_ub=np.hstack([-c_hat, np.ones((len(c_hat), 1))]),
        b_ub=d_hat,
        bounds=[(-bound, bound)] * 3 + [(None, 10.0)],
        method="highs",
    )
    if res.status != 0:
        return None, -math.inf
    return res.x[:3], float(-res.fun)


def _check_interior(halfspaces, source, what) -> None:
    _, t = _chebyshev(halfspaces)
    if not t >= 0:
        raise GeofenceError(source, f"{what} have no common admissible point (empty geofence)")
    if not t > INTERIOR_TOL:
        raise GeofenceError(
            source, f"{what} leave an admissible set without interior (widest inscribed ball radius "
                    f"{max(t, 0.0):.3g} m <= {INTERIOR_TOL:g} m; e.g. two opposite walls leaving zero width)")


def cell_overlaps(cells) -> tuple[Overlap, ...]:
    """Every pair of cells whose intersection contains a ball of radius > ``INTERIOR_TOL``."""
    out = []
    for i in range(len(cells)):
        for j in range(i + 1, len(cells)):
            hs = [(w.c_hat, w.d_hat) for w in cells[i].walls + cells[j].walls]
            centre, t = _chebyshev(hs)
            if t > INTERIOR_TOL:
                out.append(Overlap((i, j), tuple(float(v) for v in centre), float(t)))
    return tuple(out)


def _check_cells(fence: Geofence, source: str) -> None:
    cells = fence.cells
    for cell in cells:
        _check_interior([(w.c_hat, w.d_hat) for w in cell.walls], source, f"the walls of cell '{cell.name}'")
        for w in cell.walls:
            if not any(f.covers_wall(w.c) for f in fence.families):
                need = "horizontal" if abs(w.c[2]) <= 1e-12 * w.norm else "any"
                raise GeofenceError(
                    source, f"cell wall '{w.name}' (c = {list(w.c)}) is in no certified family: the governor "
                            f"switches cells at run time; add [[family]] kind = \"wall\", normals = \"{need}\"")
    overlaps = cell_overlaps(cells)
    reach, frontier = {0}, [0]
    while frontier:
        k = frontier.pop()
        for o in overlaps:
            if k in o.cells:
                other = o.cells[1] if o.cells[0] == k else o.cells[0]
                if other not in reach:
                    reach.add(other)
                    frontier.append(other)
    lonely = [cells[k].name for k in range(len(cells)) if k not in reach]
    if lonely:
        raise GeofenceError(
            source, f"cell(s) {lonely} share no overlap with an interior with cell '{cells[0].name}' "
                    "(the cell graph must be connected)")
    if fence.start is not None and not any(c.margin(fence.start) >= 0 for c in cells):
        raise GeofenceError(source, f"start {list(fence.start)} is inside no cell")
