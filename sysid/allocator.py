"""How the C heap serves a long record: reused, not faulted in afresh, and handed back at the end.

Ingesting a long log allocates many buffers of about a chunk (decompressed MCAP
chunks, message rows, per-block temporaries; 0.1-2 MB) between a few large
arrays (the streams and the dataset; 8-32 MB).  glibc's defaults serve the
chunk-sized buffers with ``mmap`` or give them back to the system as soon as
they are freed, so every one is faulted in again page by page -- on a virtual
machine a page fault costs microseconds, and the 1,000,000-message benchmark
took about 100,000 of them (a third of its time).

:func:`tune` sets two glibc ``mallopt`` parameters for the process (once):

``M_MMAP_THRESHOLD`` 4 MB    smaller buffers come from the heap and are reused there;
                             the large arrays are still mapped on their own and
                             returned to the system when freed
``M_TRIM_THRESHOLD`` 64 MB   the heap keeps up to that much freed memory for reuse

and :func:`release` (``malloc_trim``) hands the heap's free memory back where a
stage ends.  Elsewhere than glibc both do nothing.  Measured in
``benchmarks/bench_ingest.py`` (see its results).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

MMAP_THRESHOLD = 4 << 20
"""Allocations at least this large are mapped on their own [bytes]."""
TRIM_THRESHOLD = 64 << 20
"""Freed heap memory kept for reuse before glibc trims the heap by itself [bytes]."""

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's malloc.h


@functools.lru_cache(maxsize=1)
def _libc():
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.mallopt, libc.malloc_trim  # glibc only
        return libc
    except (OSError, AttributeError):
        return None


@functools.lru_cache(maxsize=1)
def tune() -> bool:
    """Set the heap's thresholds (see the module docstring) once; True where it could (glibc)."""
    libc = _libc()
    if libc is None:
        return False
    mapped = bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))
    return bool(libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD)) and mapped


def release() -> None:
    """Give the heap's free memory back to the operating system (glibc ``malloc_trim``)."""
    libc = _libc()
    if libc is not None:
        libc.malloc_trim(0)
