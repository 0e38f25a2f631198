"""Reading the project's JSON artifacts with bounded size and depth.

Every artifact the pipeline reads back (dataset.json, model.json,
certificates.json, metrics.json, manifests) goes through :func:`read_json`, so
a hostile file (gigabytes, ``[[[[...]]]]`` nested until the parser recurses
out of stack, a named pipe that would block the read) becomes one
:class:`~sysid.errors.InputError` line, not a traceback, a hang or an exhausted
machine.
"""

from __future__ import annotations

import json
from pathlib import Path

from sysid.errors import InputError
from sysid.inputs import check_input

MAX_BYTES = 256 << 20
"""Largest JSON artifact read [bytes] (a 1e6-sample model's singular values fit many times over)."""

MAX_DEPTH = 32
"""Deepest nesting of arrays/objects accepted (the artifacts nest at most about 8 deep)."""


def depth(doc, limit: int = MAX_DEPTH) -> int:
    """Nesting depth of a parsed JSON value, counted without recursion (stops past ``limit``)."""
    deepest, stack = 0, [(doc, 1)]
    while stack:
        node, d = stack.pop()
        if isinstance(node, (list, dict)):
            deepest = max(deepest, d)
            if deepest > limit:
                return deepest
            stack.extend((child, d + 1) for child in (node.values() if isinstance(node, dict) else node))
    return deepest


def loads(text: str, source, error: type[InputError] = InputError, what: str = "JSON", **kwargs):
    """Parse ``text``; non-JSON, too deep or recursive input raises ``error(source, ...)``."""
    try:
        doc = json.loads(text, **kwargs)
    except RecursionError:
        raise error(str(source), f"not a usable {what}: nested deeper than {MAX_DEPTH} levels") from None
    except ValueError as exc:
        raise error(str(source), f"not valid JSON: {exc}") from None
    if depth(doc) > MAX_DEPTH:
        raise error(str(source), f"not a usable {what}: nested deeper than {MAX_DEPTH} levels")
    return doc


def read_json(path, error: type[InputError] = InputError, what: str = "JSON", max_bytes: int = MAX_BYTES, **kwargs):
    """Read and parse a JSON file with bounded size and depth.

    Parameters
    ----------
    path : path of the file
    error : InputError subclass raised, naming ``path``
    what : str, what the file should be (for the message), e.g. ``"model.json"``
    max_bytes : int, largest size accepted [bytes]
    **kwargs : passed to :func:`json.loads` (e.g. ``object_pairs_hook``)
    """
    path = Path(path)
    check_input(path, error)  # a FIFO or a device is never opened; a link loop is named
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise error(str(path), f"{size} bytes is too large for a {what} (at most {max_bytes})")
        text = path.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise error(str(path), "no such file") from None
    except IsADirectoryError:
        raise error(str(path), f"is a directory, expected a {what} file") from None
    except UnicodeDecodeError as exc:
        raise error(str(path), f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise error(str(path), f"cannot read: {exc.strerror or exc}") from None
    return loads(text, path, error, what, **kwargs)


__all__ = ["read_json", "loads", "depth", "MAX_BYTES", "MAX_DEPTH"]
