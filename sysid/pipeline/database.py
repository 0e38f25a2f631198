"""doit's dependency database as ``sysid run`` keeps it: JSON, saved atomically, never through a link.

doit's own JSON backend rewrites ``.doit.json`` in place (a kill mid-write
leaves half a file) and follows a symbolic link there into whatever file it
points at.  This backend writes a temporary beside it and renames it over the
database (:func:`sysid.atomic.atomic_file`), which refuses a link.  The engine
names it in doit's configuration; nothing here runs at import time.
"""

from __future__ import annotations

from doit.dependency import JsonDB

from sysid.atomic import atomic_file


class AtomicJsonDB(JsonDB):
    """doit's :class:`~doit.dependency.JsonDB`, dumped atomically and never through a symbolic link."""

    desc = "JSON file, replaced atomically (sysid)"

    def dump(self):
        with atomic_file(self.name) as fh:
            fh.write(self.codec.encode(self._db))


__all__ = ["AtomicJsonDB"]
