"""TUM trajectories written from a flight: the TUM RGB-D benchmark's ``groundtruth.txt`` layout
(three ``#`` lines, then ``timestamp tx ty tz qx qy qz qw`` a line, 4 decimals, frames the mocap
lost left out), as :mod:`sysid.data.logs.tum` reads it, plus its side reference file."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from sysid.atomic import atomic_file
from sysid.data.frames import position_from_paper, quaternion_from_paper
from sysid.data.logs.sideref import beside
from sysid.data.logs.tum import COLUMNS
from sysid.data.writers import sideref
from sysid.data.writers.csvlog import format_seconds
from sysid.errors import InputError


def write(flight, path: str | Path, *, frame: str = "enu", decimals: int = 4) -> None:
    """Write ``flight`` as a TUM trajectory plus its side reference file, atomically.

    Parameters
    ----------
    flight : sysid.sim.Flight, with an orientation (a TUM line carries a quaternion)
    path : str or Path, destination (``.txt`` / ``.tum``); the reference goes to ``<stem>.reference.csv``
    frame : str, the frame written (the file does not say it; the reader infers it from the data)
    decimals : int, decimals of the timestamps [s], positions [m] and quaternions (the benchmark's: 4)
    """
    if not flight.has_orientation:
        raise InputError("flight", "has no orientation; every line of a TUM trajectory holds a quaternion")
    path = Path(path)
    t_ns = np.asarray(flight.t_ns, dtype=np.int64)
    pose = np.column_stack([position_from_paper(frame, flight.position), quaternion_from_paper(frame, flight.quaternion)])
    seen = np.all(np.isfinite(pose), axis=1)
    buf = io.StringIO()
    buf.write(f"# ground truth trajectory\n# file: '{path.name}'\n# {' '.join(COLUMNS)}\n")
    step = 10 ** (9 - decimals)  # ns a last decimal of the timestamp stands for
    spec = f".{decimals}f"
    for t, row in zip(t_ns[seen].tolist(), pose[seen].tolist()):  # Python numbers: numpy's text, faster
        stamp = format_seconds((t + step // 2) // step * step)
        stamp = stamp[: len(stamp) - (9 - decimals)].rstrip(".")
        buf.write(f"{stamp} {' '.join(format(v, spec) for v in row)}\n")
    with atomic_file(beside(path), "w") as fh:
        fh.write(sideref.text(flight, frame, decimals=6))
    with atomic_file(path, "w") as fh:
        fh.write(buf.getvalue())
