"""``sysid simulate``: fly a named scenario on the simulator and write it as a log.

An existing output (the log, a Motive export's side reference, the ``--truth``
file) is refused without ``--force``.  ``--force`` recomputes sysid's own
output, it never overwrites anything else: a file only while the record beside
it lists it as written by sysid, byte for byte (:func:`sysid.ownership.foreign_file`;
every file written here is added to that record), a bag2 directory only when
it is an earlier bag of sysid, unchanged (:func:`sysid.ownership.foreign`).  A
symbolic link is never written through or replaced, and ``--truth`` may not be
one of the log's own paths.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from sysid.errors import InputError
from sysid.data.logs import registry
from sysid.ownership import record_file


def register(sub) -> None:
    from sysid.sim.scenarios import SCENARIOS

    p = sub.add_parser(
        "simulate",
        help="simulate a flight of a named scenario (steps, hover, Crazyflie-style inputs) and write it as a log",
        description="Fly a named scenario on the quadrotor simulator (mocap noise, attitude lag) "
        "and write the flight in one of the log formats the pipeline reads.",
    )
    p.add_argument("--out", required=True, help="output log file (a directory for bag2)")
    p.add_argument("--format", choices=sorted(registry.FORMATS), default=None,
                   help="log format (default: from the suffix; .mcap -> mcap, .bag -> bag1, .csv -> csv, "
                        ".ulg -> ulog)")
    p.add_argument("--seed", type=int, default=0, help="random seed (mocap noise, random programs)")
    p.add_argument("--scenario", choices=sorted(SCENARIOS), default="paper-steps", help="what to fly")
    p.add_argument("--truth", default=None, help="also write the ground truth arrays to this .npz file")
    p.add_argument("--force", action="store_true",
                   help="overwrite an existing output that sysid wrote, unchanged since (never another file)")
    p.set_defaults(func=run)


_SUFFIX = {".mcap": "mcap", ".bag": "bag1", ".csv": "csv", ".ulg": "ulog"}


def run(args) -> int:
    from sysid.sim.scenarios import simulate_scenario

    out = Path(args.out)
    fmt = args.format or _SUFFIX.get(out.suffix.lower())
    if fmt is None:
        raise InputError(str(out), f"cannot tell the format from the suffix; pass --format {'|'.join(registry.FORMATS)}")
    check_targets(out, fmt, Path(args.truth) if args.truth else None, force=args.force)
    flight = simulate_scenario(args.scenario, seed=args.seed)
    registry.module(fmt).write(flight, out)
    for path in log_files(out, fmt):
        record_file(path)  # sysid's own: --force may recompute it
    if args.truth:
        write_truth(flight, Path(args.truth))
        record_file(Path(args.truth))
    print(f"wrote {out} ({fmt}, scenario {args.scenario}, seed {args.seed}, "
          f"{flight.n_samples} frames, {(flight.t_ns[-1] - flight.t_ns[0]) / 1e9:.1f} s)")
    return 0


def check_targets(out: Path, fmt: str, truth: Path | None, *, force: bool) -> None:
    """Refuse, before anything is simulated, an output that would lose or write through what is not sysid's."""
    from sysid.outputs import unusable
    from sysid.ownership import foreign, foreign_file

    logs = [out, *log_files(out, fmt)[1:]]
    if truth is not None and any(_same_or_inside(truth, log) for log in logs):
        raise InputError(str(truth), f"--truth is a path of the log itself ({out}); choose another file")
    for path in logs + ([truth] if truth is not None else []):
        why = unusable(path, "simulate", "--truth" if path is truth else "--out")
        if why:
            raise InputError(str(path), why)
        if path.is_symlink():
            raise InputError(str(path), "is a symbolic link; sysid simulate neither writes through nor replaces one")
        if not path.exists():
            continue
        if not force:
            raise InputError(str(path), "exists already; pass --force to overwrite it")
        if fmt == "bag2" and path is out:
            why = foreign(path)
            if why is None and path.is_dir() and any(path.iterdir()) and not (path / "metadata.yaml").is_file():
                why = "holds no metadata.yaml"
            if why:
                raise InputError(str(path), f"exists and is not a bag that sysid simulate wrote (it {why}); "
                                            f"--force replaces only sysid's own output")
        elif path.is_dir():
            raise InputError(str(path), "is a directory; sysid simulate writes a file there")
        else:
            why = foreign_file(path)
            if why:
                raise InputError(str(path), f"exists and {_own_phrase(why)}; --force recomputes only sysid's own "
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
    if fmt == "motive-csv":
        return [out, registry.module(fmt).reference_path(out)]
    return [out]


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
