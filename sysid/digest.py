"""The one content hash of the project: sha256 of a file, or of a directory's files in name order.

Datasets record their log's digest, models and bundles record their inputs'
digests, and the pipeline compares the digests of what a stage read before and
after it ran; all of them are this function.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def file_sha256(path: str | os.PathLike) -> str:
    """Hex sha256 of a file's bytes, or of every file of a directory concatenated in name order
    (a ROS 2 bag directory)."""
    path = Path(path)
    digest = hashlib.sha256()
    if path.is_dir():
        files = sorted((p for p in path.rglob("*") if p.is_file()), key=lambda p: p.relative_to(path).as_posix())
    else:
        files = [path]
    for file in files:
        with file.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()
