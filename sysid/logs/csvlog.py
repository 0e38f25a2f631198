"""Plain CSV flight logs: one row per mocap frame, the reference held beside it.

Layout (header row, then one row per frame)::

    t,px,py,pz,qx,qy,qz,qw,ref_x,ref_y,ref_z[,ref_vx,ref_vy,ref_vz][,ref_ax,ref_ay,ref_az]

``t`` is seconds since the first sample (written with nanosecond digits),
positions in metres, quaternion ``[x, y, z, w]``, all in the paper frame
(``ned``, z down).  Occluded frames have blank pose cells; the reference
columns hold the reference in force at each row (zero-order hold of what was
published, blank before the first publication).  Optional column groups:

* the quaternion: a position-only mocap has no ``qx..qw`` columns (or leaves
  them blank, or NaN); a frame is missing only when its position is;
* the reference velocity ``ref_vx, ref_vy, ref_vz`` [m/s] and acceleration
  ``ref_ax, ref_ay, ref_az`` [m/s^2] (trajectory setpoints with feed-forward),
  held like the reference position.

A group is either wholly present or absent.  A CSV therefore knows a
reference step only at the first row after it: steps read back up to one frame
late compared with a bag or MCAP log of the same flight.

Users' own CSVs are read with ``columns``, a mapping from the canonical names
above to the file's column names.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import numpy as np

from ..atomic import atomic_file
from ..errors import InputError, LogFormatError
from .rosmsg import median_rate
from .types import ChannelInfo, PoseStream, RawLog, ReferenceStream

FORMAT = "csv"
FRAME = "ned"
POSITION = ("px", "py", "pz")
QUATERNION = ("qx", "qy", "qz", "qw")
REFERENCE = ("ref_x", "ref_y", "ref_z")
REFERENCE_VELOCITY = ("ref_vx", "ref_vy", "ref_vz")
REFERENCE_ACCELERATION = ("ref_ax", "ref_ay", "ref_az")
CANONICAL = ("t",) + POSITION + QUATERNION + REFERENCE + REFERENCE_VELOCITY + REFERENCE_ACCELERATION
"""Every column name the reader knows (the ``--columns`` vocabulary)."""
REQUIRED = ("t",) + POSITION + REFERENCE
OPTIONAL_GROUPS: dict[str, tuple[str, ...]] = {
    "quaternion": QUATERNION,
    "velocity": REFERENCE_VELOCITY,
    "acceleration": REFERENCE_ACCELERATION,
}
"""Column groups a log may lack as a whole."""
TIME_SOURCES = ("header", "log")


def sha256_file(path: str | Path) -> str:
    """Hex sha256 digest of the bytes of ``path``."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def held_reference(t_ns: np.ndarray, ref_t_ns: np.ndarray, ref_position: np.ndarray) -> np.ndarray:
    """Reference in force at each time ``t_ns`` (zero-order hold).

    Parameters
    ----------
    t_ns : ndarray (n,), int64, query times [ns]
    ref_t_ns : ndarray (m,), int64, publication times [ns], non-decreasing
    ref_position : ndarray (m, k), published reference (position [m], or velocity [m/s], ...)

    Returns
    -------
    ndarray (n, k), NaN before the first publication.
    """
    values = np.asarray(ref_position, dtype=float)
    idx = np.searchsorted(np.asarray(ref_t_ns, dtype=np.int64), t_ns, side="right") - 1
    out = np.full((len(t_ns), values.shape[1] if values.ndim == 2 else 3), np.nan)
    ok = idx >= 0
    out[ok] = values[idx[ok]]
    return out


def change_points(t_ns: np.ndarray, position: np.ndarray, *others) -> tuple:
    """Keep the first sample and every sample whose value differs from the previous one.

    Under zero-order hold the result describes the same signal.  ``others`` are
    further (m, k) arrays held alongside (reference velocity, acceleration; None
    allowed): a change in any of them is a change point, and they are returned
    subsampled after ``t_ns, position``.
    """
    arrays = [position] + [o for o in others if o is not None]
    if len(t_ns) == 0:
        keep = np.ones(0, dtype=bool)
    else:
        keep = np.ones(len(t_ns), dtype=bool)
        keep[1:] = np.any(np.hstack([a[1:] != a[:-1] for a in arrays]), axis=1)
    out = (t_ns[keep], position[keep]) + tuple(None if o is None else o[keep] for o in others)
    return out


def format_seconds(d_ns: int) -> str:
    """Duration ``d_ns`` [ns] as decimal seconds with all nine digits (exact round trip)."""
    d_ns = int(d_ns)
    sign = "-" if d_ns < 0 else ""
    return f"{sign}{abs(d_ns) // 10**9}.{abs(d_ns) % 10**9:09d}"


def _format_float(x: float) -> str:
    return "" if not np.isfinite(x) else repr(float(x))


def write(flight, path: str | Path) -> None:
    """Write ``flight`` as a plain CSV log (paper frame), atomically.

    Parameters
    ----------
    flight : sysid.sim.Flight
    path : str or Path, destination ``.csv``
    """
    t_ns = np.asarray(flight.t_ns, dtype=np.int64)
    pos = np.asarray(flight.position, dtype=float)
    columns = ("t",) + POSITION
    if flight.has_orientation:
        quat = np.asarray(flight.quaternion, dtype=float)
        columns += QUATERNION
    else:
        quat = np.zeros((pos.shape[0], 0))
    occluded = ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(quat), axis=1))
    held = [held_reference(t_ns, flight.ref_t_ns, flight.ref_position)]
    columns += REFERENCE
    for values, names in ((flight.ref_velocity, REFERENCE_VELOCITY), (flight.ref_acceleration, REFERENCE_ACCELERATION)):
        if values is not None:
            held.append(held_reference(t_ns, flight.ref_t_ns, values))
            columns += names
    ref = np.hstack(held)
    width = pos.shape[1] + quat.shape[1]
    times = [format_seconds(d) for d in (t_ns - t_ns[0]).tolist()] if t_ns.size else []
    buf = io.StringIO()
    buf.write(",".join(columns) + "\n")
    for k, t in enumerate(times):
        pose = ["" for _ in range(width)] if occluded[k] else [_format_float(v) for v in (*pos[k], *quat[k])]
        buf.write(",".join([t, *pose, *(_format_float(v) for v in ref[k])]) + "\n")
    with atomic_file(path, "w") as fh:
        fh.write(buf.getvalue())


def _read_table(path: Path):
    import pandas as pd

    if not path.is_file():
        raise LogFormatError(str(path), "no such file")
    if path.stat().st_size == 0:
        raise LogFormatError(str(path), "file is empty")
    try:
        table = pd.read_csv(path, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise LogFormatError(str(path), "file is empty") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise LogFormatError(str(path), f"not a readable CSV table ({exc})") from None
    table.columns = [str(c).strip() for c in table.columns]
    return table


def _resolve_columns(path: Path, table, columns: dict[str, str] | None) -> dict[str, str]:
    """Canonical name -> the file's column, for the required columns and the optional
    groups the file holds (a group named in ``columns`` is required)."""
    mapping = {name: name for name in CANONICAL}
    columns = dict(columns or {})
    unknown = sorted(set(columns) - set(CANONICAL))
    if unknown:
        raise InputError(
            "--columns",
            f"unknown canonical column name(s) {', '.join(unknown)}; expected some of {', '.join(CANONICAL)}",
        )
    mapping.update(columns)
    wanted = list(REQUIRED)
    for group in OPTIONAL_GROUPS.values():
        present = [n for n in group if mapping[n] in table.columns]
        if present or any(n in columns for n in group):
            wanted += list(group)
    missing = [name for name in wanted if mapping[name] not in table.columns]
    if missing:
        shown = ", ".join(f"{n}" if mapping[n] == n else f"{n} (as {mapping[n]!r})" for n in missing)
        raise LogFormatError(
            str(path),
            f"missing column(s) {shown}; map them with --columns NAME=COLUMN",
        )
    return {name: mapping[name] for name in CANONICAL if name in wanted}


def _numeric(path: Path, table, column: str) -> np.ndarray:
    import pandas as pd

    values = pd.to_numeric(table[column], errors="coerce").to_numpy(dtype=float)
    bad = np.flatnonzero(np.isnan(values) & table[column].notna().to_numpy())
    if bad.size:
        raise LogFormatError(
            str(path), f"column {column!r} holds a non-numeric value {table[column].iloc[bad[0]]!r} (data row {bad[0] + 1})"
        )
    return values


def read(
    path: str | Path,
    *,
    pose_topic: str | None = None,
    ref_topic: str | None = None,
    time_source: str = "header",
    columns: dict[str, str] | None = None,
) -> RawLog:
    """Read a plain CSV log.

    Parameters
    ----------
    path : str or Path
    pose_topic, ref_topic : None
        Not applicable to CSV (use ``columns``); anything else is an error.
    time_source : {'header', 'log'}
        A CSV has one time column; recorded in the result as given.
    columns : dict, optional
        Canonical name (``t``, ``px`` ... ``ref_z``, ``ref_vx`` ... ``ref_az``) -> the
        file's column name.

    Returns
    -------
    RawLog
        Pose at every row (NaN position rows where a position cell is blank; the
        quaternion all NaN without quaternion columns, and NaN on rows where one of
        its cells is blank or NaN), reference (with its velocity and acceleration
        when the columns exist) at its change points; times ``t_ns = round(t * 1e9)``
        [ns]; frame ``ned``.
    """
    path = Path(path)
    _check_common(path, pose_topic, ref_topic, time_source)
    table = _read_table(path)
    mapping = _resolve_columns(path, table, columns)
    if len(table) == 0:
        raise LogFormatError(str(path), "file has a header but no data rows")
    t = _numeric(path, table, mapping["t"])
    if not np.all(np.isfinite(t)):
        row = int(np.flatnonzero(~np.isfinite(t))[0]) + 1
        raise LogFormatError(str(path), f"column {mapping['t']!r} is blank or not finite in data row {row}")
    t_ns = np.round(t * 1e9).astype(np.int64)
    def group(names):
        if names[0] not in mapping:
            return None
        return np.column_stack([_numeric(path, table, mapping[c]) for c in names])

    pos = group(POSITION)
    quat = group(QUATERNION)
    quat = np.full((len(table), 4), np.nan) if quat is None else quat
    ref = group(REFERENCE)
    pos[np.any(np.isnan(pos), axis=1)] = np.nan  # a blank cell; Inf is kept for ingest to flag
    quat[np.any(np.isnan(quat), axis=1) | np.any(np.isnan(pos), axis=1)] = np.nan
    extra = {name: group(OPTIONAL_GROUPS[name]) for name in ("velocity", "acceleration")}
    has_ref = ~np.any(np.isnan(ref), axis=1)
    if not np.any(has_ref):
        raise LogFormatError(str(path), f"reference columns {', '.join(mapping[c] for c in REFERENCE)} are all blank")
    for name, values in extra.items():
        if values is not None and np.any(np.isnan(values[has_ref])):
            row = int(np.flatnonzero(has_ref & np.any(np.isnan(values), axis=1))[0]) + 1
            cols = ", ".join(mapping[c] for c in OPTIONAL_GROUPS[name])
            raise LogFormatError(str(path), f"reference {name} columns {cols} are blank in data row {row}, where the reference is set")
    ref_t, ref_p, ref_v, ref_a = change_points(
        t_ns[has_ref], ref[has_ref], *(None if v is None else v[has_ref] for v in extra.values())
    )
    return RawLog(
        path=str(path),
        sha256=sha256_file(path),
        format=FORMAT,
        pose=PoseStream(t_ns, pos, quat, source=",".join(mapping[c] for c in POSITION), type_name="csv"),
        reference=ReferenceStream(ref_t, ref_p, source=",".join(mapping[c] for c in REFERENCE), type_name="csv",
                                  velocity=ref_v, acceleration=ref_a),
        frame=FRAME,
        time_source=time_source,
    )


def _check_common(path: Path, pose_topic, ref_topic, time_source) -> None:
    for flag, value in (("--pose-topic", pose_topic), ("--ref-topic", ref_topic)):
        if value is not None:
            raise InputError(str(path), f"{flag} does not apply to a plain CSV log; map columns with --columns")
    if time_source not in TIME_SOURCES:
        raise InputError("--time-source", f"unknown time source {time_source!r}; expected one of {', '.join(TIME_SOURCES)}")


def list_channels(path: str | Path, *, columns: dict[str, str] | None = None) -> list[ChannelInfo]:
    """Column groups of a plain CSV log: pose, reference, then any other column.

    Counts are rows with a value; rates are median row rates [Hz].
    """
    path = Path(path)
    table = _read_table(path)
    mapping = _resolve_columns(path, table, columns)
    t_ns = np.round(_numeric(path, table, mapping["t"]) * 1e9).astype(np.int64)
    out = []
    used = set(mapping.values())
    orientation = QUATERNION[0] in mapping
    ref_groups = [n for n in ("velocity", "acceleration") if OPTIONAL_GROUPS[n][0] in mapping]
    groups = [
        (POSITION + (QUATERNION if orientation else ()), "pose", ("position",) + (("orientation",) if orientation else ())),
        (REFERENCE + sum((OPTIONAL_GROUPS[n] for n in ref_groups), ()), "reference", ("position", *ref_groups)),
    ]
    for names, role, carries in groups:
        have = np.all(np.column_stack([table[mapping[c]].notna().to_numpy() for c in names[:3]]), axis=1)
        out.append(
            ChannelInfo(
                name=",".join(mapping[c] for c in names),
                type_name="csv",
                count=int(have.sum()),
                rate_hz=median_rate(t_ns[have]),
                role=role,
                carries=carries,
            )
        )
    for column in table.columns:
        if column in used:
            continue
        have = table[column].notna().to_numpy()
        out.append(ChannelInfo(column, "csv", int(have.sum()), median_rate(t_ns[have]), ""))
    return out
