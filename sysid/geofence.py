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

Positions are in the paper frame (z down), metres.  Validation rejects
non-finite numbers, a zero normal ``c``, a non-positive radius, duplicate or
empty names, unknown keys, walls with no common admissible point, an obstacle
whose horizontal disk is not entirely on the admissible side of every wall,
and an inadmissible ``start``.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import GeofenceError

_TOP_KEYS = {"wall", "cylinder", "start", "description"}
_WALL_KEYS = {"name", "c", "d"}
_CYLINDER_KEYS = {"name", "center", "radius"}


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
class Geofence:
    """A validated geofence.

    Attributes
    ----------
    walls : tuple of Wall
    cylinders : tuple of Cylinder
    start : tuple of 3 float or None, initial position [m]
    """

    walls: tuple[Wall, ...]
    cylinders: tuple[Cylinder, ...]
    start: tuple[float, float, float] | None = None

    @property
    def constraints(self) -> tuple:
        """Walls then cylinders, the order of certificates and bundles."""
        return self.walls + self.cylinders

    def to_dict(self) -> dict:
        """JSON-ready mapping (the ``constraints`` layout of the bundle, plus ``start``)."""
        return {
            "walls": [w.to_dict() for w in self.walls],
            "cylinders": [c.to_dict() for c in self.cylinders],
            "start": None if self.start is None else list(self.start),
        }


def load_geofence(path) -> Geofence:
    """Read and validate a geofence TOML file.

    Raises
    ------
    GeofenceError
        Naming the file and the problem.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise GeofenceError(path, f"cannot read geofence ({exc.strerror or exc})") from None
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
        Either the TOML layout (``wall``, ``cylinder`` arrays of tables) when
        ``toml_layout`` is true, or the JSON layout of :meth:`Geofence.to_dict`
        (``walls``, ``cylinders``).
    source : str
        Name of the file or artifact, used in error messages.
    """
    if not isinstance(doc, dict):
        raise GeofenceError(source, "geofence must be a table/mapping")
    if toml_layout:
        keys, wkey, ckey = _TOP_KEYS, "wall", "cylinder"
    else:
        keys, wkey, ckey = {"walls", "cylinders", "start", "description"}, "walls", "cylinders"
    unknown = sorted(set(doc) - keys)
    if unknown:
        raise GeofenceError(source, f"unknown key(s) {unknown}; expected some of {sorted(keys)}")
    walls = tuple(_wall(t, i, source) for i, t in enumerate(_table_list(doc, wkey, source)))
    cylinders = tuple(_cylinder(t, i, source) for i, t in enumerate(_table_list(doc, ckey, source)))
    start = doc.get("start")
    if start is not None:
        start = _vector(start, 3, "start", source)
    fence = Geofence(walls=walls, cylinders=cylinders, start=start)
    _check_consistent(fence, source)
    return fence


def _table_list(doc, key, source) -> list:
    tables = doc.get(key, [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise GeofenceError(source, f"'{key}' must be an array of tables")
    return tables


def _keys(table, allowed, what, source):
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise GeofenceError(source, f"{what}: unknown key(s) {unknown}; expected {sorted(allowed)}")
    missing = sorted(allowed - set(table))
    if missing:
        raise GeofenceError(source, f"{what}: missing key(s) {missing}")
    name = table["name"]
    if not isinstance(name, str) or not name.strip():
        raise GeofenceError(source, f"{what}: 'name' must be a non-empty string")
    return name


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


def _wall(table, index, source) -> Wall:
    name = _keys(table, _WALL_KEYS, f"wall #{index}", source)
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


def _check_consistent(fence: Geofence, source: str) -> None:
    names = [c.name for c in fence.constraints]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise GeofenceError(source, f"duplicate constraint name(s) {dup}")
    if not names:
        raise GeofenceError(source, "no [[wall]] or [[cylinder]]: nothing to certify")
    if fence.walls:
        _check_walls_feasible(fence.walls, source)
    for cyl in fence.cylinders:
        for wall in fence.walls:
            c_xy = np.asarray(wall.c[:2])
            h = float(np.linalg.norm(c_xy))
            if h <= 1e-12 * wall.norm:
                continue  # horizontal plane (floor/ceiling): does not cut a disk
            # signed horizontal distance of the axis to the wall trace at pz = 0
            dist = (c_xy @ np.asarray(cyl.center) + wall.d) / h
            if dist < cyl.radius:
                raise GeofenceError(
                    source,
                    f"cylinder '{cyl.name}' (center {list(cyl.center)}, radius {cyl.radius}) is not "
                    f"entirely on the admissible side of wall '{wall.name}' "
                    f"(axis distance {dist:.6g} m < radius)",
                )
    if fence.start is not None:
        for con in fence.constraints:
            m = con.margin(fence.start)
            if m < 0:
                raise GeofenceError(
                    source,
                    f"start {list(fence.start)} is not admissible: violates '{con.name}' by {-m:.6g} m",
                )


def _check_walls_feasible(walls, source) -> None:
    from scipy.optimize import linprog

    c_hat = np.array([w.c_hat for w in walls])
    d_hat = np.array([w.d_hat for w in walls])
    # maximise the slack t of  c_hat p + d_hat >= t  (t capped at 1 m, p unbounded)
    res = linprog(
        c=[0, 0, 0, -1.0],
        A_ub=np.hstack([-c_hat, np.ones((len(walls), 1))]),
        b_ub=d_hat,
        bounds=[(None, None)] * 3 + [(None, 1.0)],
        method="highs",
    )
    if res.status != 0 or -res.fun < 0:
        raise GeofenceError(source, "the walls have no common admissible point (empty geofence)")
