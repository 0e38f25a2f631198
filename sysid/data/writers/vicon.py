"""Vicon Nexus CSV exports written from a flight: a ``Segments`` block (the drone's segment: ``RX
RY RZ`` [deg] as a helical vector, segment to lab, ``TX TY TZ`` [mm]) and a ``Trajectories`` block
(its markers [mm], fixed in the segment), or the Trajectories block alone; blank cells where the
drone was lost, frames numbered from 1 at the nominal rate, in the Z-up lab frame, as
:mod:`sysid.data.logs.vicon` reads them, plus the side reference file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sysid.atomic import atomic_file
from sysid.data.frames import position_from_paper, quaternion_from_paper
from sysid.data.logs.sideref import beside
from sysid.data.logs.vicon import FRAME, SEGMENT_COLUMNS
from sysid.data.writers import sideref
from sysid.errors import InputError

MARKERS_M = np.array([[0.09, 0.01, -0.02], [0.0, 0.07, 0.02], [-0.07, 0.0, -0.02], [-0.02, -0.08, 0.02]])
"""The drone's markers in its body frame (paper convention: z down) [m]: asymmetric, as a labelling skeleton
needs, and centred on the body's origin, so that their rigid fit (a Trajectories-only export) is the body's pose."""


def _number(v: float) -> str:
    return f"{v:.6g}" if math.isfinite(v) else ""  # Nexus writes six significant digits


def _block(name: str, rate: int, items: list[str], columns: tuple[str, ...], units: tuple[str, ...],
           values: np.ndarray) -> str:
    """One Nexus block: name, rate, item, column and units lines, then a line a frame (from 1)."""
    width = len(columns)
    lines = [name, str(rate), ",".join(["", ""] + [c for item in items for c in [item] + [""] * (width - 1)]),
             ",".join(["Frame", "Sub Frame"] + list(columns) * len(items)), ",".join(["", ""] + list(units) * len(items))]
    lines += [",".join([str(k + 1), "0", *map(_number, row)]) for k, row in enumerate(np.asarray(values).tolist())]
    return "\n".join(lines) + "\n"


def write(flight, path: str | Path, *, subject: str = "drone", segments: bool = True, markers: int = 4) -> None:
    """Write ``flight`` as a Nexus CSV export plus its side reference file, atomically.

    Parameters
    ----------
    flight : sysid.sim.Flight, with an orientation (a segment has one)
    path : str or Path, destination ``.csv``; the reference goes to ``<stem>.reference.csv``
    subject : str, the subject's name; its segment is ``SUBJECT:SUBJECT``, its markers ``SUBJECT:m1`` ..
    segments : bool, write the Segments block (False: the Trajectories block alone, what an
        export of a subject without a skeleton holds; it is read as a rigid body)
    markers : int, how many of the drone's markers (:data:`MARKERS_M`, 1 to 4) the Trajectories block holds
    """
    from scipy.spatial.transform import Rotation

    if not 1 <= markers <= len(MARKERS_M):
        raise InputError("markers", f"must be 1 to {len(MARKERS_M)}, not {markers}")
    if not flight.has_orientation:
        raise InputError("flight", "has no orientation; a Nexus segment always has one")
    t_ns = np.asarray(flight.t_ns, dtype=np.int64)
    rate = round((t_ns.size - 1) * 1e9 / (t_ns[-1] - t_ns[0])) if t_ns.size > 1 else 100
    position, quaternion = np.asarray(flight.position, dtype=float), np.asarray(flight.quaternion, dtype=float)
    seen = np.all(np.isfinite(position), axis=1) & np.all(np.isfinite(quaternion), axis=1)
    pose = np.full((t_ns.size, 6), np.nan)
    layout = MARKERS_M[:markers]
    xyz = np.full((t_ns.size, 3 * markers), np.nan)
    if seen.any():
        attitude = Rotation.from_quat(quaternion[seen])
        pose[seen, :3] = Rotation.from_quat(quaternion_from_paper(FRAME, quaternion[seen])).as_rotvec(degrees=True)
        pose[seen, 3:] = position_from_paper(FRAME, position[seen]) * 1e3
        for m, offset in enumerate(layout):
            xyz[seen, 3 * m:3 * m + 3] = position_from_paper(FRAME, position[seen] + attitude.apply(offset)) * 1e3
    text = ""
    if segments:
        text += _block("Segments", rate, [f"{subject}:{subject}"], SEGMENT_COLUMNS, ("deg",) * 3 + ("mm",) * 3, pose)
        text += "\n"
    text += _block("Trajectories", rate, [f"{subject}:m{m + 1}" for m in range(markers)], ("X", "Y", "Z"),
                   ("mm",) * 3, xyz)
    path = Path(path)
    with atomic_file(beside(path), "w") as fh:
        fh.write(sideref.text(flight, FRAME, scale=1e3, origin_ns=int(t_ns[0]), decimals=3))
    with atomic_file(path, "w") as fh:
        fh.write(text)
