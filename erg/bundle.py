"""Loading and verifying a controller bundle (numpy + standard library only).

See ``docs/bundle.md`` for the contract.  :func:`load_bundle` refuses (with a
:class:`BundleError` naming the file and the problem) a bundle

- that is not JSON, or has a duplicated key;
- whose ``schema_version`` is not semver or has an unknown MAJOR (a newer
  MINOR of a known major is accepted);
- holding a non-finite number anywhere (the key path is named);
- whose ``bundle_id`` is not the sha256 of its canonical content (the
  expected and the actual digest are named);
- with a missing key or a wrongly shaped array;
- holding, where a number or a numeric array belongs, a boolean, a string or
  anything but a JSON number, or (anywhere) an integer too large for a double
  (e.g. ``10**400``): every number is read through one checked path;
- whose certificates are not symmetric positive definite or fail, with the
  bundle's own model, ``max eig(A^T P + P A) <= tol`` and
  ``min eig(P - G^T G) >= -tol`` (tol capped at ``MAX_TOLERANCE`` x max(1, ||P||));
- whose discrete model, equilibrium map ``E``, ``e0`` or DC gain is not its
  continuous model's (``BLOCK_RTOL``; ``e0 = C^+ y0 - E u0`` with the model's
  offsets ``model.u0``, ``model.y0``, each zero when absent);
- whose state map ``S``, ``offset`` is not the one :func:`state_map_of` derives
  from the model (``MAP_RTOL``): ``C S = [I3 0]``, ``offset[:3] = 0``, and, unless
  the state basis is exactly ``"position-velocity"`` (``S = I6``, ``offset = 0``),
  ``C A S = [0 I3]`` (the velocity rows), ``S`` in the range of ``[C; C A]^T`` and
  ``offset[3:] = -C A C^+ y0``.  The writer (``sysid.deploy.bundle``) builds the
  maps with the same functions (:func:`state_map_of`, :func:`equilibrium_of`);
- with non-positive ERG or estimator parameters, or ``zeta <= delta``, or an
  estimator rate inconsistent with the model's sample period
  (``estimator.rate_hz * model.dt`` outside ``RATE_DT_RANGE``);
- (schema 1.1) whose family certificates (``families``, for run-time updates)
  fail the same checks with their family's cover matrix (``C_xy`` for walls with
  horizontal normals and for cylinders, ``C`` for walls of any normal), or whose
  cells (``cells``) have a wall no family certifies or an overlap portal outside
  the two cells it joins;
- (schema 1.2) without a ``frame`` section, or whose frame is not ``ned`` (x north, y east,
  z down) or names a source frame whose matrix is not that frame's rotation
  (:func:`erg.frames.check_bundle_frame`).  A bundle of schema 1.0/1.1 has no ``frame``: it is
  read as ``ned`` (every sysid version wrote its bundles in the ingest frame, which has always
  been ned), with ``Bundle.frame["recorded"] = False`` and no source list.
- (schema 1.3) whose ``robust`` section (robust certificates, ``sysid.certification.robust``) does not
  describe its constraints: one entry per wall and cylinder, in order, with the same name and kind,
  a tightening and clearance >= 0, and ``d = original_d - ||c|| (tightening + clearance)`` (a wall) or
  ``radius = original_radius + tightening + clearance`` (a cylinder) to ``ROBUST_RTOL``; or a ``robust``
  section in a bundle of schema < 1.3.  A robust bundle's ``constraints`` ARE the tightened ones and its
  certificates the common P (checked, as every certificate, on the bundle's nominal model), so every
  runtime that enforces the constraints honours the claim: a 1.2 runtime flies a 1.3 bundle correctly,
  it only does not read the claim.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass

import numpy as np

SCHEMA_MAJOR = 1
SCHEMA_MINOR = 3
DELAY_MAJOR = 2
"""The schema major of a bundle whose model has an input delay (``model.input_delay``): its runtime
must predict over the delay (:mod:`erg.delay`), so a runtime that reads only major 1 refuses it
rather than fly it as if undelayed.  A 2.x bundle has every 1.3 section."""
SCHEMA_MAJORS = (SCHEMA_MAJOR, DELAY_MAJOR)
FRAME_SINCE_MINOR = 2
"""The first schema minor whose bundles must state their frame."""
ROBUST_SINCE_MINOR = 3
"""The first schema minor that may carry a ``robust`` section (robust certificates)."""
ROBUST_RTOL = 1e-9
UNHASHED_KEYS = ("bundle_id", "created_at")
MAX_TOLERANCE = 1e-5


class BundleError(ValueError):
    """A bundle is malformed, tampered with, or of an unknown major version."""


@dataclass(frozen=True)
class Wall:
    """Half-space ``c . p + d >= 0`` (admissible side)."""

    name: str
    c: np.ndarray  # (3,)
    d: float


@dataclass(frozen=True)
class Cylinder:
    """Vertical infinite cylinder, admissible outside: ``||p_xy - center|| >= radius``."""

    name: str
    center: np.ndarray  # (2,)
    radius: float


@dataclass(frozen=True)
class Certificate:
    """Lyapunov matrix of one constraint, with its independent check values."""

    name: str
    kind: str  # "wall" | "cylinder"
    P: np.ndarray  # (n, n)
    checks: dict


@dataclass(frozen=True)
class Family:
    """A certified family of constraints for run-time updates, with its one Lyapunov matrix.

    ``kind`` "wall" with ``normals`` "horizontal" (every wall whose normal is horizontal)
    or "any"; ``kind`` "cylinder" (every vertical cylinder).
    """

    kind: str
    normals: str | None
    P: np.ndarray  # (n, n)
    checks: dict

    def covers_wall(self, c) -> bool:
        """Whether a wall of normal ``c`` (3,) belongs to this family."""
        if self.kind != "wall":
            return False
        c = np.asarray(c, dtype=float)
        return self.normals == "any" or abs(float(c[2])) <= 1e-12 * float(np.linalg.norm(c))


@dataclass(frozen=True)
class Cell:
    """A convex cell of the arena: the intersection of its walls (admissible ``c . p + d >= 0``)."""

    name: str
    walls: tuple[Wall, ...]


@dataclass(frozen=True)
class Overlap:
    """Two cells (indices) whose intersection has an interior; ``portal`` (3,) is deep inside it [m]."""

    cells: tuple[int, int]
    portal: np.ndarray
    clearance: float


@dataclass(frozen=True)
class Bundle:
    """An immutable, verified controller bundle.

    Attributes
    ----------
    schema_version : str
    bundle_id : str, sha256 of the canonical content
    A, B, C, D : ndarray, continuous model (n,n), (n,3), (3,n), (3,3)
    dt : float, model sample period [s]
    Ad, Bd : ndarray, discrete model at ``dt``
    S : ndarray (n, 6), state map: x_model = S @ (x_meas - offset)
    offset : ndarray (6,)
    E : ndarray (n, 3), e0 : ndarray (n,), equilibrium x_bar(v) = E @ v + e0
    walls, cylinders : tuple of Wall / Cylinder
    certificates : tuple of Certificate, walls first then cylinders
    kappa, eta, zeta, delta : float, ERG parameters
    estimator : dict, velocity Kalman filter settings
    raw : dict, the parsed document (read-only by convention)
    families : tuple of Family, certified for run-time updates (schema 1.1; empty before)
    cells : tuple of Cell, the arena as a union of convex cells (empty: none)
    start : ndarray (3,) or None, the geofence's initial position [m] (``constraints.start``), if given
    overlaps : tuple of Overlap, the cell graph's edges
    frame : dict, the ``frame`` section (schema 1.2; see :mod:`erg.frames`), with ``recorded``
        True; for an older bundle ``{"name": "ned", "axes": ..., "recorded": False}``
    input_delay : ndarray (3,) or None, delay of each reference into the plant [s] (schema 2,
        ``model.input_delay``); the runtime predicts over it (:mod:`erg.delay`).  None: no delay
    robust : dict or None, the ``robust`` section (schema 1.3): the model set, ``w``, the tightening per
        constraint and the claim in words; ``constraints`` are then the tightened ones
    u0, y0 : ndarray (3,), the model's input and output offsets (``model.u0``, ``model.y0``;
        zeros when the bundle has none); None (zero) for a bundle built in memory without them
    """

    schema_version: str
    bundle_id: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float
    Ad: np.ndarray
    Bd: np.ndarray
    S: np.ndarray
    offset: np.ndarray
    E: np.ndarray
    e0: np.ndarray
    walls: tuple[Wall, ...]
    cylinders: tuple[Cylinder, ...]
    certificates: tuple[Certificate, ...]
    kappa: float
    eta: float
    zeta: float
    delta: float
    estimator: dict
    raw: dict
    families: tuple = ()
    cells: tuple = ()
    overlaps: tuple = ()
    frame: dict | None = None
    u0: np.ndarray | None = None
    y0: np.ndarray | None = None
    start: np.ndarray | None = None
    robust: dict | None = None
    input_delay: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])


def canonical_json(content) -> str:
    """Canonical text of a JSON-ready value (sorted keys, no spaces, shortest float repr)."""
    return json.dumps(content, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def content_digest(doc: dict) -> str:
    """sha256 hex of the canonical content: ``doc`` without ``bundle_id`` and ``created_at``."""
    content = {k: v for k, v in doc.items() if k not in UNHASHED_KEYS}
    return hashlib.sha256(canonical_json(content).encode("utf-8")).hexdigest()


def load_bundle(path) -> Bundle:
    """Read, verify and return a controller bundle.

    Parameters
    ----------
    path : str or os.PathLike, bundle.json

    Returns
    -------
    Bundle, with read-only arrays

    Raises
    ------
    BundleError
        The file is unreadable, malformed, tampered with, of an unknown major
        version, or holds numbers that are not finite or not a valid certificate.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_BUNDLE_BYTES + 1)
        if len(data) > MAX_BUNDLE_BYTES:
            raise BundleError(f"{path}: larger than {MAX_BUNDLE_BYTES} bytes; not a bundle")
        text = data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise BundleError(f"{path}: cannot read bundle ({exc})") from None
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates)
    except RecursionError:
        raise BundleError(f"{path}: nested deeper than {MAX_BUNDLE_DEPTH} levels; not a bundle") from None
    except ValueError as exc:
        raise BundleError(f"{path}: not a valid bundle JSON document ({exc})") from None
    if _depth(doc) > MAX_BUNDLE_DEPTH:
        raise BundleError(f"{path}: nested deeper than {MAX_BUNDLE_DEPTH} levels; not a bundle")
    try:
        return _verify(doc)
    except _Refused as exc:
        raise BundleError(f"{path}: {exc}") from None


class _Refused(Exception):
    pass


MAX_BUNDLE_BYTES = 64 << 20
"""Largest bundle file read [bytes]."""

MAX_BUNDLE_DEPTH = 32
"""Deepest JSON nesting accepted (a bundle nests about 6 deep)."""


def _depth(doc) -> int:
    """Nesting depth of a parsed JSON value, without recursion; stops counting past the limit."""
    deepest, stack = 0, [(doc, 1)]
    while stack and deepest <= MAX_BUNDLE_DEPTH:
        node, d = stack.pop()
        if isinstance(node, (list, dict)):
            deepest = max(deepest, d)
            stack.extend((c, d + 1) for c in (node.values() if isinstance(node, dict) else node))
    return deepest


def _no_duplicates(pairs):
    out = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _check_version(doc) -> str:
    version = doc.get("schema_version") if isinstance(doc, dict) else None
    if not isinstance(version, str):
        raise _Refused("missing or non-string schema_version")
    parts = version.split(".")
    if len(parts) != 3 or not all(p.isdigit() for p in parts):
        raise _Refused(f"schema_version {version!r} is not MAJOR.MINOR.PATCH")
    if int(parts[0]) not in SCHEMA_MAJORS:
        raise _Refused(
            f"unknown schema major version {parts[0]} (schema_version {version!r}); "
            f"this runtime reads majors {', '.join(map(str, SCHEMA_MAJORS))}"
        )
    return version


def _since(version: str, minor: int) -> bool:
    """Whether ``version`` has the sections of schema ``1.minor`` (every 2.x has all of 1.3's)."""
    major, mnr = (int(p) for p in version.split(".")[:2])
    return major >= DELAY_MAJOR or mnr >= minor


def _input_delay(doc, version, dt) -> np.ndarray | None:
    """``model.input_delay.seconds`` (3,) of a major-2 bundle; None for major 1 (which must have none)."""
    entry = doc["model"].get("input_delay")
    if int(version.split(".")[0]) < DELAY_MAJOR:
        if entry is not None:
            raise _Refused(f"model.input_delay needs schema {DELAY_MAJOR}.0 or later (schema_version {version!r}): "
                           "a runtime of major 1 would fly it as if undelayed")
        return None
    if not isinstance(entry, dict):
        raise _Refused(f"a schema {DELAY_MAJOR} bundle must give model.input_delay (samples, seconds)")
    samples = _get(doc, "model.input_delay.samples")
    if (not isinstance(samples, list) or len(samples) != 3
            or not all(isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in samples)):
        raise _Refused(f"model.input_delay.samples must be 3 integers >= 0, got {samples!r:.60}")
    seconds = _array(_get(doc, "model.input_delay.seconds"), (3,), "model.input_delay.seconds")
    if not any(samples):
        raise _Refused("model.input_delay: every delay is 0 (write schema 1 without input_delay)")
    if np.max(np.abs(seconds - np.asarray(samples, dtype=float) * dt)) > 1e-9 * max(1.0, float(seconds.max())):
        raise _Refused(f"model.input_delay.seconds {seconds.tolist()} is not samples x model.dt ({dt!r})")
    return seconds


def _check_finite(value, where="") -> None:
    """Every number of the document is a finite double: NaN, +-inf and integers beyond the
    double range (JSON allows ``1e400`` as an integer ``10**400``) are refused, naming the key."""
    if isinstance(value, dict):
        for key, item in value.items():
            _check_finite(item, f"{where}.{key}" if where else str(key))
    elif isinstance(value, list):
        for i, item in enumerate(value):
            _check_finite(item, f"{where}[{i}]")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise _Refused(f"non-finite number {value!r} at key {where}")
    elif isinstance(value, int) and not isinstance(value, bool) and not -_INT_LIMIT <= value <= _INT_LIMIT:
        raise _Refused(f"non-finite number: the integer at key {where} ({len(str(abs(value)))} digits) "
                       "is beyond the range of a double")


def _get(doc, key):
    node = doc
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise _Refused(f"missing key {key}")
        node = node[part]
    return node


_INT_LIMIT = int(np.finfo(float).max)
"""Largest integer a double holds (about 1.8e308); a larger JSON integer is not a bundle number."""


def _real(value, key) -> float:
    """THE checked path of every number read from a bundle: a JSON number (int or float, not a
    boolean, not a string), finite and within the double range, as a float."""
    if type(value) is float:  # json gives exactly float, int, bool, str, None, list, dict
        if not math.isfinite(value):
            raise _Refused(f"non-finite number {value!r} at key {key}")
        return value
    if type(value) is int:
        if not -_INT_LIMIT <= value <= _INT_LIMIT:
            raise _Refused(f"non-finite number: the integer at key {key} is beyond the range of a double")
        return float(value)
    raise _Refused(f"{key} must be a number, got {type(value).__name__} {value!r:.40}")


def _leaves(value, key) -> list:
    """The numbers of a nested list, row-major, each through :func:`_real` (the first bad one named)."""
    if not isinstance(value, list):
        return [_real(value, key)]
    out = []
    for i, item in enumerate(value):
        out.extend(_leaves(item, f"{key}[{i}]"))
    return out


def _array(value, shape, key) -> np.ndarray:
    """A read-only float array of ``shape`` from nested lists of JSON numbers (:func:`_real`)."""
    def dims(v):
        return (len(v),) + (dims(v[0]) if v and isinstance(v[0], list) else ()) if isinstance(v, list) else ()

    found = dims(value)
    if found != shape:
        raise _Refused(f"{key} has shape {found}, expected {shape}")
    flat = _leaves(value, key)
    if len(flat) != math.prod(shape):  # ragged
        raise _Refused(f"{key} is not a numeric array of shape {shape} (ragged rows)")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise _Refused(f"{key} is not a numeric array of shape {shape} (ragged rows)") from None
    if arr.shape != shape:
        raise _Refused(f"{key} has shape {arr.shape}, expected {shape}")
    arr.setflags(write=False)
    return arr


def _number(value, key, positive=True) -> float:
    x = _real(value, key)
    if positive and not x > 0:
        raise _Refused(f"{key} must be > 0, got {value!r}")
    return x


def _verify(doc) -> Bundle:
    version = _check_version(doc)
    _check_finite(doc)
    recorded = doc.get("bundle_id")
    actual = content_digest(doc)
    if recorded != actual:
        raise _Refused(
            f"bundle_id mismatch: the bundle records {recorded!r} but its content hashes to {actual!r} "
            "(modified or corrupted)"
        )
    n = _get(doc, "model.n_states")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise _Refused(f"model.n_states must be a positive integer, got {n!r}")
    A = _array(_get(doc, "model.continuous.A"), (n, n), "model.continuous.A")
    B = _array(_get(doc, "model.continuous.B"), (n, 3), "model.continuous.B")
    C = _array(_get(doc, "model.continuous.C"), (3, n), "model.continuous.C")
    D = _array(_get(doc, "model.continuous.D"), (3, 3), "model.continuous.D")
    dt = _number(_get(doc, "model.dt"), "model.dt")
    Ad = _array(_get(doc, "model.discrete.A"), (n, n), "model.discrete.A")
    Bd = _array(_get(doc, "model.discrete.B"), (n, 3), "model.discrete.B")
    S = _array(_get(doc, "model.state_map.S"), (n, 6), "model.state_map.S")
    offset = _array(_get(doc, "model.state_map.offset"), (6,), "model.state_map.offset")
    E = _array(_get(doc, "model.equilibrium.E"), (n, 3), "model.equilibrium.E")
    e0 = _array(_get(doc, "model.equilibrium.e0"), (n,), "model.equilibrium.e0")
    dc = _array(_get(doc, "model.dc_gain"), (3, 3), "model.dc_gain")
    u0, y0 = (_array(doc["model"][k], (3,), f"model.{k}") if k in doc["model"] else _ZERO3 for k in ("u0", "y0"))
    basis = doc["model"].get("state_basis", "")
    if not isinstance(basis, str):
        raise _Refused(f"model.state_basis must be a string, got {basis!r:.40}")
    target = np.hstack([np.eye(3), np.zeros((3, 3))])
    err = float(np.max(np.abs(C @ S - target)))
    if not err <= 1e-9:
        raise _Refused(f"state map violates C @ S = [I3 0] (max error {err:.3g})")

    walls = tuple(_wall(w, i) for i, w in enumerate(_list(doc, "constraints.walls")))
    cylinders = tuple(_cylinder(c, i) for i, c in enumerate(_list(doc, "constraints.cylinders")))
    constraints = [(w.name, "wall", w) for w in walls] + [(c.name, "cylinder", c) for c in cylinders]
    entries = _list(doc, "certificates")
    if len(entries) != len(constraints):
        raise _Refused(f"{len(entries)} certificates for {len(constraints)} constraints")
    certificates = tuple(_certificate(e, i, con, A, C, n) for i, (e, con) in enumerate(zip(entries, constraints)))
    _check_blocks_agree(A, B, C, D, dt, Ad, Bd, E, e0, dc, u0, y0)
    _check_state_map(A, C, y0, basis, S, offset)

    erg = {k: _number(_get(doc, f"erg.{k}"), f"erg.{k}") for k in ("kappa", "eta", "zeta", "delta")}
    if not erg["zeta"] > erg["delta"]:
        raise _Refused(f"erg.zeta ({erg['zeta']}) must exceed erg.delta ({erg['delta']})")
    estimator = _get(doc, "estimator")
    if not isinstance(estimator, dict):
        raise _Refused("estimator must be an object")
    if estimator.get("kind") != "constant-velocity-kf":
        raise _Refused(f"unknown estimator.kind {estimator.get('kind')!r} (this runtime knows 'constant-velocity-kf')")
    rate = _number(_get(doc, "estimator.rate_hz"), "estimator.rate_hz")
    lo, hi = RATE_DT_RANGE
    if not lo <= rate * dt <= hi:
        raise _Refused(f"estimator.rate_hz = {rate:g} Hz is inconsistent with model.dt = {dt:g} s "
                       f"(rate_hz * dt = {rate * dt:.3g}, outside [{lo:g}, {hi:g}]: the estimator's period "
                       f"{1.0 / rate:.3g} s must lie between {dt / hi:.3g} s and {dt / lo:.3g} s)")
    for key in ("R", "Q"):
        M = _array(_get(doc, f"estimator.{key}"), (3, 3), f"estimator.{key}")
        if not np.allclose(M, M.T) or np.min(np.linalg.eigvalsh(M)) <= 0:
            raise _Refused(f"estimator.{key} must be symmetric positive definite")
    families = _families(doc, A, C, n)
    cells, overlaps = _cells(doc, families)
    frame = _frame(doc, version)
    robust = None
    if "robust" in doc:
        if not _since(version, ROBUST_SINCE_MINOR):
            raise _Refused(f"a robust section needs schema 1.{ROBUST_SINCE_MINOR} or later (schema_version {version!r})")
        why = robust_section_problem(doc["robust"], walls, cylinders)
        if why:
            raise _Refused(f"robust: {why}")
        robust = doc["robust"]
    start = None
    if doc["constraints"].get("start") is not None:  # the geofence's initial position, when it has one
        start = _array(doc["constraints"]["start"], (3,), "constraints.start")
    return Bundle(
        schema_version=version, bundle_id=recorded, A=A, B=B, C=C, D=D, dt=dt, Ad=Ad, Bd=Bd,
        S=S, offset=offset, E=E, e0=e0, walls=walls, cylinders=cylinders, certificates=certificates,
        kappa=erg["kappa"], eta=erg["eta"], zeta=erg["zeta"], delta=erg["delta"],
        estimator=estimator, raw=doc, families=families, cells=cells, overlaps=overlaps,
        frame=frame, u0=u0, y0=y0, start=start, robust=robust, input_delay=_input_delay(doc, version, dt),
    )


def _frame(doc, version) -> dict:
    from . import frames

    if "frame" not in doc:
        if _since(version, FRAME_SINCE_MINOR):
            raise _Refused(f"missing key frame (required since schema 1.{FRAME_SINCE_MINOR}: the axes the "
                           "constraints are in)")
        return {"name": frames.BUNDLE_FRAME, "axes": dict(frames.NED_AXES), "paper_frame": True,
                "sources": [], "recorded": False}
    section = doc["frame"]
    for i, src in enumerate(section.get("sources", []) if isinstance(section, dict) else []):
        if isinstance(src, dict) and "matrix" in src:
            _array(src["matrix"], (3, 3), f"frame.sources[{i}].matrix")
    why = frames.check_bundle_frame(section)
    if why:
        raise _Refused(why)
    return {**doc["frame"], "recorded": True}


def _check_P(P, entry, key, label, A, G) -> None:
    """Symmetry, Cholesky, recorded tolerance, ``max eig(A^T P + P A) <= tol``, ``min eig(P - G^T G) >= -tol``."""
    sym = float(np.max(np.abs(P - P.T)))
    scale = max(1.0, float(np.max(np.abs(P))))
    if not sym <= 1e-9 * scale:
        raise _Refused(f"{key}.P ({label}) is not symmetric (max |P - P^T| = {sym:.3g})")
    try:
        np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        raise _Refused(f"{key}.P ({label}) is not positive definite") from None
    tol = _number(_get(entry, "checks.tolerance"), f"{key}.checks.tolerance")
    if tol > MAX_TOLERANCE * scale:
        raise _Refused(f"{key}.checks.tolerance {tol:.3g} is larger than {MAX_TOLERANCE} x max(1, |P|)")
    lyap = A.T @ P + P @ A
    worst = float(np.max(np.linalg.eigvalsh(0.5 * (lyap + lyap.T))))
    if not worst <= tol:
        raise _Refused(f"{key}.P ({label}): max eig(A^T P + P A) = {worst:.3g} > tolerance {tol:.3g}")
    cover = float(np.min(np.linalg.eigvalsh(P - G.T @ G)))
    if not cover >= -tol:
        raise _Refused(f"{key}.P ({label}): min eig(P - G^T G) = {cover:.3g} < -tolerance {tol:.3g}")


def _families(doc, A, C, n) -> tuple:
    if "families" not in doc:
        return ()
    out, seen = [], set()
    for i, entry in enumerate(_list(doc, "families")):
        key = f"families[{i}]"
        if not isinstance(entry, dict):
            raise _Refused(f"{key} must be an object")
        kind, normals = entry.get("kind"), entry.get("normals")
        if kind == "cylinder" and normals is None:
            G = C[:2]
        elif kind == "wall" and normals in ("horizontal", "any"):
            G = C[:2] if normals == "horizontal" else C
        else:
            raise _Refused(f"{key}: unknown family kind {kind!r} / normals {normals!r} "
                           "(this runtime knows wall/horizontal, wall/any, cylinder)")
        if (kind, normals) in seen:
            raise _Refused(f"{key}: family {kind}/{normals} given twice")
        seen.add((kind, normals))
        P = _array(_get(entry, "P"), (n, n), f"{key}.P")
        checks = _get(entry, "checks")
        if not isinstance(checks, dict):
            raise _Refused(f"{key}.checks must be an object")
        _check_P(P, entry, key, f"family {kind}", A, G)
        out.append(Family(kind=kind, normals=normals, P=P, checks=dict(checks)))
    return tuple(out)


def _cells(doc, families) -> tuple:
    if "cells" not in doc:
        return (), ()
    sec = _get(doc, "cells")
    if not isinstance(sec, dict):
        raise _Refused("cells must be an object {cells, overlaps}")
    cells = []
    for i, entry in enumerate(_list(sec, "cells")):
        key = f"cells.cells[{i}]"
        name = _name(entry, key)
        walls = tuple(_wall(w, j, f"{key}.walls") for j, w in enumerate(_list(entry, "walls")))
        if not walls:
            raise _Refused(f"{key} ('{name}') has no wall")
        for w in walls:
            if not any(f.covers_wall(w.c) for f in families):
                raise _Refused(f"{key} ('{name}'): wall '{w.name}' is in no certified family")
        cells.append(Cell(name=name, walls=walls))
    overlaps = []
    for i, entry in enumerate(_list(sec, "overlaps")):
        key = f"cells.overlaps[{i}]"
        pair = _get(entry, "cells")
        if (not isinstance(pair, list) or len(pair) != 2 or not all(type(k) is int for k in pair)
                or not all(0 <= k < len(cells) for k in pair) or pair[0] == pair[1]):
            raise _Refused(f"{key}.cells must be two distinct cell indices, got {pair!r}")
        portal = _array(_get(entry, "portal"), (3,), f"{key}.portal")
        clearance = _number(_get(entry, "clearance"), f"{key}.clearance")
        for k in pair:
            for w in cells[k].walls:
                s = float(w.c @ portal + w.d) / float(np.linalg.norm(w.c))
                if not s >= clearance - 1e-6:
                    raise _Refused(f"{key}.portal is {s:.3g} m from wall '{w.name}' of cell "
                                   f"'{cells[k].name}', less than its clearance {clearance:.3g} m")
        overlaps.append(Overlap(cells=(pair[0], pair[1]), portal=portal, clearance=clearance))
    return tuple(cells), tuple(overlaps)


BLOCK_RTOL = 1e-7
"""Relative disagreement allowed between blocks that must agree (discrete vs
continuous, equilibrium map vs model): N4SID's d2c round trip is good to about
1e-12, a tampered or mismatched block is off by far more."""

MAP_RTOL = 1e-8
"""Relative disagreement allowed between the bundle's state map (``S``, ``offset``) and the one
:func:`state_map_of` recomputes from its model, in each check of :func:`_check_state_map`
(relative to ``max(1, max |reference|)``).  The writer computes it with the same function, so a
bundle read back on the machine that wrote it agrees to the last bit; on another machine the
pseudo-inverse differs by about ``1e-16 cond([C; C A])``.  A tampered map is off by 1e-2 or more
(the issue-31 cases: 0.99, 0.5, 1)."""

RATE_DT_RANGE = (0.1, 1000.0)
"""Accepted range of ``estimator.rate_hz * model.dt``: the estimator's period is at most ten model
sample periods and at least a thousandth of one.  sysid writes ``rate_hz = 1/dt`` (1) unless
``sysid bundle --rate`` says otherwise; a mocap faster than the identification grid (e.g. 1 kHz
frames on a 100 Hz grid, 10) is fine, a velocity estimate ten model periods old is not (the
velocity states drive the margins), and a rate such as ``1e-9`` Hz is a unit or typing error."""

POSITION_VELOCITY = "position-velocity"
"""The ``state_basis`` whose model state is the measurement itself: ``S = I6``, ``offset = 0``."""

_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)


def robust_section_problem(section, walls, cylinders) -> str:
    """What is wrong with a ``robust`` section for these (tightened) walls and cylinders; "" when nothing.

    THE check of the writer (``sysid.certification``) and the loader.  ``walls`` have ``name``, ``c``
    (3,), ``d``; ``cylinders`` ``name``, ``radius``.
    """
    if not isinstance(section, dict):
        return "must be an object"
    if not isinstance(section.get("claim"), str) or not section["claim"]:
        return "claim must be a non-empty string"
    entries = section.get("constraints")
    cons = [(w.name, "wall", w) for w in walls] + [(c.name, "cylinder", c) for c in cylinders]
    if not isinstance(entries, list) or len(entries) != len(cons):
        return f"constraints must list the {len(cons)} walls and cylinders"
    for i, (entry, (name, kind, con)) in enumerate(zip(entries, cons)):
        if not isinstance(entry, dict) or entry.get("name") != name or entry.get("kind") != kind:
            return f"constraints[{i}] must be {kind} {name!r}"
        try:
            t, cl = (_real(entry.get(k), f"robust.constraints[{i}].{k}") for k in ("tightening", "clearance"))
            if kind == "wall":
                orig, now = _real(entry.get("original_d"), f"robust.constraints[{i}].original_d"), float(con.d)
                move = -float(np.linalg.norm(np.asarray(con.c, dtype=float))) * (t + cl)
            else:
                orig, now = _real(entry.get("original_radius"), f"robust.constraints[{i}].original_radius"), \
                    float(con.radius)
                move = t + cl
        except _Refused as exc:
            return str(exc)
        if not (t >= 0 and cl >= 0):
            return f"constraints[{i}] ({name}): tightening and clearance must be >= 0"
        if abs(orig + move - now) > ROBUST_RTOL * max(1.0, abs(orig), abs(now)):
            return (f"constraints[{i}] ({name}): the constraint in force ({now!r}) is not the original "
                    f"({orig!r}) tightened by {t + cl!r} m")
    return ""


def state_map_of(A, C, y0=None, basis: str = "") -> tuple[np.ndarray, np.ndarray]:
    """THE state map of a model, ``x_model = S @ (x_meas - offset)``, ``x_meas = [p; p_dot]``.

    One definition for the bundle writer (``sysid.deploy.bundle.state_map``) and the loader
    (:func:`_check_state_map`), so they cannot drift.  A model whose ``basis`` is exactly
    ``"position-velocity"`` is used as is: ``S = I6``, ``offset = 0``.  Otherwise
    ``S = pinv([C; C A])`` (``p = C x``, ``p_dot = C A x + C B v``: the runtime maps the measured
    velocity less ``C B v``, :class:`erg.Governor`) and ``offset = [0; -C A C^+ y0]``: the model state is
    absolute (the equilibrium map adds ``C^+ y0``, :func:`equilibrium_of`), its velocity rows
    ``C A x`` are then shifted by ``C A C^+ y0``.

    Parameters
    ----------
    A : (n, n), C : (3, n), continuous model; y0 : (3,) or None (zero), output offset [m];
    basis : the model's ``state_basis``

    Returns
    -------
    S : ndarray (n, 6); offset : ndarray (6,)

    Raises
    ------
    ValueError
        ``"position-velocity"`` with ``n != 6``, or [C; C A] of rank < 6 (the velocities do not
        determine the state).
    """
    A, C = np.asarray(A, dtype=float), np.asarray(C, dtype=float)
    n = A.shape[0]
    if basis == POSITION_VELOCITY:
        if n != 6:
            raise ValueError(f"state_basis '{POSITION_VELOCITY}' needs 6 states, got {n}")
        return np.eye(6), np.zeros(6)
    O = np.vstack([C, C @ A])
    if np.linalg.matrix_rank(O) < 6:
        raise ValueError("positions and velocities do not determine the state ([C; CA] rank < 6)")
    S = np.linalg.pinv(O)
    y0 = np.zeros(3) if y0 is None else np.asarray(y0, dtype=float)
    offset = np.concatenate([np.zeros(3), -(C @ A @ np.linalg.pinv(C) @ y0)])
    return S, offset


def equilibrium_of(A, B, C, u0=None, y0=None) -> tuple[np.ndarray, np.ndarray]:
    """THE equilibrium map of a model: ``x_bar(v) = E v + e0`` with ``E = -A^-1 B``,
    ``e0 = C^+ y0 - E u0`` (absolute state; ``u0``, ``y0`` None: zero).  Used by the bundle writer and
    the loader (``sysid.identification.model.StateSpaceModel.equilibrium_map`` computes the same)."""
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    u0 = np.zeros(B.shape[1]) if u0 is None else np.asarray(u0, dtype=float)
    y0 = np.zeros(C.shape[0]) if y0 is None else np.asarray(y0, dtype=float)
    E = -np.linalg.solve(A, B)
    e0 = np.linalg.pinv(C) @ y0 - E @ u0
    return E, e0


def _check_state_map(A, C, y0, basis, S, offset) -> None:
    """Refuse a state map that is not :func:`state_map_of` of the model (``MAP_RTOL``).

    The checks that hold for every realisation of the model come first, each naming what is
    wrong: ``offset[:3] = 0``, then (unless ``basis`` is exactly position-velocity)
    ``C A S = [0 I3]`` (the velocity rows of the map), ``S`` in the range of ``[C; C A]^T`` (no
    component along states [p; p_dot] does not see) and ``offset[3:] = -C A C^+ y0``; last, ``S``
    and ``offset`` against the recomputed ones (which alone covers the position-velocity basis).
    ``C S = [I3 0]`` is checked before (at 1e-9)."""
    try:
        S_ref, off_ref = state_map_of(A, C, y0, basis)
    except ValueError as exc:
        raise _Refused(f"model.state_map: {exc}") from None
    err = _rel(offset[:3], np.zeros(3))
    if not err <= MAP_RTOL:
        raise _Refused(f"model.state_map.offset[:3] must be 0 (p = C x_model: the position rows are the model's "
                       f"own), got {offset[:3].tolist()} (relative error {err:.3g})")
    if basis != POSITION_VELOCITY:
        O = np.vstack([C, C @ A])
        err = _rel(C @ A @ S, C @ A @ S_ref)
        if not err <= MAP_RTOL:
            raise _Refused(f"model.state_map.S: C A S is not [0 I3] (relative error {err:.3g}): its velocity "
                           "rows do not give the model state of a measured velocity")
        Pn = np.eye(A.shape[0]) - np.linalg.pinv(O) @ O  # projector on the states [p; p_dot] does not see
        err = _rel(Pn @ S, np.zeros_like(S)) / max(1.0, float(np.max(np.abs(S_ref))))
        if not err <= MAP_RTOL:
            raise _Refused(f"model.state_map.S is not in the range of [C; C A]^T (relative error {err:.3g}): "
                           "it moves states that positions and velocities do not determine")
        err = _rel(offset[3:], off_ref[3:])
        if not err <= MAP_RTOL:
            raise _Refused(f"model.state_map.offset[3:] is not -C A C^+ y0 of the model (relative error "
                           f"{err:.3g}; y0 = {np.asarray(y0).tolist()})")
    for key, got, want in (("S", S, S_ref), ("offset", offset, off_ref)):
        err = _rel(got, want)
        if not err <= MAP_RTOL:
            what = "I6 and 0" if basis == POSITION_VELOCITY else "pinv([C; C A]) and [0; -C A C^+ y0]"
            raise _Refused(f"model.state_map.{key} is not the state map of the model (state_basis "
                           f"{basis!r}: {what}; relative error {err:.3g})")


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with a (6, 6) Pade approximant (numpy only).

    Accurate to about 1e-15 relative for the well-scaled matrices of a bundle;
    used to check, not to compute, the discrete model.
    """
    M = np.asarray(M, dtype=float)
    norm = float(np.max(np.sum(np.abs(M), axis=1))) if M.size else 0.0
    s = max(0, int(np.ceil(np.log2(norm / 0.5))) if norm > 0.5 else 0)
    X = M / (2.0**s)
    c = [1.0, 1 / 2, 5 / 44, 1 / 66, 1 / 792, 1 / 15840, 1 / 665280]  # Pade (6, 6) coefficients
    eye = np.eye(M.shape[0])
    N, Dm, P = eye.copy(), eye.copy(), eye.copy()
    for k in range(1, 7):
        P = P @ X
        N = N + c[k] * P
        Dm = Dm + ((-1) ** k) * c[k] * P
    R = np.linalg.solve(Dm, N)
    for _ in range(s):
        R = R @ R
    return R


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def _check_blocks_agree(A, B, C, D, dt, Ad, Bd, E, e0, dc, u0, y0) -> None:
    """Refuse a bundle whose discrete model, equilibrium map (``E``, ``e0`` with the offsets ``u0``,
    ``y0``; zero when the bundle has none) or DC gain is not its continuous model's."""
    n = A.shape[0]
    aug = np.zeros((n + 3, n + 3))
    aug[:n, :n], aug[:n, n:] = A * dt, B * dt
    F = expm(aug)
    for name, got, want in (("model.discrete.A", Ad, F[:n, :n]), ("model.discrete.B", Bd, F[:n, n:])):
        err = _rel(got, want)
        if not err <= BLOCK_RTOL:
            raise _Refused(f"{name} is not the zero-order-hold discretisation of model.continuous at "
                           f"dt = {dt:g} s (relative error {err:.3g})")
    err = _rel(A @ E, -B)
    if not err <= BLOCK_RTOL:
        raise _Refused(f"model.equilibrium.E is not the equilibrium map -A^-1 B of model.continuous "
                       f"(relative error {err:.3g})")
    err = _rel(dc, C @ E + D)
    if not err <= BLOCK_RTOL:
        raise _Refused(f"model.dc_gain is not C E + D of the model (relative error {err:.3g})")
    _, e0_ref = equilibrium_of(A, B, C, u0, y0)
    err = _rel(e0, e0_ref)
    if not err <= BLOCK_RTOL:
        raise _Refused(f"model.equilibrium.e0 is not C^+ y0 - E u0 of the model's offsets u0 = {u0.tolist()}, "
                       f"y0 = {y0.tolist()} (zero when absent; relative error {err:.3g})")


def _list(doc, key) -> list:
    value = _get(doc, key)
    if not isinstance(value, list):
        raise _Refused(f"{key} must be a list")
    return value


def _name(entry, key) -> str:
    if not isinstance(entry, dict):
        raise _Refused(f"{key} must be an object")
    name = entry.get("name")
    if not isinstance(name, str) or not name:
        raise _Refused(f"{key}.name must be a non-empty string")
    return name


def _wall(entry, i, where="constraints.walls") -> Wall:
    key = f"{where}[{i}]"
    name = _name(entry, key)
    c = _array(_get(entry, "c"), (3,), f"{key}.c")
    if not np.linalg.norm(c) > 0:
        raise _Refused(f"{key}.c is zero")
    return Wall(name=name, c=c, d=_number(_get(entry, "d"), f"{key}.d", positive=False))


def _cylinder(entry, i) -> Cylinder:
    key = f"constraints.cylinders[{i}]"
    name = _name(entry, key)
    center = _array(_get(entry, "center"), (2,), f"{key}.center")
    return Cylinder(name=name, center=center, radius=_number(_get(entry, "radius"), f"{key}.radius"))


def _certificate(entry, i, constraint, A, C, n) -> Certificate:
    key = f"certificates[{i}]"
    name = _name(entry, key)
    cname, kind, con = constraint
    if name != cname or entry.get("kind") != kind:
        raise _Refused(f"{key} is '{name}' ({entry.get('kind')}), expected '{cname}' ({kind})")
    P = _array(_get(entry, "P"), (n, n), f"{key}.P")
    checks = _get(entry, "checks")
    if not isinstance(checks, dict):
        raise _Refused(f"{key}.checks must be an object")
    if kind == "wall":
        G = (C.T @ (con.c / np.linalg.norm(con.c)))[None, :]
    else:
        G = C[:2]
    _check_P(P, entry, key, f"'{name}'", A, G)
    return Certificate(name=name, kind=kind, P=P, checks=dict(checks))
