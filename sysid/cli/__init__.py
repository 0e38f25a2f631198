"""The ``sysid`` command line.

Each subcommand lives in its own module of this package, named after it
(``export_c`` is ``export-c``), and exposes ``register(subparsers)``, which adds
its parser and sets ``func=run`` (a callable taking the parsed arguments and
returning an exit code); a command line naming one is parsed by its parser alone.
Bad input (:class:`sysid.errors.InputError`) becomes one line on stderr and exit
code 2, and so does an operating-system refusal (permissions, a full disk,
a file-size limit, a symbolic link loop); anything else is an internal error: one
line and exit code 1, with the traceback when ``SYSID_TRACEBACK=1``.  A warning
that reaches the command line (a library's) is one line too, ``sysid CMD: warning: ...``.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import functools
import importlib
import os
import pkgutil
import re
import sys
import traceback
import warnings
from pathlib import Path

from sysid import __version__
from sysid.errors import InputError
from sysid.threads import THREAD_VARIABLES, blas_limit, configured  # noqa: F401  (THREAD_VARIABLES: re-exported)


@contextlib.contextmanager
def _blas_threads():
    """One BLAS thread per command unless the environment says otherwise
    (:data:`sysid.threads.THREAD_VARIABLES`: ``SYSID_BLAS_THREADS=N``, or the user's own OpenBLAS /
    OpenMP / MKL setting, left in force).

    The matrices here are small (6 x 6 to a few hundred columns): a threaded OpenBLAS spends its
    time waking and spinning threads, worst on a shared machine (the test suite: 152 s with the
    default threads, 12 s with one; issue 28).  An identification of a long log takes every idle core
    inside this limit (:func:`sysid.threads.blas_threads_for`).  Dask workers are processes of
    their own."""
    n = configured()
    with blas_limit(1 if n is None else (n or None)):
        yield


@functools.lru_cache(maxsize=None)
def commands() -> tuple[str, ...]:
    """The subcommands' names: one module of this package each (``export_c`` is ``export-c``)."""
    modules = sorted(info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_"))
    return tuple(name.replace("_", "-") for name in modules)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``sysid`` parser with every subcommand, or with ``command``'s alone (what :func:`main`
    parses a known command with: the same parser for it, without building a dozen others' options,
    16 ms a call)."""
    parser = argparse.ArgumentParser(
        prog="sysid",
        description="Identify a quadrotor model from mocap logs, certify a geofence, bundle an ERG.",
    )
    parser.add_argument("--version", action="version", version=f"sysid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in commands() if command is None else [command]:
        importlib.import_module(f"{__name__}.{name.replace('-', '_')}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # a known command first: its parser alone; anything else (help, --version, a typo) sees them all
    parser = build_parser(argv[0] if argv and argv[0] in commands() else None)
    args, extra = parser.parse_known_args(argv)
    spill = getattr(args, "extra_positionals", None)
    if extra and spill and not any(e.startswith("-") for e in extra):
        # argparse gives a '*' positional only the words before the first option;
        # commands that allow it collect the words after it too (`sysid run P --force identify`)
        setattr(args, spill, list(getattr(args, spill)) + extra)
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        with _one_line_warnings(args.command), _blas_threads():
            return int(args.func(args) or 0)
    except InputError as exc:
        print(f"sysid {args.command}: error: {_one_line(_as_flag(exc, args))}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`, which stopped reading
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print(f"sysid {args.command}: interrupted", file=sys.stderr)
        return 130
    except OSError as exc:  # the machine refused: permissions, a full disk, a vanished file
        where = exc.filename or getattr(args, "out", None) or "output"
        why = "symbolic link loop" if exc.errno == errno.ELOOP else (exc.strerror or exc)
        print(f"sysid {args.command}: error: {where}: {why}", file=sys.stderr)
        return 2
    except Exception as exc:  # a bug of ours: one line, the traceback on request
        loop = _SYMLINK_LOOP.match(str(exc)) if isinstance(exc, RuntimeError) else None
        if loop:  # pathlib (Python < 3.13) raises RuntimeError on a loop
            print(f"sysid {args.command}: error: {loop.group(1)}: symbolic link loop", file=sys.stderr)
            return 2
        if os.environ.get("SYSID_TRACEBACK"):
            traceback.print_exc()
        print(f"sysid {args.command}: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
              f"(a bug; SYSID_TRACEBACK=1 shows the traceback)", file=sys.stderr)
        return 1


_SYMLINK_LOOP = re.compile(r"^Symlink loop from '(.*)'$")


@contextlib.contextmanager
def _one_line_warnings(command: str):
    """Print each warning as one line naming where it came from, not Python's two."""
    def show(message, category, filename, lineno, file=None, line=None):
        where = Path(filename)
        short = "/".join(where.parts[-2:])
        print(f"sysid {command}: warning: {category.__name__}: {_one_line(str(message))} ({short}:{lineno})",
              file=sys.stderr if file is None else file)

    with warnings.catch_warnings():
        warnings.showwarning = show
        yield


def _as_flag(exc: InputError, args) -> str:
    """A library error naming an option (``max_lag``) names the flag the user typed (``--max-lag``)."""
    from sysid.options import flags

    return exc.rendered(flags(getattr(args, "options", None)))


def _one_line(text: str) -> str:
    """Messages stay one line, whatever a library put in them."""
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
