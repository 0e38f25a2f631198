"""Atomic artifact writing: write to a temporary sibling, then rename.

No stage leaves a partial artifact behind: if writing fails or the process is
killed, the destination keeps whatever it held before (or stays absent).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path``; rename it over ``path`` on success."""
    path = Path(os.path.abspath(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary directory beside ``path``; swap it in for ``path`` on success.

    An existing ``path`` is replaced only after the new content is complete.
    """
    path = Path(os.path.abspath(path))  # '.' has no name to put a sibling beside
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / "content")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_json(path: str | os.PathLike, doc, indent: int = 2, *, sort_keys: bool = False,
               allow_nan: bool = True) -> Path:
    """Write ``doc`` as JSON (with a trailing newline) to ``path`` atomically; returns the path.

    The one JSON writer of the artifacts; they pass ``allow_nan=False`` (strict JSON: a NaN
    is refused before anything is written).
    """
    import json

    text = json.dumps(doc, indent=indent, sort_keys=sort_keys, allow_nan=allow_nan) + "\n"
    with atomic_file(path) as fh:
        fh.write(text)
    return Path(path)
