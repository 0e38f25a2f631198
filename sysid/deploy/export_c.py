"""C99 export of a verified controller bundle: its header and the governor runtime.

:func:`export_dir` writes, into one directory, ``bundle.h`` (below), the runtime
sources ``erg.h`` and ``erg.c`` (shipped in ``erg/c/``, the C twin of
:class:`erg.Governor`) and the marker ``export-c.json``, so that
``cc -std=c99 -O2 DIR/*.c main.c -lm`` builds a program that calls
``erg_init(&gov, &ERG_BUNDLE)`` and ``erg_step``.

The header defines, with the prefix ``ERG_``: the bundle id and schema
version (string macros), dimensions (integer macros), the model, state map,
equilibrium map (with the model's offsets ``ERG_U0``, ``ERG_Y0``, against which
``erg_init`` checks the maps: ``ERG_E_MODEL``) and estimator matrices, walls, cylinders, one P per
certificate and the ERG parameters.  Arrays are ``static const double`` with
an ``unused`` attribute under GCC/Clang, so a file that includes the header
and uses only part of it still compiles with ``-Wall -Werror``.  Doubles are
written with Python's shortest round-trip repr, so the C values equal the
JSON values bit for bit.  Zero-length arrays are not valid C: the wall
(cylinder) arrays are omitted when there is no wall (cylinder); the count
macros say so.  It ends with ``static const erg_bundle ERG_BUNDLE``, the
initialiser ``erg_init`` takes (it includes ``erg.h``); it adds the observer basis
``ERG_U`` (see :func:`observer_basis`), which the Python runtime derives at load, and, for a
bundle with an input delay (schema 2), ``ERG_INPUT_DELAY`` (3) [s] (``ERG_HAS_INPUT_DELAY`` 1 or 0;
the struct's ``input_delay`` is NULL without; its ``dt`` is ``ERG_DT``, which sizes the delay ring).
The geometry block (``ERG_GEOMETRY`` for ``erg_init_full``) carries the certified families,
the cells and the moving-obstacle tube constant ``ERG_MOVING_K`` (:func:`moving_constant`,
computed here so the flight side needs no solver).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import erg
from sysid.atomic import atomic_dir, atomic_file
from sysid.options import Options, boolean, option

GUARD = "ERG_BUNDLE_H"
RUNTIME_DIR = Path(erg.__file__).resolve().parent / "c"
RUNTIME_FILES = ("erg.h", "erg.c")
MARKER = "export-c.json"
"""The file that marks a directory as written by ``sysid export-c``."""
HEADER = "bundle.h"


def _double(x) -> str:
    text = repr(float(x))
    return text if any(ch in text for ch in ".e") else text + ".0"


def _init(a) -> str:
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        return _double(a)
    return "{" + ", ".join(_init(v) for v in a) + "}"


def _string(s: str) -> str:
    out = []
    for ch in s.encode("utf-8"):
        c = chr(ch)
        if c in '"\\?':
            out.append("\\" + c)
        elif 32 <= ch < 127:
            out.append(c)
        else:
            out.append(f"\\{ch:03o}")
    return '"' + "".join(out) + '"'


def _array(name: str, a) -> str:
    a = np.asarray(a, dtype=float)
    dims = "".join(f"[{d}]" for d in a.shape)
    return f"static const double {name}{dims} ERG_UNUSED = {_init(a)};"


def _names(name: str, names) -> str:
    return f"static const char *const {name}[{len(names)}] ERG_UNUSED = {{{', '.join(_string(n) for n in names)}}};"


def observer_basis(bundle) -> tuple[np.ndarray, bool]:
    """The model coordinates ``[p; p_dot]`` does not fix, as :class:`erg.Governor` finds them.

    The same rule as ``Governor._setup_observer``: none for the identity state map
    or a state map of full rank ``n``; otherwise ``U`` = the left singular vectors of
    ``S`` beyond its rank (singular values above ``1e-9`` of the largest), and the
    coordinates ``U^T x_model`` are predicted by the model when ``A_uu = U^T A U``
    is Hurwitz with a well-conditioned eigenvector matrix (``cond < 1e8``), else
    taken at the equilibrium.

    Parameters
    ----------
    bundle : erg.bundle.Bundle

    Returns
    -------
    U : ndarray (n, k), orthonormal, ``k = 0`` when nothing is unmeasured
    predict : bool, whether the runtime predicts ``U^T x_model`` (the observer)
    """
    S = np.asarray(bundle.S, dtype=float)
    n = S.shape[0]
    offset = np.asarray(bundle.offset, dtype=float)
    if S.shape == (6, 6) and np.array_equal(S, np.eye(6)) and not offset.any():
        return np.zeros((n, 0)), False
    Us, sv, _ = np.linalg.svd(S, full_matrices=True)
    rank = int((sv > 1e-9 * max(sv.max(), 1e-300)).sum())
    if rank >= n:
        return np.zeros((n, 0)), False
    U = Us[:, rank:]
    lam, W = np.linalg.eig(U.T @ np.asarray(bundle.A, dtype=float) @ U)
    return U, bool(np.all(lam.real < 0) and np.linalg.cond(W) < 1e8)


def _offset(bundle, name: str) -> np.ndarray:
    """The bundle's ``u0`` or ``y0`` (3,); zero for a bundle without (as :func:`erg.load_bundle` reads it)."""
    value = getattr(bundle, name, None)
    return np.zeros(3) if value is None else np.asarray(value, dtype=float).reshape(3)


def input_delay(bundle) -> np.ndarray | None:
    """The bundle's input delay (3,) [s] (``Bundle.input_delay``), None when it has none."""
    value = getattr(bundle, "input_delay", None)
    return None if value is None else np.asarray(value, dtype=float).reshape(3)


def _bundle_struct(bundle, k: int, predict: bool) -> list[str]:
    """``static const erg_bundle ERG_BUNDLE = {...}`` over the arrays of the header."""
    dims = {"ERG_A": 2, "ERG_B": 2, "ERG_C": 2, "ERG_S": 2, "ERG_OFFSET": 1, "ERG_E": 2, "ERG_E0": 1,
            "ERG_WALL_C": 2, "ERG_WALL_D": 1, "ERG_CYLINDER_CENTER": 2, "ERG_CYLINDER_RADIUS": 1,
            "ERG_P": 3, "ERG_U": 2, "ERG_U0": 1, "ERG_Y0": 1, "ERG_INPUT_DELAY": 1}

    def first(name, present):
        return f"&{name}{'[0]' * dims[name]}" if present else "0"

    walls, cyls = bool(bundle.walls), bool(bundle.cylinders)
    fields = [
        ("abi", "ERG_ABI"), ("n_states", "ERG_N_STATES"), ("n_walls", "ERG_N_WALLS"),
        ("n_cylinders", "ERG_N_CYLINDERS"), ("A", first("ERG_A", True)), ("B", first("ERG_B", True)),
        ("C", first("ERG_C", True)), ("S", first("ERG_S", True)), ("offset", first("ERG_OFFSET", True)),
        ("E", first("ERG_E", True)), ("e0", first("ERG_E0", True)),
        ("wall_c", first("ERG_WALL_C", walls)), ("wall_d", first("ERG_WALL_D", walls)),
        ("cyl_center", first("ERG_CYLINDER_CENTER", cyls)), ("cyl_radius", first("ERG_CYLINDER_RADIUS", cyls)),
        ("P", first("ERG_P", bool(bundle.certificates))),
        ("kappa", "ERG_KAPPA"), ("eta", "ERG_ETA"), ("zeta", "ERG_ZETA"), ("delta", "ERG_DELTA"),
        ("n_unmeasured", "ERG_N_UNMEASURED"), ("U", first("ERG_U", k > 0)),
        ("observer", "1" if predict else "0"), ("bundle_id", "ERG_BUNDLE_ID"),
        ("u0", first("ERG_U0", True)), ("y0", first("ERG_Y0", True)),
        ("input_delay", first("ERG_INPUT_DELAY", input_delay(bundle) is not None)), ("dt", "ERG_DT"),
    ]
    return (["/* the bundle as erg_init takes it: erg_init(&gov, &ERG_BUNDLE) */",
             "static const erg_bundle ERG_BUNDLE ERG_UNUSED = {"]
            + [f"    {value}, /* {name} */" for name, value in fields] + ["};"])


def _frame_lines(bundle) -> list[str]:
    """The frame the bundle is in (``ERG_FRAME``, axes) and each source frame's rotation."""
    frame = getattr(bundle, "frame", None) or {}
    sources = list(frame.get("sources", []))
    lines = [
        "/* Frame: every position, constraint and model state is in the seed paper's NED frame,",
        " * x north, y east, z down (altitude negative).  Measurements in another frame are rotated",
        " * first: p_bundle = M p_source, p_dot_bundle = M p_dot_source (M below for each source frame",
        " * the data or the geofence were given in; erg.frames.to_bundle in Python). */",
        f"#define ERG_FRAME {_string(str(frame.get('name', 'ned')))}",
        '#define ERG_FRAME_AXES "x north, y east, z down"',
        f"#define ERG_FRAME_RECORDED {1 if frame.get('recorded', True) else 0}",
        f"#define ERG_N_SOURCE_FRAMES {len(sources)}",
    ]
    if sources:
        lines += [_names("ERG_SOURCE_FRAME_NAMES", [str(src["frame"]) for src in sources]),
                  _array("ERG_SOURCE_FRAME_M", [src["matrix"] for src in sources])]
    return lines


FAMILY_CODES = {("wall", "horizontal"): "ERG_FAMILY_WALL_HORIZONTAL", ("wall", "any"): "ERG_FAMILY_WALL_ANY",
                ("cylinder", None): "ERG_FAMILY_CYLINDER"}


def _ints(name: str, values) -> str:
    values = [str(v) for v in values]
    return f"static const int {name}[{len(values)}] ERG_UNUSED = {{{', '.join(values)}}};"


def moving_constant(bundle) -> tuple[float, float]:
    """The pacing rule's tube constant for the C runtime: ``(k, dt_max)``.

    ``k`` [s] is the tube radius per m/s of pace that :class:`erg.Governor` uses for a moving
    cylinder (``erg.updates.pacing_constants`` of the model with the bundle's first cylinder
    family's ``P`` as a candidate, as ``DynamicGeofence._moving_consts`` computes it at the first
    moving update; one linear solve), ``dt_max = erg.updates.MOVING_DT_MAX`` the step it covers.
    ``k = -1.0`` when no candidate decays or the bundle certifies no cylinder family (the C
    runtime then refuses moving cylinders, as the Python one does).
    """
    from erg.updates import MOVING_DT_MAX, pacing_constants

    fam = next((f for f in getattr(bundle, "families", ()) if f.kind == "cylinder"), None)
    if fam is None:
        return -1.0, float(MOVING_DT_MAX)
    k = float(pacing_constants(bundle.A, bundle.C, bundle.E, (fam.P,))["k"])
    return (k if np.isfinite(k) and k > 0.0 else -1.0), float(MOVING_DT_MAX)


def _geometry_lines(bundle) -> list[str]:
    """Families, cells and overlaps (``ERG_GEOMETRY`` for ``erg_init_full``), always emitted."""
    fams = list(getattr(bundle, "families", ()))
    cells = list(getattr(bundle, "cells", ()))
    ovs = list(getattr(bundle, "overlaps", ()))
    walls = [w for c in cells for w in c.walls]
    k_moving, dt_moving = moving_constant(bundle)
    lines = [
        "/* run-time updates (erg_update_geofence) and non-convex rooms (cells): load with",
        " *     erg_init_full(&gov, &ERG_BUNDLE, &ERG_GEOMETRY, &ERG_DEFAULT_OPTIONS);",
        " * a bundle with cells MUST be loaded this way (erg_init alone would ignore the cells) */",
        f"#define ERG_N_FAMILIES {len(fams)}",
        f"#define ERG_N_CELLS {len(cells)}",
        f"#define ERG_N_CELL_WALLS_MAX {max((len(c.walls) for c in cells), default=0)}",
        f"#define ERG_N_OVERLAPS {len(ovs)}",
        "/* moving cylinders (pacing rule, computed offline by erg.updates.pacing_constants): tube radius",
        " * per m/s of pace [s] for steps at most ERG_MOVING_DT_MAX [s] apart; -1: moving cylinders refused */",
        f"#define ERG_MOVING_K ({_double(k_moving)})",
        f"#define ERG_MOVING_DT_MAX ({_double(dt_moving)})",
    ]
    if fams:
        lines += [_names("ERG_FAMILY_NAMES", [f.kind if f.kind == "cylinder" else f"wall/{f.normals}" for f in fams]),
                  f"static const int ERG_FAMILY_KIND[{len(fams)}] ERG_UNUSED = "
                  f"{{{', '.join(FAMILY_CODES[(f.kind, f.normals)] for f in fams)}}};",
                  _array("ERG_FAMILY_P", [f.P for f in fams])]
    if cells:
        lines += [_names("ERG_CELL_NAMES", [c.name for c in cells]),
                  _ints("ERG_CELL_N_WALLS", [len(c.walls) for c in cells]),
                  _array("ERG_CELL_WALL_C", [w.c for w in walls]),
                  _array("ERG_CELL_WALL_D", [w.d for w in walls])]
    if ovs:
        lines += [_ints("ERG_OVERLAP_CELLS", [k for o in ovs for k in o.cells]),
                  _array("ERG_OVERLAP_PORTAL", [o.portal for o in ovs]),
                  _array("ERG_OVERLAP_CLEARANCE", [o.clearance for o in ovs])]
    fields = [("abi", "ERG_GEOMETRY_ABI"), ("n_families", "ERG_N_FAMILIES"),
              ("family_kind", "&ERG_FAMILY_KIND[0]" if fams else "0"),
              ("family_P", "&ERG_FAMILY_P[0][0][0]" if fams else "0"), ("n_cells", "ERG_N_CELLS"),
              ("cell_n_walls", "&ERG_CELL_N_WALLS[0]" if cells else "0"),
              ("cell_wall_c", "&ERG_CELL_WALL_C[0][0]" if cells else "0"),
              ("cell_wall_d", "&ERG_CELL_WALL_D[0]" if cells else "0"), ("n_overlaps", "ERG_N_OVERLAPS"),
              ("overlap_cells", "&ERG_OVERLAP_CELLS[0]" if ovs else "0"),
              ("overlap_portal", "&ERG_OVERLAP_PORTAL[0][0]" if ovs else "0"),
              ("overlap_clearance", "&ERG_OVERLAP_CLEARANCE[0]" if ovs else "0"),
              ("moving_k", "ERG_MOVING_K"), ("moving_dt_max", "ERG_MOVING_DT_MAX")]
    lines += [
        "#if ERG_N_CELLS > ERG_MAX_CELLS || ERG_N_CELL_WALLS_MAX > ERG_MAX_CELL_WALLS || "
        "ERG_N_OVERLAPS > ERG_MAX_OVERLAPS",
        "#error \"bundle has more cells than this build: -DERG_MAX_CELLS=... -DERG_MAX_CELL_WALLS=... (every file)\"",
        "#endif",
        "static const erg_geometry ERG_GEOMETRY ERG_UNUSED = {",
        *[f"    {value}, /* {name} */" for name, value in fields],
        "};",
    ]
    return lines


def header_text(bundle) -> str:
    """The header for a :class:`erg.bundle.Bundle` (as returned by ``erg.load_bundle``)."""
    n = bundle.n_states
    U, predict = observer_basis(bundle)
    k = U.shape[1]
    walls, cyls, certs = bundle.walls, bundle.cylinders, bundle.certificates
    est = bundle.estimator
    lines = [
        f"/* Controller bundle {bundle.bundle_id}",
        " * generated by `sysid export-c`; do not edit. Units: metres, seconds; frame NED: x north, y east, z down. */",
        f"#ifndef {GUARD}",
        f"#define {GUARD}",
        "",
        '#include "erg.h"',
        "",
        "#if defined(__GNUC__) || defined(__clang__)",
        "#define ERG_UNUSED __attribute__((unused))",
        "#else",
        "#define ERG_UNUSED",
        "#endif",
        "",
        f"#define ERG_BUNDLE_ID {_string(bundle.bundle_id)}",
        f"#define ERG_SCHEMA_VERSION {_string(bundle.schema_version)}",
        f"#define ERG_N_STATES {n}",
        "#define ERG_N_INPUTS 3",
        "#define ERG_N_OUTPUTS 3",
        f"#define ERG_N_WALLS {len(walls)}",
        f"#define ERG_N_CYLINDERS {len(cyls)}",
        f"#define ERG_N_CERTIFICATES {len(certs)}",
        f"#define ERG_N_UNMEASURED {k}",
        "",
        *_frame_lines(bundle),
        "",
        "/* ERG parameters and sample period */",
        f"#define ERG_KAPPA ({_double(bundle.kappa)})",
        f"#define ERG_ETA ({_double(bundle.eta)})",
        f"#define ERG_ZETA ({_double(bundle.zeta)})",
        f"#define ERG_DELTA ({_double(bundle.delta)})",
        f"#define ERG_DT ({_double(bundle.dt)})",
        f"#define ERG_KF_RATE_HZ ({_double(est['rate_hz'])})",
        "",
        "/* continuous model x' = A x + B v, p = C x + D v; discrete (ZOH at ERG_DT) */",
        _array("ERG_A", bundle.A),
        _array("ERG_B", bundle.B),
        _array("ERG_C", bundle.C),
        _array("ERG_D", bundle.D),
        _array("ERG_AD", bundle.Ad),
        _array("ERG_BD", bundle.Bd),
        "/* x_model = S (x_meas - offset), x_meas = [p; p_dot]; x_bar(v) = E v + e0 */",
        _array("ERG_S", bundle.S),
        _array("ERG_OFFSET", bundle.offset),
        _array("ERG_E", bundle.E),
        _array("ERG_E0", bundle.e0),
        "/* the model's offsets: e0 = C^+ y0 - E u0, offset = [0; -C A C^+ y0] (erg_init checks them) */",
        _array("ERG_U0", _offset(bundle, "u0")),
        _array("ERG_Y0", _offset(bundle, "y0")),
        "/* constant-velocity Kalman filter covariances */",
        _array("ERG_KF_R", est["R"]),
        _array("ERG_KF_Q", est["Q"]),
    ]
    lines += _constraint_lines(bundle, U) + _delay_lines(bundle)
    lines += [
        "",
        "#if ERG_N_STATES > ERG_MAX_STATES || ERG_N_WALLS + ERG_N_CYLINDERS > ERG_MAX_CONSTRAINTS",
        "#error \"bundle too large: build with -DERG_MAX_STATES=... -DERG_MAX_CONSTRAINTS=... (every file)\"",
        "#endif",
        *_bundle_struct(bundle, k, predict),
        "",
        *_geometry_lines(bundle),
        "",
        f"#endif /* {GUARD} */",
        "",
    ]
    return "\n".join(lines)


def _constraint_lines(bundle, U) -> list[str]:
    """The header's walls, cylinders, Lyapunov matrices and observer basis ``U`` (each only if any)."""
    walls, cyls, certs, k = bundle.walls, bundle.cylinders, bundle.certificates, U.shape[1]
    lines = []
    if walls:
        lines += [
            "/* walls: admissible c . p + d >= 0 */",
            _names("ERG_WALL_NAMES", [w.name for w in walls]),
            _array("ERG_WALL_C", [w.c for w in walls]),
            _array("ERG_WALL_D", [w.d for w in walls]),
        ]
    if cyls:
        lines += [
            "/* vertical cylinders: admissible ||p_xy - center|| >= radius */",
            _names("ERG_CYLINDER_NAMES", [c.name for c in cyls]),
            _array("ERG_CYLINDER_CENTER", [c.center for c in cyls]),
            _array("ERG_CYLINDER_RADIUS", [c.radius for c in cyls]),
        ]
    if certs:
        lines += [
            "/* Lyapunov matrices, walls first then cylinders (same order as above) */",
            _names("ERG_CERTIFICATE_NAMES", [c.name for c in certs]),
            _array("ERG_P", [c.P for c in certs]),
        ]
    if k:
        lines += [
            "/* observer basis: orthonormal complement of range(S) (model coordinates not measured) */",
            _array("ERG_U", U),
        ]
    return lines


def _delay_lines(bundle) -> list[str]:
    """The header's input delay of each reference (``ERG_HAS_INPUT_DELAY`` 0: none)."""
    delay = input_delay(bundle)
    lines = ["/* input delay of each reference into the plant [s] (erg.h, \"Input delay\"): erg_step predicts the",
             " * model state over it and returns each channel tau - delay_j late; 0: none (input_delay NULL) */",
             f"#define ERG_HAS_INPUT_DELAY {0 if delay is None else 1}"]
    if delay is not None:
        lines += [_array("ERG_INPUT_DELAY", delay)]
    return lines


def write_header(path, bundle) -> Path:
    """Write the header atomically; returns the path."""
    path = Path(path)
    with atomic_file(path) as fh:
        fh.write(header_text(bundle))
    return path


def export_dir(out, bundle, source: str = "") -> Path:
    """Write ``bundle.h``, the runtime ``erg.h``/``erg.c`` and the marker into directory ``out``.

    The directory is written whole and swapped in (:func:`sysid.atomic.atomic_dir`).

    Parameters
    ----------
    out : str or os.PathLike, the directory
    bundle : erg.bundle.Bundle, verified
    source : str, the bundle file (recorded in the marker)

    Returns
    -------
    Path of the directory
    """
    out = Path(out)
    with atomic_dir(out) as tmp:
        (tmp / HEADER).write_text(header_text(bundle))
        for name in RUNTIME_FILES:
            shutil.copyfile(RUNTIME_DIR / name, tmp / name)
        marker = {"stage": "export-c", "bundle_id": bundle.bundle_id, "bundle": str(source),
                  "files": [HEADER, *RUNTIME_FILES]}
        (tmp / MARKER).write_text(json.dumps(marker, indent=2) + "\n")
    return out


def is_marker(path) -> bool:
    """Whether ``path`` is the marker :func:`export_dir` writes (an earlier export-c output)."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("stage") == "export-c" and "bundle_id" in doc


@dataclass(frozen=True)
class ExportOptions(Options):
    """Options of ``sysid export-c`` (the flags, and the keywords of :func:`sysid.export_c`)."""

    stage = "export-c"
    accept_below_thresholds: bool = option(
        False, "export a bundle whose validation verdict is FAIL (red) and was not accepted when bundled",
        convert=boolean)


def run(bundle, out, options: ExportOptions | None = None) -> tuple[Path, list[str]]:
    """``sysid export-c``: verify ``bundle`` (bundle.json) and write the C directory ``out``.

    Returns
    -------
    out : Path; warnings : list of str (a red verdict exported on request)

    Raises
    ------
    InputError
        The bundle is refused by :func:`erg.load_bundle`, or its verdict is red and neither the bundle
        nor ``options.accept_below_thresholds`` accepted it; ``out`` is not export-c's to replace.
    """
    from erg.bundle import BundleError, load_bundle

    from sysid.errors import InputError, OutputError, opt
    from sysid.inputs import check_input
    from sysid.outputs import OutputKind, check_out

    options = (options or ExportOptions()).validated()
    check_input(bundle)  # erg.load_bundle would open a FIFO
    out = check_out(out, stage=OutputKind("export-c", "dir", is_marker, primary=MARKER), inputs=[str(bundle)])
    if out.name == "erg":  # a namespace package: `import erg` in a script beside it gets the C files
        raise OutputError(str(out), "a directory named erg hides the erg Python package from the scripts beside "
                                    "it (import erg finds the C files); name it e.g. erg-c")
    try:
        loaded = load_bundle(bundle)
    except BundleError as exc:
        raise InputError(str(bundle), str(exc).removeprefix(f"{bundle}: ")) from None
    verdict = ((loaded.raw.get("validation") or {}).get("verdict") or {})
    red = verdict.get("status") == "red"
    if red and not verdict.get("overridden") and not options.accept_below_thresholds:
        raise InputError(str(bundle), "its validation verdict is FAIL (red); re-identify, or set "
                                      f"{opt('accept_below_thresholds', True)} to export it anyway")
    export_dir(out, loaded, source=str(bundle))
    return out, ([f"{bundle}: its validation verdict is FAIL (red), exported anyway"] if red else [])
