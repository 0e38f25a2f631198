"""Qualisys Track Manager 6D TSV exports written from a flight: QTM's header lines, one column
group a body (``X Y Z`` [mm], ``Roll Pitch Yaw`` [deg], ``Residual``, ``Rot[0..8]``), 5 decimals
and a tab ending every line, in the Z-up lab frame, as :mod:`sysid.data.logs.qualisys` reads
them, plus the side reference file."""

from __future__ import annotations

import datetime as _dt
import io
from pathlib import Path

import numpy as np

from sysid.atomic import atomic_file
from sysid.data.frames import position_from_paper, quaternion_from_paper
from sysid.data.logs.qualisys import EULER, FRAME, MM, POSITION, ROTATION
from sysid.data.logs.sideref import beside
from sysid.data.writers import sideref
from sysid.data.writers.csvlog import format_seconds
from sysid.data.writers.motive import wand_pose
from sysid.errors import InputError

OCCLUDED = {"nan": "NaN", "zero": "0.00000"}
"""How an untracked frame's cells are written: ``NaN``, or zeros (older QTM versions)."""
RESIDUAL_MM = 0.5
"""The residual written for a tracked frame [mm] (the simulator has no markers to fit)."""


def _cells(position: np.ndarray, quaternion: np.ndarray, occluded: str) -> list[list[str]]:
    """Each frame's cells of one body (paper frame in): X Y Z Roll Pitch Yaw Residual Rot[0..8]."""
    from scipy.spatial.transform import Rotation

    p = position_from_paper(FRAME, position) / MM
    q = quaternion_from_paper(FRAME, quaternion)
    seen = np.all(np.isfinite(p), axis=1) & np.all(np.isfinite(q), axis=1)
    rows = [[OCCLUDED[occluded]] * (len(POSITION) + len(EULER) + 1 + len(ROTATION)) for _ in range(p.shape[0])]
    if seen.any():
        rotation = Rotation.from_quat(q[seen])
        angles = rotation.as_euler("XYZ", degrees=True)  # QTM's default: roll about X, pitch about Y', yaw about Z''
        matrix = rotation.as_matrix().transpose(0, 2, 1).reshape(-1, 9)  # column by column
        values = np.column_stack([p[seen], angles, np.full(angles.shape[0], RESIDUAL_MM), matrix]).tolist()
        for i, row in zip(np.flatnonzero(seen).tolist(), values):  # Python floats: numpy's text, faster
            rows[i] = [f"{v:.5f}" for v in row]
    return rows


def write(flight, path: str | Path, *, rigid_body: str = "drone", wand: bool = False, occluded: str = "nan",
          cameras: int = 8) -> None:
    """Write ``flight`` as a QTM 6D TSV export plus its side reference file, atomically.

    Parameters
    ----------
    flight : sysid.sim.Flight, with an orientation (a 6DOF body has one)
    path : str or Path, destination ``.tsv``; the reference goes to ``<stem>.reference.csv``
    rigid_body : str, name of the drone's body
    wand : bool, also export a second body ``wand`` (a distractor)
    occluded : {'nan', 'zero'}, how untracked frames are written (:data:`OCCLUDED`)
    cameras : int, NO_OF_CAMERAS of the header
    """
    if not flight.has_orientation:
        raise InputError("flight", "has no orientation; a QTM 6DOF body always has one")
    if occluded not in OCCLUDED:
        raise InputError("occluded", f"{occluded!r}; expected one of {', '.join(OCCLUDED)}")
    path = Path(path)
    t_ns = np.asarray(flight.t_ns, dtype=np.int64)
    epoch = int(t_ns[0]) // 10**9 * 10**9  # TIME_STAMP has whole seconds
    bodies = [(rigid_body, flight.position, flight.quaternion)]
    if wand:
        bodies.append(("wand", *wand_pose(t_ns)))
    cells = [_cells(p, q, occluded) for _, p, q in bodies]
    rate = (t_ns.size - 1) * 1e9 / (t_ns[-1] - t_ns[0]) if t_ns.size > 1 else 100.0
    start = _dt.datetime.fromtimestamp(epoch // 10**9, tz=_dt.timezone.utc)
    header = [("NO_OF_FRAMES", str(t_ns.size)), ("NO_OF_CAMERAS", str(cameras)), ("NO_OF_BODIES", str(len(bodies))),
              ("FREQUENCY", f"{round(rate):d}"), ("NO_OF_ANALOG", "0"), ("ANALOG_FREQUENCY", "0"),
              ("DESCRIPTION", "--"), ("TIME_STAMP", f"{start:%Y-%m-%d, %H:%M:%S}\t{3600 + (t_ns[0] - epoch) / 1e9:.8f}"),
              ("DATA_INCLUDED", "6D"), ("BODY_NAMES", "\t".join(name for name, _, _ in bodies))]
    buf = io.StringIO()
    for key, value in header:
        buf.write(f"{key}\t{value}\n")
    columns = ["Frame", "Time"]
    for name, _, _ in bodies:
        columns += [f"{name} X", *POSITION[1:], *EULER, "Residual", *ROTATION]
    buf.write("\t".join(columns) + "\t\n")
    for k in range(t_ns.size):
        time = format_seconds((int(t_ns[k]) - epoch + 5_000) // 10_000 * 10_000)[:-4]  # QTM's 5 decimals
        buf.write("\t".join([str(k + 1), time, *(c for body in cells for c in body[k])]) + "\t\n")
    with atomic_file(beside(path), "w") as fh:
        fh.write(sideref.text(flight, FRAME, scale=1.0 / MM, origin_ns=epoch, decimals=3))
    with atomic_file(path, "w") as fh:
        fh.write(buf.getvalue())
