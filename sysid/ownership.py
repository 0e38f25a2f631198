"""What sysid wrote: the record kept inside every directory it writes, and the test for it.

Every directory written through :func:`sysid.atomic.atomic_dir` holds a record,
``.sysid-files.json``, of the files written there with their sizes and sha256
digests (above :data:`HASH_MAX`, a dataset's samples, the modification time
stands in for the digest: hashing them would cost more than the write).  A
subdirectory that holds a record of its own (a dataset inside an ``ingest``
output) is covered by its record, listed in the parent's.

A directory is sysid's own, and may be replaced, only when it holds nothing but
the files of its record, unchanged, recursively: a file the record does not
list, a file edited since, a symbolic link or a special file makes it the
user's.  An empty directory holds nothing to lose.  The stage directories of
pipelines built before the record existed are recognised by the ``outputs`` of
their ``manifest.json``.

A single file sysid writes outside such a directory (a bundle, a model.json, a
simulated log) is added to the record of the directory it lands in
(:func:`record_file`); it may be overwritten only while it is byte for byte
what sysid wrote (:func:`foreign_file`).  :func:`edits` lists what changed in a
directory since sysid wrote it (the pipeline's freshness check).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import stat
from pathlib import Path

from sysid.digest import file_sha256

RECORD = ".sysid-files.json"
"""Name of the record inside a directory sysid wrote."""

FORMAT = "sysid-files"

HASH_MAX = 16 << 20
"""Largest file recorded by its sha256 [bytes]; a larger one by its size and modification time [ns]."""


def write_record(root: str | os.PathLike) -> Path:
    """Record every file under ``root`` (size [bytes], sha256) in ``root/.sysid-files.json``.

    ``root`` is a directory the caller has just written (a temporary one, not
    yet in place); a subdirectory holding a record of its own is covered by it.
    """
    root = Path(root)
    files: dict[str, dict] = {}

    def walk(directory: Path, prefix: str) -> None:
        for entry in sorted(os.scandir(directory), key=lambda e: e.name):
            rel = prefix + entry.name
            if rel == RECORD:
                continue
            if entry.is_dir(follow_symlinks=False):
                nested = Path(entry.path) / RECORD
                if _is_regular(nested):
                    files[f"{rel}/{RECORD}"] = _describe(nested)
                else:
                    walk(Path(entry.path), rel + "/")
            elif entry.is_file(follow_symlinks=False):
                files[rel] = _describe(Path(entry.path))
            # anything else (a link) is left out: the directory is then not recognised as sysid's

    walk(root, "")
    path = root / RECORD
    if os.path.lexists(path) and not _own_record(path):  # a user's file of that name: never replaced
        raise FileExistsError(errno.EEXIST, "exists and is not a record of sysid", str(path))
    _write(path, files)  # replaces a record of single files (record_file) written there meanwhile
    return path


def record_file(path: str | os.PathLike) -> Path | None:
    """Add ``path``, a file sysid has just written, to the record of its directory.

    The record (``.sysid-files.json`` beside it) is created when missing and
    replaced atomically.  A record of that name that is not sysid's, or a
    ``path`` that is not a regular file, is left alone (``path`` then stays
    unrecorded: it will not be overwritten later).  Returns the record, or None.
    """
    path = Path(os.path.abspath(path))
    record = path.parent / RECORD
    if not _is_regular(path):
        return None
    files: dict = {}
    if os.path.lexists(record):
        if not _own_record(record):
            return None
        files = dict(_read_record(path.parent)[0] or {})
    files[path.name] = _describe(path)
    _write(record, files)
    return record


def foreign_file(path: str | os.PathLike) -> str | None:
    """Why the file ``path`` is not sysid's to overwrite, as a phrase; None when it is (or is absent).

    It is sysid's while a record of sysid (in its directory, or one of the
    directories above it that covers it) lists it with its size and sha256, and
    it still has them.

    Returns
    -------
    None, or e.g. ``"is a symbolic link"``, ``"changed since sysid wrote it"``,
    ``"has no record of being written by sysid (.sysid-files.json beside it)"``.
    """
    path = Path(os.path.abspath(path))
    present, problem = _present_as(path, stat.S_ISREG, "regular file")
    if not present or problem:
        return problem
    directory, rel = path.parent, path.name
    for _ in range(_LEVELS):
        files, _own = _read_record(directory)
        if files is not None and rel in files:
            return "changed since sysid wrote it" if _changed(path, files[rel], True) else None
        if directory.parent == directory:
            break
        directory, rel = directory.parent, f"{directory.name}/{rel}"
    return f"has no record of being written by sysid ({RECORD} beside it)"


def edits(path: str | os.PathLike) -> list[tuple[str, str]]:
    """Files sysid recorded writing under the directory ``path`` that are no longer as it wrote them.

    Returns
    -------
    list of (path relative to ``path``, what happened): ``"changed since sysid wrote it"``,
    ``"replaced by a symbolic link"``, ``"replaced by something that is not a regular file"``
    or ``"deleted"``; empty when all are intact, or when ``path`` holds no record.
    Files the record does not list are not edits (:func:`foreign` names them).
    """
    path = Path(path)
    try:
        if not stat.S_ISDIR(os.lstat(path).st_mode):
            return []
    except OSError:
        return []
    record, _own = _read_record(path)
    out: list[tuple[str, str]] = []
    for rel, expected in sorted((record or {}).items()):
        p = path / rel
        try:
            mode = os.lstat(p).st_mode
        except (FileNotFoundError, NotADirectoryError):
            out.append((rel, "deleted"))
            continue
        if stat.S_ISLNK(mode):
            out.append((rel, "replaced by a symbolic link"))
        elif not stat.S_ISREG(mode):
            out.append((rel, "replaced by something that is not a regular file"))
        elif _changed(p, expected, True):
            out.append((rel, "changed since sysid wrote it"))
        elif rel.endswith("/" + RECORD):
            sub = rel[: -len(RECORD)]
            out += [(sub + r, what) for r, what in edits(p.parent)]
    return out


def foreign(path: str | os.PathLike, *, content: bool = True) -> str | None:
    """What in ``path`` sysid did not write, as a phrase; None when everything there is sysid's.

    Parameters
    ----------
    path : directory to test (not followed if it is a symbolic link)
    content : bool, also compare each file's sha256 with the record (else names and sizes only)

    Returns
    -------
    None, or e.g. ``"holds notes.txt, which sysid did not write"``,
    ``"is a symbolic link"``, ``"holds model.json, changed since sysid wrote it"``.
    """
    path = Path(path)
    present, problem = _present_as(path, stat.S_ISDIR, "directory")
    if not present or problem:
        return problem
    return _foreign_dir(path, "", content)


def _present_as(path: Path, is_kind, kind: str) -> tuple[bool, str | None]:
    """``(exists, problem)``: whether ``path`` exists (not following a link), and why it is not a
    ``kind`` (``is_kind`` tests its mode) -- a symbolic link never is."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return False, None
    if stat.S_ISLNK(mode):
        return True, "is a symbolic link"
    return True, (None if is_kind(mode) else f"is not a {kind}")


def _foreign_dir(root: Path, shown: str, content: bool) -> str | None:
    """``root`` against its own record; ``shown`` is its path in messages (relative to the tested directory)."""
    if not any(os.scandir(root)):
        return None
    record, own = _read_record(root)
    if record is None:
        if shown:
            return f"holds {shown.rstrip('/')}, which has no record of the files sysid wrote ({RECORD})"
        return f"holds no record of the files sysid wrote ({RECORD}; not sysid's output, or an older version's)"
    return _walk(root, root, "", record, own, shown, content)


def _walk(root: Path, directory: Path, prefix: str, record: dict, own: str, shown: str,
          content: bool) -> str | None:
    for entry in sorted(os.scandir(directory), key=lambda e: e.name):
        rel = prefix + entry.name
        if rel == own:
            continue
        name = shown + rel
        if entry.is_symlink():
            return f"holds {name}, a symbolic link"
        if entry.is_dir(follow_symlinks=False):
            nested = f"{rel}/{RECORD}"
            if nested in record and _is_regular(Path(entry.path) / RECORD):
                why = _file(root / nested, record[nested], shown + nested, content)
                why = why or _foreign_dir(Path(entry.path), name + "/", content)
            else:
                why = _walk(root, Path(entry.path), rel + "/", record, own, shown, content)
            if why:
                return why
        elif entry.is_file(follow_symlinks=False):
            if rel not in record:
                return f"holds {name}, which sysid did not write"
            why = _file(Path(entry.path), record[rel], name, content)
            if why:
                return why
        else:
            return f"holds {name}, which is not a regular file"
    return None


def _file(path: Path, expected: dict, name: str, content: bool) -> str | None:
    return f"holds {name}, changed since sysid wrote it" if _changed(path, expected, content) else None


def _changed(path: Path, expected: dict, content: bool) -> bool:
    st = os.lstat(path)
    return (expected.get("size", st.st_size) != st.st_size
            or expected.get("mtime_ns", st.st_mtime_ns) != st.st_mtime_ns
            or (content and "sha256" in expected and file_sha256(path) != expected["sha256"]))


_LEVELS = 4
"""Directories :func:`foreign_file` looks up for a record covering a file (``identify/model/model.json``)."""


def _own_record(path: Path) -> bool:
    """Whether ``path`` is a record sysid wrote (a regular file in its format)."""
    if not _is_regular(path) or os.lstat(path).st_size > 64 << 20:
        return False
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("format") == FORMAT and isinstance(doc.get("files"), dict)


def _write(path: Path, files: dict) -> None:
    """The record, atomically (a temporary beside it, renamed over it); never through a link."""
    import tempfile

    text = json.dumps({"format": FORMAT, "files": files}, indent=1, sort_keys=True) + "\n"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        if os.path.islink(path):
            raise FileExistsError(errno.EEXIST, "is a symbolic link", str(path))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _read_record(root: Path) -> tuple[dict | None, str]:
    """``({relative path: {size, sha256}}, name of the record file)``, or ``(None, '')``."""
    for name in (RECORD, "manifest.json"):
        path = root / name
        if not _is_regular(path) or os.lstat(path).st_size > 64 << 20:
            continue
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if not isinstance(doc, dict):
            continue
        if name == RECORD and doc.get("format") == FORMAT and isinstance(doc.get("files"), dict):
            files = doc["files"]
        elif name == "manifest.json" and {"stage", "task"} <= set(doc) and isinstance(doc.get("outputs"), dict):
            files = {k: {"sha256": v} for k, v in doc["outputs"].items()}  # a pipeline stage of an older version
        else:
            continue
        if all(isinstance(v, dict) and ("sha256" in v or "mtime_ns" in v) for v in files.values()):
            return files, name
    return None, ""


def _describe(path: Path) -> dict:
    st = os.lstat(path)
    if st.st_size > HASH_MAX:
        return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}
    return {"size": st.st_size, "sha256": file_sha256(path)}


def _is_regular(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


__all__ = ["HASH_MAX", "RECORD", "edits", "foreign", "foreign_file", "record_file", "write_record"]
