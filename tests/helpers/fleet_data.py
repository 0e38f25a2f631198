"""One simulated fleet per test run, shared by the fleet tests (tests/sysid/fleet, the [fleet] pipeline,
the fleet benchmark's smoke run).

:func:`shared_fleet` writes :data:`FLEET` (4 vehicles x 3 flights of 3 steps, veh-03 with the degraded
motor: :mod:`sysid.sim.fleet`) once per run: about 9 s of CPU, which each of those files used to spend on
a fleet of its own.  Flight ``f`` of vehicle ``v`` is seeded from ``(seed, v, f)``, so the first two flights
of each vehicle are bit for bit the flights of a 4 x 2 fleet.  :func:`once` is the mechanism: an entry
under the directory every pytest-xdist worker of the run shares (the run's base temporary directory; the
session's own without xdist), built by the first worker that asks, under a file lock, while the others
wait and then read it.  Nothing outlives the run's temporary directory.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .locks import locked

FLEET = {"vehicles": 4, "flights": 3, "steps": 3}
"""The shared fleet: the smallest with an outlier among enough vehicles (fleet statistics), and three
flights a vehicle (two to train on, one held out; the cluster tests' 2-versus-3-flight traffic)."""


def shared_dir(tmp_path_factory) -> Path:
    """The directory all xdist workers of this run share (their base temporaries' parent), or the
    session's base temporary directory without xdist."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def once(tmp_path_factory, name: str, build) -> Path:
    """``shared_dir/name``, made by ``build(directory)`` the first time any worker of the run asks.

    ``build`` fills a fresh, empty directory at its final path (a build may record absolute paths, as
    a pipeline's does); a marker written after it returns tells the other workers it is complete.  A
    build that raised is removed and made again by the next caller."""
    entry = shared_dir(tmp_path_factory) / name
    done = entry.parent / f".{name}.complete"
    if not done.exists():
        with locked(entry.parent / f".{name}.lock"):
            if not done.exists():
                if entry.exists():
                    shutil.rmtree(entry)
                entry.mkdir()
                build(entry)
                done.write_text("")
    return entry


def shared_fleet(tmp_path_factory) -> tuple[Path, dict]:
    """The run's fleet (:data:`FLEET`): its directory (``<vehicle>/flight-NN.mcap``) and its manifest."""
    import json

    from sysid.sim.fleet import write_fleet

    out = once(tmp_path_factory, "fleet-4x3", lambda d: write_fleet(d, **FLEET, quiet=True))
    return out, json.loads((out / "fleet-manifest.json").read_text())


def logs_by_vehicle(fleet: Path, flights: int | None = None) -> dict[str, list[str]]:
    """{vehicle id (from each log's metadata): its first ``flights`` log paths (all by default)}."""
    from sysid.sim.fleet import read_vehicle_id

    by: dict[str, list[str]] = {}
    for path in sorted(Path(fleet).glob("*/flight-*.mcap")):
        by.setdefault(read_vehicle_id(path), []).append(str(path))
    return {v: p[:flights] for v, p in by.items()}


_segments: dict = {}


def read_once(source, inputs=("position",)):
    """A ``load`` for merged fits (:mod:`sysid.identification.merged`) that ingests each log once per
    process: in the test process, and on each Dask worker it is sent to (by reference: workers import
    this module).  For the tests whose claims are about the merges, not the reading; the tests of the
    reading on the workers (a worker killed mid-read, a bad log named, the pipeline on a cluster) run
    with the library's own ``load``."""
    from sysid.identification.merged import load_segments

    key = (str(source), tuple(inputs))
    if key not in _segments:
        _segments[key] = load_segments(source, inputs)
    return _segments[key]
