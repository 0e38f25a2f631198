"""OptiTrack Motive CSV exports written from a flight: the export (Format Version 1.23, Y-up
frame ``motive-yup``, quaternion rotation) plus its side reference file, as
:mod:`sysid.data.logs.motive` reads them."""

from __future__ import annotations

import csv
import datetime as _dt
import io
import math
from pathlib import Path

import numpy as np

from sysid.atomic import atomic_file
from sysid.errors import InputError
from sysid.data.frames import position_from_paper, quaternion_from_paper
from sysid.data.logs.motive import FRAME, POSITION_COLUMNS, ROTATION_COLUMNS, UNITS, reference_path
from sysid.data.writers import sideref
from sysid.data.writers.csvlog import format_seconds

_BODY_COLUMNS = ROTATION_COLUMNS + POSITION_COLUMNS


def _format_start_time(epoch_ns: int) -> str:
    t = _dt.datetime.fromtimestamp(epoch_ns // 10**9, tz=_dt.timezone.utc).replace(tzinfo=None)
    ms = (epoch_ns // 10**6) % 1000
    return f"{t:%Y-%m-%d %I.%M.%S}.{ms:03d} {t:%p}"


def wand_pose(t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A deterministic second rigid body (paper frame), the distractor of the mocap exports: a slow
    circle, level attitude; positions (n, 3) [m] and quaternions (n, 4) at ``t_ns`` (n,) [ns]."""
    s = (t_ns - t_ns[0]) / 1e9
    pos = np.column_stack([1.5 + 0.1 * np.cos(0.5 * s), -1.0 + 0.1 * np.sin(0.5 * s), -0.8 + 0 * s])
    half = 0.25 * s
    quat = np.column_stack([0 * s, 0 * s, np.sin(half), np.cos(half)])
    return pos, quat


def write(
    flight,
    path: str | Path,
    *,
    rigid_body: str = "drone",
    wand: bool = False,
    units: str = "Meters",
    decimals: int = 6,
    take_name: str | None = None,
    frame_rate: float | None = None,
) -> None:
    """Write ``flight`` as a Motive CSV export plus its side reference file, atomically.

    Parameters
    ----------
    flight : sysid.sim.Flight
    path : str or Path, destination ``.csv``; the reference goes to :func:`reference_path`
    rigid_body : str, name of the drone's rigid body
    wand : bool, also export a second rigid body ``wand`` (a distractor)
    units : {'Meters', 'Centimeters', 'Millimeters'}, Length Units of the export
    decimals : int, decimals of positions (in ``units``) and quaternion components
    take_name : str, optional, defaults to ``Take <capture start time>``
    frame_rate : float, optional, Capture/Export Frame Rate [Hz] of the metadata row;
        default: the mean frame rate of ``flight.t_ns``
    """
    if units not in UNITS:
        raise InputError("units", f"{units!r}; expected one of {', '.join(UNITS)}")
    path = Path(path)
    t_ns = np.asarray(flight.t_ns, dtype=np.int64)
    if t_ns.size == 0:
        raise InputError("flight", "has no samples to export")
    scale = 1.0 / UNITS[units]
    epoch = int(t_ns[0]) // 10**6 * 10**6
    start_time = _format_start_time(epoch)
    if frame_rate is None:
        frame_rate = (t_ns.size - 1) * 1e9 / (t_ns[-1] - t_ns[0]) if t_ns.size > 1 else 120.0

    bodies = [(rigid_body, 1, flight.position, flight.quaternion if flight.has_orientation else None)]
    if wand:
        bodies.append(("wand", 2, *wand_pose(t_ns)))
    blocks, layouts = [], []
    for _, _, pos, quat in bodies:
        pos = np.asarray(pos, dtype=float)
        if quat is None:  # position-only mocap: no Rotation columns
            bad = ~np.all(np.isfinite(pos), axis=1)
            block = position_from_paper(FRAME, pos) * scale
            layouts.append(POSITION_COLUMNS)
        else:
            quat = np.asarray(quat, dtype=float)
            bad = ~(np.all(np.isfinite(pos), axis=1) & np.all(np.isfinite(quat), axis=1))
            block = np.column_stack([quaternion_from_paper(FRAME, quat), position_from_paper(FRAME, pos) * scale])
            layouts.append(_BODY_COLUMNS)
        block[bad] = np.nan
        blocks.append(block)
    data = np.hstack(blocks)

    n = t_ns.size
    meta = [
        ("Format Version", "1.23"),
        ("Take Name", take_name if take_name is not None else f"Take {start_time}"),
        ("Take Notes", ""),
        ("Capture Frame Rate", f"{frame_rate:.6f}"),
        ("Export Frame Rate", f"{frame_rate:.6f}"),
        ("Capture Start Time", start_time),
        ("Capture Start Frame", "0"),
        ("Total Frames in Take", str(n)),
        ("Total Exported Frames", str(n)),
        ("Rotation Type", "Quaternion"),
        ("Length Units", units),
        ("Coordinate Space", "Global"),
    ]
    rows = [[cell for pair in meta for cell in pair], []]
    rows.append(["", "Type"] + ["Rigid Body"] * sum(len(lay) for lay in layouts))
    rows.append(["", "Name"] + [b[0] for b, lay in zip(bodies, layouts) for _ in lay])
    rows.append(["", "ID"] + [str(b[1]) for b, lay in zip(bodies, layouts) for _ in lay])
    rows.append(["", ""] + [kind for lay in layouts for kind, _ in lay])
    rows.append(["Frame", "Time (Seconds)"] + [axis for lay in layouts for _, axis in lay])
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerows(rows)
    spec = f".{decimals}f"
    for k, (t, row) in enumerate(zip(np.asarray(t_ns).tolist()[:n], np.asarray(data).tolist()[:n])):
        cells = [format(v, spec) if math.isfinite(v) else "" for v in row]  # Python floats: numpy's text, faster
        buf.write(f"{k},{format_seconds(t - epoch)},{','.join(cells)}\n")

    with atomic_file(reference_path(path), "w") as fh:
        fh.write(sideref.text(flight, FRAME, scale=scale, origin_ns=epoch, decimals=decimals))
    with atomic_file(path, "w") as fh:
        fh.write(buf.getvalue())
