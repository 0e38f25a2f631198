"""Flight-side Explicit Reference Governor runtime (depends on numpy only)."""

from .governor import Governor
