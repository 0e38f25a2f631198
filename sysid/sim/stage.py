"""The simulate stage: fly a named scenario on the simulator and write it as a log (``sysid simulate``,
:func:`sysid.simulate`).

An existing output (the log, a Motive export's side reference, the ``truth``
file) is refused without ``force``.  ``force`` recomputes sysid's own
output, it never overwrites anything else: a file only while the record beside
it lists it as written by sysid, byte for byte (:func:`sysid.ownership.foreign_file`;
every file written here is added to that record), a bag2 directory only when
it is an earlier bag of sysid, unchanged (:func:`sysid.ownership.foreign`).  A
symbolic link is never written through or replaced, and ``truth`` may not be
one of the log's own paths.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysid.data import writers
from sysid.data.logs import registry
from sysid.errors import InputError, opt
from sysid.options import Options, boolean, integer, number, option, optional
from sysid.ownership import record_file
from sysid.sim.scenarios import SCENARIOS


def _scenario(value):
    if value not in SCENARIOS:
        raise ValueError(f"must be one of {', '.join(sorted(SCENARIOS))}, got {value!r}")
    return value


def _format(value):
    if value not in registry.FORMATS:
        raise ValueError(f"must be one of {', '.join(sorted(registry.FORMATS))}, got {value!r}")
    return value


@dataclass(frozen=True)
class SimulateOptions(Options):
    """Options of ``sysid simulate`` (the flags and the keywords of :func:`sysid.simulate`)."""

    stage = "simulate"
    format: str | None = option(None, f"log format: {', '.join(sorted(registry.FORMATS))} (default: from the "
                                      "suffix; .mcap -> mcap, .bag -> bag1, .csv -> csv, .ulg -> ulog, "
                                      ".bin -> dataflash, .c3d -> c3d)",
                                convert=optional(_format), metavar="FORMAT")
    seed: int = option(0, "random seed (mocap noise, random programs)", convert=integer(), metavar="N")
    scenario: str = option("paper-steps", f"what to fly: {', '.join(sorted(SCENARIOS))}", convert=_scenario,
                           metavar="NAME")
    duration: float | None = option(None, "flight length [s] (default: the scenario's own; a shorter flight ends "
                                          "early, a longer one holds the last setpoint)",
                                    convert=optional(number(0.0, strict_min=True)), metavar="S")
    truth: str | None = option(None, "also write the ground truth arrays to this .npz file",
                               convert=optional(str), metavar="NPZ", kind="path")
    force: bool = option(False, "overwrite an existing output that sysid wrote, unchanged since (never another "
                                "file)", convert=boolean)


def run(out, options: SimulateOptions | None = None):
    """Simulate ``options.scenario`` and write it to ``out``; returns ``(flight, format)``."""
    from sysid.sim.scenarios import simulate_scenario

    options = (options or SimulateOptions()).validated()
    out = Path(out)
    fmt = options.format or _SUFFIX.get(out.suffix.lower())
    if fmt is None:
        raise InputError(str(out), f"cannot tell the format from the suffix; pass {opt('format', '|'.join(registry.FORMATS))}")
    truth = Path(options.truth) if options.truth else None
    check_targets(out, fmt, truth, force=options.force)
    length = {} if options.duration is None else {"duration": options.duration}
    flight = simulate_scenario(options.scenario, seed=options.seed, **length)
    writers.write(fmt, flight, out)
    for path in log_files(out, fmt):
        record_file(path)  # sysid's own: force may recompute it
    if truth is not None:
        write_truth(flight, truth)
        record_file(truth)
    return flight, fmt


_SUFFIX = {".mcap": "mcap", ".bag": "bag1", ".csv": "csv", ".ulg": "ulog", ".bin": "dataflash", ".c3d": "c3d"}


def check_targets(out: Path, fmt: str, truth: Path | None, *, force: bool) -> None:
    """Refuse, before anything is simulated, an output that would lose or write through what is not sysid's."""
    from sysid.outputs import unusable
    from sysid.ownership import foreign, foreign_file

    logs = [out, *log_files(out, fmt)[1:]]
    if truth is not None and any(_same_or_inside(truth, log) for log in logs):
        raise InputError(str(truth), f"{opt('truth')} is a path of the log itself ({out}); choose another file")
    for path in logs + ([truth] if truth is not None else []):
        why = unusable(path, "simulate", "truth" if path is truth else "out")
        if why:
            raise InputError(str(path), why)
        if path.is_symlink():
            raise InputError(str(path), "is a symbolic link; sysid simulate neither writes through nor replaces one")
        if not path.exists():
            continue
        if not force:
            raise InputError(str(path), f"exists already; pass {opt('force', True)} to overwrite it")
        if fmt == "bag2" and path is out:
            why = foreign(path)
            if why is None and path.is_dir() and any(path.iterdir()) and not (path / "metadata.yaml").is_file():
                why = "holds no metadata.yaml"
            if why:
                raise InputError(str(path), f"exists and is not a bag that sysid simulate wrote (it {why}); "
                                            f"{opt('force')} replaces only sysid's own output")
        elif path.is_dir():
            raise InputError(str(path), "is a directory; sysid simulate writes a file there")
        else:
            why = foreign_file(path)
            if why:
                raise InputError(str(path), f"exists and {_own_phrase(why)}; {opt('force')} recomputes only sysid's own "
                                            f"output, it never overwrites another file: move it away or choose "
                                            f"another path")


def _own_phrase(why: str) -> str:
    if why.startswith("changed"):
        return "was written by sysid but has been edited since"
    if why.startswith("has no record"):
        return f"was not written by sysid (it {why})"
    return why


def log_files(out: Path, fmt: str) -> list[Path]:
    """The single files a log of ``fmt`` at ``out`` consists of (none for a bag2 directory)."""
    if fmt == "bag2":
        return []
    side = getattr(registry.module(fmt), "reference_path", None)  # a format recording no reference: its side file
    return [out] if side is None else [out, side(out)]


def _same_or_inside(path: Path, other: Path) -> bool:
    p, o = Path(os.path.abspath(path)), Path(os.path.abspath(other))
    return p == o or o in p.parents or p.resolve() == o.resolve() or o.resolve() in p.resolve().parents


def write_truth(flight, path: Path) -> None:
    """Ground truth of ``flight`` as .npz (t_ns, position, velocity, quaternion, reference, meta)."""
    from sysid.atomic import atomic_file

    with atomic_file(path, "wb") as fh:
        np.savez(
            fh,
            t_ns=flight.t_ns,
            position=flight.truth_position,
            velocity=flight.truth_velocity,
            quaternion=flight.truth_quaternion,
            reference=flight.truth_reference,
            meta=np.array(json.dumps(flight.meta, sort_keys=True)),
        )
