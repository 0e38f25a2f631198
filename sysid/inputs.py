"""What a stage may read: every input path is looked at with ``os.stat`` before anything opens it.

A named pipe (FIFO) blocks its reader until something writes into it, a device such
as ``/dev/zero`` never ends, and a symbolic link loop or a dangling link names
nothing: each is refused with one line naming the path, before it is opened (an
input is a regular file, or a directory where the stage reads one).  A path that
does not exist is left to the reader, which says what it expected there.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from sysid.errors import InputError


def special(mode: int) -> str | None:
    """What a file of ``mode`` (``st_mode``) is when it is neither a regular file nor a directory."""
    if stat.S_ISREG(mode) or stat.S_ISDIR(mode):
        return None
    if stat.S_ISFIFO(mode):
        return "a named pipe (FIFO)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a special file"


def problem(path) -> str | None:
    """Why ``path`` cannot be read as an input, found without opening it; None when it may be read
    (a regular file or a directory) or when it does not exist (the reader says so)."""
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            return "symbolic link loop"
        if exc.errno in (errno.ENOENT, errno.ENOTDIR) and os.path.islink(path):
            return f"is a dangling symbolic link (to {os.readlink(path)}, which does not exist)"
        return None
    kind = special(st.st_mode)
    if kind:
        return f"is {kind}, not a regular file; sysid reads only regular files (opening it could wait forever)"
    return None


def check_input(path, error: type[InputError] = InputError) -> Path:
    """Refuse an input that is a FIFO, a device, a socket, a symbolic link loop or a dangling link.

    Parameters
    ----------
    path : the input path as given
    error : InputError subclass raised, naming ``path``

    Returns
    -------
    Path, ``path`` (unchanged)
    """
    why = problem(path)
    if why:
        raise error(str(path), why)
    return Path(path)


__all__ = ["check_input", "problem", "special"]
