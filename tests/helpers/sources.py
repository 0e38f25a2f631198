"""The project's Python sources, parsed and walked once per test process: the static tests
(tests/test_layering.py, tests/test_no_flags_in_library.py, tests/sysid/test_progress.py) read
the same files, and each parse and walk of the library cost about 1.5 s.  The trees are shared:
read them, never change them."""

from __future__ import annotations

import ast
import functools
from pathlib import Path


def walked(path) -> tuple[ast.AST, ...]:
    """Every node of the syntax tree of ``path``, in :func:`ast.walk` order (parsed again if the file
    changed)."""
    path = Path(path).resolve()
    return _walked(path, path.stat().st_mtime_ns)


@functools.lru_cache(maxsize=None)
def _walked(path: Path, mtime_ns: int) -> tuple[ast.AST, ...]:
    return tuple(ast.walk(ast.parse(path.read_text(), filename=str(path))))
