"""Which module reads and writes which log format.

Every format module exposes::

    write(flight: sysid.sim.Flight, path, **options) -> None          (atomic)
    read(path, *, pose_topic=None, ref_topic=None, time_source="header", **options) -> RawLog
    list_channels(path) -> list[ChannelInfo]
    list_notes(path, **options) -> list[str]                           (optional: lines under the --list table)

Readers raise :class:`sysid.errors.LogFormatError` naming the file and the problem.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from sysid.errors import LogFormatError

FORMATS: dict[str, str] = {
    "mcap": "sysid.data.logs.mcap_ros2",
    "mcap-json": "sysid.data.logs.mcap_json",
    "bag1": "sysid.data.logs.rosbag1",
    "bag2": "sysid.data.logs.rosbag2",
    "motive-csv": "sysid.data.logs.motive",
    "csv": "sysid.data.logs.csvlog",
    "ulog": "sysid.data.logs.ulog",
}

DEFAULT_FRAME: dict[str, str] = {
    "mcap": "enu",
    "mcap-json": "enu",
    "bag1": "enu",
    "bag2": "enu",
    "motive-csv": "motive-yup",
    "csv": "ned",
    "ulog": "ned",
}
"""Frame each format's writer uses (ROS REP-103 ENU; Motive Y-up; plain CSV and PX4 ULog in the paper frame, NED)."""


def module(fmt: str):
    """The module implementing format ``fmt``."""
    try:
        return importlib.import_module(FORMATS[fmt])
    except KeyError:
        raise ValueError(f"unknown log format {fmt!r}; expected one of {', '.join(FORMATS)}") from None


LFS_POINTER = b"version https://git-lfs.github.com/spec/"
"""How a Git LFS pointer file (the placeholder of a file not yet fetched) begins."""


def check_path(path: str | Path, fmt: str | None = None) -> None:
    """Refuse what cannot be a log of format ``fmt`` (any format when None) before reading it.

    A missing path, an empty file, a Git LFS pointer file (the log was never fetched:
    ``git lfs pull``), and a directory given for a file format each get their own message.
    """
    path = Path(path)
    if path.is_dir():
        if fmt is not None and fmt != "bag2":
            raise LogFormatError(
                str(path), f"is a directory; --format {fmt} reads a file (only a ROS 2 bag, --format bag2, is a directory)"
            )
        return
    if not path.exists():
        raise LogFormatError(str(path), "no such file or directory")
    if path.stat().st_size == 0:
        raise LogFormatError(str(path), "file is empty")
    with path.open("rb") as fh:
        head = fh.read(len(LFS_POINTER))
    if head == LFS_POINTER:
        raise LogFormatError(str(path), "is a Git LFS pointer file, not the log itself; run git lfs pull to fetch it")


def bag_directory(path: str | Path) -> Path | None:
    """The ROS 2 bag directory a ``.db3`` / ``.mcap`` file or a ``metadata.yaml`` inside it stands for (else None)."""
    path = Path(path)
    if path.is_file() and (path.parent / "metadata.yaml").is_file() and (
        path.name == "metadata.yaml" or path.suffix.lower() == ".db3"
    ):
        return path.parent
    return None


def detect(path: str | Path) -> str:
    """Guess the format of ``path`` from its name and first bytes."""
    path = Path(path)
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "bag2"
        raise LogFormatError(str(path), "directory is not a ROS 2 bag (no metadata.yaml)")
    check_path(path)
    if bag_directory(path) is not None:
        return "bag2"
    suffix = path.suffix.lower()
    with path.open("rb") as fh:
        head = fh.read(4096)
    if suffix == ".mcap" or head.startswith(b"\x89MCAP"):
        return "mcap-json" if b'"json"' in head or b"jsonschema" in head else "mcap"
    if suffix == ".bag" or head.startswith(b"#ROSBAG"):
        return "bag1"
    if suffix == ".ulg" or head.startswith(b"ULog\x01\x12\x35"):
        return "ulog"
    if suffix == ".csv":
        text = head.decode("utf-8", errors="replace").removeprefix("\ufeff")  # a byte order mark (Excel, Windows)
        return "motive-csv" if text.startswith("Format Version") else "csv"
    raise LogFormatError(str(path), f"unrecognised log format (suffix {suffix!r}); pass --format {'|'.join(FORMATS)}")
