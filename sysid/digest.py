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


class BackgroundSha256:
    """:func:`file_sha256` computed on a thread of its own, while the caller reads the file.

    hashlib and file reads release the GIL, so on a machine with a core to spare the
    digest costs no wall time beside a reader that holds the GIL (numpy work).
    :meth:`result` waits for it (and raises what the thread raised).
    """

    def __init__(self, path: str | os.PathLike):
        import threading

        self._value: str | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(path,), name="sha256", daemon=True)
        self._thread.start()

    def _run(self, path) -> None:
        try:
            self._value = file_sha256(path)
        except BaseException as exc:  # handed to the caller of result()
            self._error = exc

    def result(self) -> str:
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value
