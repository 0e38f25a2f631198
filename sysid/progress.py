"""Progress reporting for long work: a bar on a terminal, plain log lines otherwise.

    with Progress(total=len(runs), label="safety study") as bar:
        for run in runs:
            ...
            bar.advance()

On a terminal (``stream.isatty()``) the bar redraws in place at most every
0.1 s; elsewhere (CI, pipes, log files) one line is written per 10 % of the
work, so logs stay readable.  ``quiet=True`` silences it.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from typing import TextIO


@dataclass
class Progress:
    """Counts ``advance()`` calls towards ``total`` and reports them on ``stream``."""

    total: int
    label: str = ""
    stream: TextIO = field(default_factory=lambda: sys.stderr)
    quiet: bool = False
    width: int = 30
    done: int = 0
    _last_draw: float = 0.0
    _last_decile: int = -1
    _t0: float = field(default_factory=time.perf_counter)

    def __enter__(self) -> "Progress":
        self._draw(force=True)
        return self

    def __exit__(self, *exc) -> None:
        self._draw(force=True)
        if self._tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()

    @property
    def _tty(self) -> bool:
        return bool(getattr(self.stream, "isatty", lambda: False)())

    def advance(self, n: int = 1) -> None:
        """Record ``n`` more units of work done."""
        self.done = min(self.total, self.done + n)
        self._draw()

    def _draw(self, force: bool = False) -> None:
        if self.quiet or self.total <= 0:
            return
        frac = self.done / self.total
        elapsed = time.perf_counter() - self._t0
        if self._tty:
            now = time.perf_counter()
            if not force and now - self._last_draw < 0.1:
                return
            self._last_draw = now
            filled = int(round(frac * self.width))
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r{self.label} [{bar}] {self.done}/{self.total} {elapsed:5.1f} s")
        else:
            decile = int(frac * 10)
            if decile == self._last_decile:
                return
            self._last_decile = decile
            self.stream.write(f"{self.label}: {self.done}/{self.total} ({100 * frac:.0f} %) {elapsed:.1f} s\n")
        self.stream.flush()
