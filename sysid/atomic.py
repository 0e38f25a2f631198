"""Atomic artifact writing: write to a temporary sibling, then rename.

No stage leaves a partial artifact behind: if writing fails or the process is
killed, the destination keeps whatever it held before (or stays absent).

Nothing is written through a symbolic link, and nothing the user made is
replaced: a destination that is a link is refused, and a directory is replaced
only when it holds nothing but what sysid wrote there (the record of
:mod:`sysid.ownership`, which :func:`atomic_dir` leaves in every directory it writes).
Refusals raise :class:`sysid.errors.OutputError` naming the path.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from sysid.errors import OutputError
from sysid.ownership import foreign, write_record


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "w") -> Iterator:
    """Open a temporary file beside ``path``; rename it over ``path`` on success.

    A ``path`` that is a symbolic link is refused (OutputError), not replaced.
    """
    path = Path(os.path.abspath(path))
    _refuse_link(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_umask())
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _refuse_link(path)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary directory beside ``path``; swap it in for ``path`` on success.

    An existing ``path`` is replaced only after the new content is complete, and
    only when it is empty or holds nothing but an earlier output of sysid (checked
    before and again just before the swap, by names and sizes: the stages compare
    contents first, :func:`sysid.ownership.foreign`); else OutputError, and
    ``path`` is left as it was.  The new directory holds the record of its files.
    """
    path = Path(os.path.abspath(path))  # '.' has no name to put a sibling beside
    _refuse_replacing(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        write_record(tmp)
        if os.path.lexists(path):
            _refuse_replacing(path)
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / "content")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _refuse_link(path: Path) -> None:
    if path.is_symlink():
        raise OutputError(str(path), "is a symbolic link; refusing to write through or replace it")


def _refuse_replacing(path: Path) -> None:
    why = foreign(path, content=False)
    if why:
        raise OutputError(str(path), f"{why}; refusing to replace it")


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
