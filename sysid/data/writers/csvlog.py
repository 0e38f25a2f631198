"""Plain CSV flight logs written from a flight: the layout of :mod:`sysid.data.logs.csvlog`
(one row per mocap frame, the reference in force beside it), in the paper frame (``ned``)."""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np

from sysid.atomic import atomic_file
from sysid.data.logs import csvtime
from sysid.data.logs.csvlog import POSITION, QUATERNION, REFERENCE, REFERENCE_ACCELERATION, REFERENCE_VELOCITY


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


def format_seconds(d_ns: int) -> str:
    """Duration ``d_ns`` [ns] as decimal seconds with all nine digits (exact round trip)."""
    d_ns = int(d_ns)
    sign = "-" if d_ns < 0 else ""
    return f"{sign}{abs(d_ns) // 10**9}.{abs(d_ns) % 10**9:09d}"


def _format_float(x: float) -> str:
    """A Python float's shortest round-trip text; empty when not finite."""
    return repr(x) if math.isfinite(x) else ""


def write(flight, path: str | Path, *, time_unit: str = "s", reference: bool = True) -> None:
    """Write ``flight`` as a plain CSV log (paper frame), atomically.

    Parameters
    ----------
    flight : sysid.sim.Flight
    path : str or Path, destination ``.csv``
    time_unit : {'s', 'ms', 'us', 'ns'}
        ``s`` (default): seconds since the first frame, nine decimals.  ``ns``:
        integer nanoseconds since the epoch, as EuRoC ground truth is written;
        ``us`` / ``ms``: integer micro- / milliseconds since the epoch (rounded).
    reference : bool, write the reference columns (False: a pose-only log)
    """
    csvtime.check_unit(time_unit)
    t_ns = np.asarray(flight.t_ns, dtype=np.int64)
    pos = np.asarray(flight.position, dtype=float)
    columns = ("t",) + POSITION
    if flight.has_orientation:
        quat = np.asarray(flight.quaternion, dtype=float)
        columns += QUATERNION
    else:
        quat = np.zeros((pos.shape[0], 0))
    occluded = ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(quat), axis=1))
    held = [held_reference(t_ns, flight.ref_t_ns, flight.ref_position)] if reference else [np.zeros((t_ns.size, 0))]
    columns += REFERENCE if reference else ()
    for values, names in ((flight.ref_velocity, REFERENCE_VELOCITY), (flight.ref_acceleration, REFERENCE_ACCELERATION)):
        if values is not None and reference:
            held.append(held_reference(t_ns, flight.ref_t_ns, values))
            columns += names
    ref = np.hstack(held)
    width = pos.shape[1] + quat.shape[1]
    if time_unit == "s":
        times = [format_seconds(d) for d in (t_ns - t_ns[0]).tolist()] if t_ns.size else []
    else:
        f = csvtime.UNITS[time_unit]
        times = [str(v) for v in ((t_ns + f // 2) // f).tolist()]
    buf = io.StringIO()
    buf.write(",".join(columns) + "\n")
    blank = ["" for _ in range(width)]
    poses = np.hstack([pos, quat]).tolist()  # Python floats: their repr is numpy's, at a fraction of the cost
    for t, hidden, pose, r in zip(times, occluded.tolist(), poses, ref.tolist()):
        cells = blank if hidden else [_format_float(v) for v in pose]
        buf.write(",".join([t, *cells, *(_format_float(v) for v in r)]) + "\n")
    with atomic_file(path, "w") as fh:
        fh.write(buf.getvalue())
