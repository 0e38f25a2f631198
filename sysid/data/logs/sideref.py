"""A side reference CSV (``--reference FILE``) for logs that did not record the commanded reference.

Columns: ``time`` on the pose's clock (the same numbers the log's own timestamps
hold: ns since the epoch for ROS bags and MCAP -- seconds with decimals, or
integer ms / us / ns, see :mod:`sysid.data.logs.csvtime`), ``ref_x, ref_y, ref_z``
[m] in the log's frame, and optionally ``ref_vx, ref_vy, ref_vz`` [m/s] and
``ref_ax, ref_ay, ref_az`` [m/s^2].  Each row is a publication; the reference is
held between rows (zero-order hold).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysid.errors import InputError, LogFormatError
from sysid.data.logs import csvtime
from sysid.data.logs.types import ReferenceStream

POSITION = ("ref_x", "ref_y", "ref_z")
GROUPS = {"velocity": ("ref_vx", "ref_vy", "ref_vz"), "acceleration": ("ref_ax", "ref_ay", "ref_az")}
HINT = (
    "identification needs the commanded reference: name its topic with --ref-topic TOPIC, "
    "point at its x, y, z inside a topic of another type with --ref-topic TOPIC --ref-field FIELD, "
    "or give a side CSV with --reference FILE (columns time,ref_x,ref_y,ref_z; time on the log's clock)"
)
"""What the no-reference errors of the ROS readers say (the three ways to give the reference)."""


def check_exclusive(reference, ref_topic, *fields) -> None:
    """``--reference`` replaces the reference topic: refuse it beside ``--ref-topic`` or a ``--ref-*-field``."""
    if reference is not None and (ref_topic is not None or any(f is not None for f in fields)):
        raise InputError(
            "--reference", "replaces the reference topic; do not combine it with --ref-topic or the --ref-*-field options"
        )


def read(reference: str | Path, time_unit: str | None = None) -> ReferenceStream:
    """The reference of a side CSV (see the module docstring), in file order.

    Raises
    ------
    LogFormatError
        Naming the side file: missing, empty, missing columns, blank or non-numeric cells.
    """
    import pandas as pd

    ref_path = Path(reference)
    if not ref_path.is_file():
        raise LogFormatError(str(ref_path), "side reference file (--reference) not found")
    try:
        table = pd.read_csv(ref_path, skipinitialspace=True, dtype=str, keep_default_na=False)
    except (pd.errors.EmptyDataError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise LogFormatError(str(ref_path), f"not a readable reference CSV ({type(exc).__name__})") from None
    table.columns = [str(c).strip() for c in table.columns]
    cols = ["time", *POSITION]
    missing = [c for c in cols if c not in table.columns]
    if missing:
        raise LogFormatError(str(ref_path), f"missing column(s) {', '.join(missing)}; expected time,ref_x,ref_y,ref_z")
    if len(table) == 0:
        raise LogFormatError(str(ref_path), "file has a header but no data rows")
    blank = np.flatnonzero((table[cols] == "").any(axis=1).to_numpy())
    if blank.size:
        raise LogFormatError(str(ref_path), f"blank value in data row {int(blank[0]) + 1}")
    t_ns, _ = csvtime.to_ns(str(ref_path), "time", table["time"].to_numpy().astype(str), time_unit)

    def values(names):
        v = table[list(names)].apply(pd.to_numeric, errors="coerce").to_numpy(dtype=float)
        bad = ~np.all(np.isfinite(v), axis=1)
        if bad.any():
            raise LogFormatError(str(ref_path), f"blank or non-numeric value in data row {int(np.flatnonzero(bad)[0]) + 1}")
        return v

    extra = {}
    for name, names in GROUPS.items():
        present = [c for c in names if c in table.columns]
        if present and len(present) != 3:
            lacking = ", ".join(c for c in names if c not in table.columns)
            raise LogFormatError(str(ref_path), f"reference {name} column(s) {lacking} missing beside {', '.join(present)}")
        extra[name] = values(names) if present else None
    order = np.argsort(t_ns, kind="stable")
    pick = {k: (None if v is None else v[order]) for k, v in extra.items()}
    return ReferenceStream(t_ns[order], values(POSITION)[order], source=str(ref_path), type_name="csv", **pick)
