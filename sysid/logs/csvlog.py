"""Plain CSV flight logs: one row per mocap frame, the reference held beside it.

Layout (header row, then one row per frame)::

    t,px,py,pz,qx,qy,qz,qw,ref_x,ref_y,ref_z

``t`` is seconds since the first sample (written with nanosecond digits),
positions in metres, quaternion ``[x, y, z, w]``, all in the paper frame
(``ned``, z down).  Occluded frames have blank pose cells; the reference
columns hold the reference in force at each row (zero-order hold of what was
published, blank before the first publication).  A CSV therefore knows a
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
CANONICAL = ("t",) + POSITION + QUATERNION + REFERENCE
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
    ref_position : ndarray (m, 3), published reference [m]

    Returns
    -------
    ndarray (n, 3), NaN before the first publication.
    """
    idx = np.searchsorted(np.asarray(ref_t_ns, dtype=np.int64), t_ns, side="right") - 1
    out = np.full((len(t_ns), 3), np.nan)
    ok = idx >= 0
    out[ok] = np.asarray(ref_position, dtype=float)[idx[ok]]
    return out


def change_points(t_ns: np.ndarray, position: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the first sample and every sample whose value differs from the previous one.

    Under zero-order hold the result describes the same signal.
    """
    if len(t_ns) == 0:
        return t_ns, position
    keep = np.ones(len(t_ns), dtype=bool)
    keep[1:] = np.any(position[1:] != position[:-1], axis=1)
    return t_ns[keep], position[keep]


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
    quat = np.asarray(flight.quaternion, dtype=float)
    occluded = ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(quat), axis=1))
    ref = held_reference(t_ns, flight.ref_t_ns, flight.ref_position)
    times = [format_seconds(d) for d in (t_ns - t_ns[0]).tolist()] if t_ns.size else []
    buf = io.StringIO()
    buf.write(",".join(CANONICAL) + "\n")
    for k, t in enumerate(times):
        pose = ["" for _ in range(7)] if occluded[k] else [_format_float(v) for v in (*pos[k], *quat[k])]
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
    mapping = {name: name for name in CANONICAL}
    if columns:
        unknown = sorted(set(columns) - set(CANONICAL))
        if unknown:
            raise InputError(
                "--columns",
                f"unknown canonical column name(s) {', '.join(unknown)}; expected some of {', '.join(CANONICAL)}",
            )
        mapping.update(columns)
    missing = [name for name in CANONICAL if mapping[name] not in table.columns]
    if missing:
        shown = ", ".join(f"{n}" if mapping[n] == n else f"{n} (as {mapping[n]!r})" for n in missing)
        raise LogFormatError(
            str(path),
            f"missing column(s) {shown}; map them with --columns NAME=COLUMN",
        )
    return mapping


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
        Canonical name (``t``, ``px`` ... ``ref_z``) -> the file's column name.

    Returns
    -------
    RawLog
        Pose at every row (NaN rows where cells are blank), reference at its
        change points; times ``t_ns = round(t * 1e9)`` [ns]; frame ``ned``.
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
    pos = np.column_stack([_numeric(path, table, mapping[c]) for c in POSITION])
    quat = np.column_stack([_numeric(path, table, mapping[c]) for c in QUATERNION])
    ref = np.column_stack([_numeric(path, table, mapping[c]) for c in REFERENCE])
    missing = np.any(np.isnan(pos), axis=1) | np.any(np.isnan(quat), axis=1)  # a blank cell; Inf is kept for ingest to flag
    pos[missing] = np.nan
    quat[missing] = np.nan
    has_ref = ~np.any(np.isnan(ref), axis=1)
    if not np.any(has_ref):
        raise LogFormatError(str(path), f"reference columns {', '.join(mapping[c] for c in REFERENCE)} are all blank")
    ref_t, ref_p = change_points(t_ns[has_ref], ref[has_ref])
    return RawLog(
        path=str(path),
        sha256=sha256_file(path),
        format=FORMAT,
        pose=PoseStream(t_ns, pos, quat, source=",".join(mapping[c] for c in POSITION), type_name="csv"),
        reference=ReferenceStream(ref_t, ref_p, source=",".join(mapping[c] for c in REFERENCE), type_name="csv"),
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
    groups = [
        (POSITION + QUATERNION, "pose"),
        (REFERENCE, "reference"),
    ]
    for names, role in groups:
        have = np.all(np.column_stack([table[mapping[c]].notna().to_numpy() for c in names]), axis=1)
        out.append(
            ChannelInfo(
                name=",".join(mapping[c] for c in names),
                type_name="csv",
                count=int(have.sum()),
                rate_hz=median_rate(t_ns[have]),
                role=role,
            )
        )
    for column in table.columns:
        if column in used:
            continue
        have = table[column].notna().to_numpy()
        out.append(ChannelInfo(column, "csv", int(have.sum()), median_rate(t_ns[have]), ""))
    return out
