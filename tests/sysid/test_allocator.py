"""The heap policy of long ingests (sysid.allocator): set once where glibc is, harmless elsewhere."""

from __future__ import annotations

import platform
import subprocess
import sys

from sysid import allocator


def test_tune_sets_the_thresholds_once_on_glibc_and_release_runs():
    code = (
        "from sysid import allocator\n"
        "first = allocator.tune()\n"
        "print(first, allocator.tune() is first)\n"
        "allocator.release()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    glibc = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
    assert out == [str(glibc), "True"]


def test_thresholds_keep_chunk_sized_buffers_on_the_heap():
    # a decompressed MCAP chunk (1 MiB) is below the mapping threshold; the dataset arrays
    # of a long record (8-32 MB) are above it and still go back to the system when freed
    assert allocator.MMAP_THRESHOLD > 1 << 20
    assert allocator.MMAP_THRESHOLD < 8 << 20 <= allocator.TRIM_THRESHOLD
