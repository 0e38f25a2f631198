"""Outputs of the project's own code, built once per distinct code and input and kept on disk.

A test that only reads what a long run of sysid writes (a shipped pipeline built end to end) need not
repeat that run while nothing it depends on changed: :func:`cached_build` keys the output by the
bytes of every file of the packages ``sysid`` and ``erg``, the bytes of the run's input files, the
Python version and the name and version of every installed distribution.  Any edit of the code, a
data file or a dependency is a new key, so the run happens again, on the code as it is; a run that
fails caches nothing.  Entries live in ``$TMPDIR/sysid-builds-<uid>`` (as tests/helpers/erg_c.py's
compile cache), shared by every test, xdist worker and run; a lock makes concurrent callers of the
same key wait for one build; the newest three entries of a name are kept, older ones removed.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import shutil
import sys
import tempfile
from importlib import metadata
from pathlib import Path

from .locks import locked

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("sysid", "erg")
"""The code a build runs: every file under these directories of the checkout (caches excluded)."""


def cache_dir() -> Path:
    """The directory of the build cache (``$TMPDIR/sysid-builds-<uid>``), created if missing."""
    path = Path(tempfile.gettempdir()) / f"sysid-builds-{os.getuid() if hasattr(os, 'getuid') else 0}"
    path.mkdir(parents=True, exist_ok=True)
    return path


@functools.lru_cache(maxsize=None)
def code_digest() -> str:
    """sha256 of the packages' files (relative path and bytes), the Python version and the installed
    distributions (name and version): what any build's output may depend on besides its inputs."""
    h = hashlib.sha256(sys.version.encode() + b"\0")
    for package in PACKAGES:
        for f in sorted((ROOT / package).rglob("*")):
            if f.is_file() and "__pycache__" not in f.parts and f.suffix not in (".pyc", ".pyo"):
                h.update(f"{f.relative_to(ROOT)}".encode() + b"\0" + f.read_bytes() + b"\0")
    dists = sorted({f"{d.metadata['Name']}=={d.version}" for d in metadata.distributions()
                    if d.metadata["Name"]})
    h.update("\n".join(dists).encode())
    return h.hexdigest()


def cached_build(name: str, inputs, build) -> Path:
    """The directory ``build(tmp)`` fills, built once per (name, code, inputs) and kept.

    Parameters
    ----------
    name : str, what is built (part of the key and of the entry's name)
    inputs : iterable of (label, path or bytes), every file the build reads besides the code (and
        any text it writes for itself, as bytes): the label (e.g. the path inside the build's tree)
        and the bytes enter the key
    build : callable(Path) -> None, writes the output into the given new, empty directory; an
        exception leaves nothing in the cache.  Its source text is part of the key (what it
        simulates and with which arguments); values it reads from elsewhere belong in ``inputs``

    Returns
    -------
    Path of the entry: the output as ``build`` left it.  Callers read it, never write into it
    (it is shared); a test that mutates an output copies it first.
    """
    h = hashlib.sha256(f"{name}\0{code_digest()}\0{inspect.getsource(build)}\0".encode())
    for label, data in sorted((str(label), data) for label, data in inputs):
        h.update(label.encode() + b"\0" + (data if isinstance(data, bytes) else Path(data).read_bytes()) + b"\0")
    entry = cache_dir() / f"{name}-{h.hexdigest()[:20]}"
    done = entry / ".complete"
    if not done.exists():
        with locked(entry.parent / f".{entry.name}.lock"):  # the other workers wait, then reuse it
            if not done.exists():
                _build_into(entry, build)
                _prune(name, keep=entry)
    return entry


KEEP = 3
"""Entries of one name kept: the newest (other checkouts, other branches); older code's are removed."""


def _prune(name: str, keep: Path) -> None:
    """Remove all but the :data:`KEEP` newest complete entries of ``name`` (``keep`` always stays)."""
    entries = sorted((p for p in cache_dir().glob(f"{name}-*") if p.is_dir() and p != keep
                      and len(p.name) == len(keep.name) and (p / ".complete").exists()),
                     key=lambda p: (p / ".complete").stat().st_mtime, reverse=True)
    for old in entries[KEEP - 1:]:
        shutil.rmtree(old, ignore_errors=True)


def _build_into(entry: Path, build) -> None:
    """``build`` into a fresh directory, marked complete and renamed to ``entry`` whole."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}.", dir=entry.parent))
    try:
        build(tmp)
        (tmp / ".complete").write_text("")
        os.replace(tmp, entry)
    except OSError:  # built meanwhile by another process (a non-empty directory is never replaced)
        if not (entry / ".complete").exists():
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
