"""One lock for the test helpers' on-disk caches (compiled C, project builds, the run's shared fleet)."""

from __future__ import annotations

import contextlib
from pathlib import Path


@contextlib.contextmanager
def locked(path: Path):
    """An exclusive advisory lock on ``path`` (``fcntl.flock``), so concurrent pytest-xdist workers wait
    for one build; where there is none (not POSIX), no lock: the callers' atomic renames alone keep
    their caches whole."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    with open(path, "a") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)
