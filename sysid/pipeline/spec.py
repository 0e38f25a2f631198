"""The pipeline file (TOML): inputs, stage parameters, geofences.

Example (``pipelines/paper.toml``)::

    name = "paper"
    description = "the seed paper's model-and-validate workflow"
    build_dir = "../build"   # artifacts in ../build/paper (default: build/ next to this file)

    [inputs]
    logs = [{ path = "../data/flight-01.mcap" }, { path = "../data/flight-*.bag", frame = "enu" },
            { path = "../data/new-flight.mcap", role = "validate" }]   # validate only: an unseen flight

    [ingest]        # options of `sysid ingest` (rate, time_source, velocity, ...)
    [identify]      # order (int total, "auto" or {x = 3, y = 3, z = 2}), structure, weight, holdout,
                    # dc_gain_identity, inputs (["position", "velocity"]), delay ("auto" or samples)
    [validate]      # on_training, max_lag, confidence
    [bundle]        # kappa, eta, zeta, delta, rate
    [scenarios]     # seed, plant, circulation, speed

    [[geofence]]    # one synthesize -> bundle -> scenario chain per geofence
    name = "paper-1"
    file = "geofences/paper-1.toml"
    objective = "trace"
    scenario = "paper-1"

Paths are relative to the pipeline file, the build directory among them
(``build_dir``, default ``build``: :attr:`PipelineSpec.build_root`), wherever
the command runs from.  Unknown keys are errors.  Every key of a
stage table is an option of that stage, defined once (:func:`stage_options`);
``docs/pipeline.md`` lists them all.  A pipeline file holds at most
:data:`MAX_BYTES` bytes, :data:`MAX_GEOFENCES` ``[[geofence]]`` and
:data:`MAX_SCENARIOS` ``[[scenario]]`` entries (each one is a chain of stages to
plan and hash); the file and every input it names is a regular file (or a
directory, for a ROS 2 bag), never a named pipe or a device (:mod:`sysid.inputs`).
"""

from __future__ import annotations

import glob
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from sysid.errors import PipelineError
from sysid.inputs import check_input, problem
from sysid.stagebook import TABLES, options_classes

MAX_BYTES = 1 << 20
"""Largest pipeline file read [bytes] (1 MiB; ``pipelines/paper.toml`` is 1.5 kB)."""

MAX_GEOFENCES = 256
"""Most ``[[geofence]]`` entries of a pipeline file (each plans a synthesize, bundle and scenario stage)."""

MAX_SCENARIOS = 256
"""Most ``[[scenario]]`` entries of a pipeline file."""

ROLES = ("identify", "validate")
"""``role`` of a log: ``identify`` (default: identification and validation see it) or ``validate``
(only validation: a flight identification never saw, evaluated as ``unseen``)."""


def stage_options() -> Mapping:
    """Stage -> its options class: the one definition of every key (:mod:`sysid.options`), from the
    stage book (:mod:`sysid.stagebook`); a class is imported when it is looked up."""
    return options_classes()


STAGE_TABLES = TABLES
"""The stage tables of a pipeline file (the stage book's); a ``[[geofence]]`` entry holds the
synthesize options."""
TOP_KEYS = {"name", "description", "build_dir", "inputs", "geofence", "scenario", "fleet"} | set(STAGE_TABLES)
LOG_ONLY_KEYS = {"path", "role"}
GEOFENCE_ONLY_KEYS = {"name", "file", "scenario"}
SCENARIO_ONLY_KEYS = {"name", "geofence"}


def log_keys() -> set[str]:
    """Keys of an ``[inputs] logs`` entry: its path, role and any ingest option."""
    return LOG_ONLY_KEYS | stage_options()["ingest"].keys()


def geofence_keys() -> set[str]:
    return GEOFENCE_ONLY_KEYS | stage_options()["synthesize"].keys()


def checked_options(stage: str, table: dict, where: str, src: str):
    """The options of ``stage`` from a pipeline table; a bad key or value names the file and key."""
    from sysid.errors import ParameterError, pipeline_key

    try:
        return stage_options()[stage].from_mapping(table, where=where)
    except ParameterError as exc:
        raise PipelineError(src, f"{where} {exc.rendered(pipeline_key)}") from None
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


@dataclass(frozen=True)
class LogInput:
    """One flight log and how to read it."""

    path: Path
    options: dict = field(default_factory=dict)
    role: str = "identify"

    @property
    def name(self) -> str:
        """Task-safe name of the log (its file name without the suffix)."""
        stem = self.path.name
        for suffix in (".reference.csv", ".mcap", ".bag", ".csv"):
            if stem.endswith(suffix):
                return stem[: -len(suffix)]
        return stem


@dataclass(frozen=True)
class GeofenceChain:
    """A geofence and what to do with it: synthesise, bundle, fly a scenario."""

    name: str
    file: Path
    objective: str = "trace"
    scenario: str | None = None
    options: dict = field(default_factory=dict)  # the synthesize options given (objective, eps)


@dataclass(frozen=True)
class ScenarioFlight:
    """A ``[[scenario]]`` table: the lab's own requests flown with a geofence's bundle."""

    name: str
    geofence: str
    options: dict = field(default_factory=dict)  # scenario options; ``requests`` among them


@dataclass(frozen=True)
class PipelineSpec:
    """A parsed, validated pipeline file."""

    path: Path
    name: str
    description: str
    logs: tuple[LogInput, ...]
    params: dict  # stage name -> dict of parameters
    geofences: tuple[GeofenceChain, ...]
    flights: tuple[ScenarioFlight, ...] = ()
    fleet: dict | None = None  # the [fleet] table (FleetOptions keys), or None
    fleet_logs: tuple = ()     # the logs its glob matches
    build_root: Path | None = None  # the artifact root: ``build_dir`` next to the pipeline file


def load_pipeline(path: str | Path) -> PipelineSpec:
    """Read and validate a pipeline file; raises PipelineError naming the file and key."""
    path = Path(path)
    src = str(path)
    check_input(path, PipelineError)  # a FIFO is never opened
    try:
        size = os.stat(path).st_size
        if size > MAX_BYTES:
            raise PipelineError(src, f"{size} bytes is too large for a pipeline file (at most {MAX_BYTES} bytes, "
                                     f"{MAX_BYTES / (1 << 20):g} MiB)")
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PipelineError(src, "no such pipeline file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PipelineError(src, f"cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise PipelineError(src, f"not valid TOML: {exc}") from None
    _no_unknown(doc, TOP_KEYS, "top level", src)
    for key, most in (("geofence", MAX_GEOFENCES), ("scenario", MAX_SCENARIOS)):
        entries = doc.get(key, [])
        if isinstance(entries, list) and len(entries) > most:
            raise PipelineError(src, f"{len(entries)} [[{key}]] entries; a pipeline file holds at most {most}")
    name = doc.get("name", path.stem)
    if not isinstance(name, str) or not _NAME.match(name):
        raise PipelineError(src, f"name must be a simple identifier, got {name!r}")
    base = path.parent
    build = doc.get("build_dir", "build")
    if not isinstance(build, str) or not build.strip():
        raise PipelineError(src, f"build_dir must be a directory path (a string), got {build!r}")
    inputs = doc.get("inputs", {})
    _no_unknown(inputs, {"logs"}, "[inputs]", src)
    fleet, fleet_logs = None, ()
    if "fleet" in doc:
        from sysid.fleet.stage import fleet_logs as matched

        fleet = doc["fleet"]
        if not isinstance(fleet, dict) or "logs" not in fleet:
            raise PipelineError(src, "[fleet] must be a table with `logs` (a glob of the fleet's logs)")
        checked_options("fleet", fleet, "[fleet]", src)
        if fleet.get("geofence") is not None:
            gfile = _input(base / str(fleet["geofence"]), "[fleet] geofence", src)
            if not gfile.is_file():
                raise PipelineError(src, f"[fleet] geofence: no such file {gfile}")
            fleet = {**fleet, "geofence": str(gfile)}
        fleet_logs = tuple(matched(str(fleet["logs"]), base))
        if not fleet_logs:
            raise PipelineError(src, f"[fleet] logs: no log matches {fleet['logs']!r}")
    logs = _logs(inputs.get("logs", []), base, src) if (inputs.get("logs") or fleet is None) else ()
    params = {}
    for stage in STAGE_TABLES:
        table = doc.get(stage, {})
        if not isinstance(table, dict):
            raise PipelineError(src, f"[{stage}] must be a table")
        checked_options(stage, table, f"[{stage}]", src)
        params[stage] = dict(table)
    for i, log in enumerate(logs):
        checked_options("ingest", {**params["ingest"], **log.options}, f"[inputs] logs #{i + 1} ({log.name})", src)
    from sysid.closedloop.stage import NAMES as SCENARIOS

    geofences = []
    for i, g in enumerate(doc.get("geofence", [])):
        if not isinstance(g, dict):
            raise PipelineError(src, f"[[geofence]] #{i + 1} must be a table")
        _no_unknown(g, geofence_keys(), f"[[geofence]] #{i + 1}", src)
        checked_options("synthesize", {k: v for k, v in g.items() if k not in GEOFENCE_ONLY_KEYS},
                        f"[[geofence]] #{i + 1}", src)
        if g.get("scenario") is not None and g["scenario"] not in SCENARIOS:
            raise PipelineError(src, f"[[geofence]] #{i + 1} scenario: must be one of {', '.join(SCENARIOS)}, "
                                     f"got {g['scenario']!r}")
        if "name" not in g or "file" not in g:
            raise PipelineError(src, f"[[geofence]] #{i + 1} needs `name` and `file`")
        if not _NAME.match(str(g["name"])):
            raise PipelineError(src, f"[[geofence]] name {g['name']!r} is not a simple identifier")
        gfile = _input(base / str(g["file"]), f"geofence {g['name']!r}", src)
        if not gfile.is_file():
            raise PipelineError(src, f"geofence {g['name']!r}: no such file {gfile}")
        geofences.append(GeofenceChain(str(g["name"]), gfile, g.get("objective", "trace"), g.get("scenario"),
                                       {k: v for k, v in g.items() if k not in GEOFENCE_ONLY_KEYS}))
    if len({g.name for g in geofences}) != len(geofences):
        raise PipelineError(src, "[[geofence]] names must be unique")
    flights = _flights(doc.get("scenario", []), {g.name for g in geofences}, params["scenarios"], src)
    taken = {g.name for g in geofences if g.scenario}
    clash = sorted(f.name for f in flights if f.name in taken)
    if clash:
        raise PipelineError(src, f"[[scenario]] name(s) {clash} already name a [[geofence]] entry's scenario")
    if geofences and not logs:
        raise PipelineError(src, "[[geofence]] needs [inputs] logs (the model its certificates are for)")
    return PipelineSpec(path.resolve(), name, str(doc.get("description", "")), logs, params, tuple(geofences),
                        flights, fleet, fleet_logs, Path(os.path.abspath(base.resolve() / Path(build).expanduser())))


def _flights(entries, geofences: set, defaults: dict, src: str) -> tuple[ScenarioFlight, ...]:
    if not isinstance(entries, list):
        raise PipelineError(src, "[[scenario]] must be an array of tables")
    out = []
    for i, s in enumerate(entries):
        where = f"[[scenario]] #{i + 1}"
        if not isinstance(s, dict):
            raise PipelineError(src, f"{where} must be a table")
        _no_unknown(s, SCENARIO_ONLY_KEYS | stage_options()["scenarios"].keys(), where, src)
        if "name" not in s or "geofence" not in s or "requests" not in s:
            raise PipelineError(src, f"{where} needs `name`, `geofence` and `requests` ([[x, y, z, hold], ...])")
        if not _NAME.match(str(s["name"])):
            raise PipelineError(src, f"{where} name {s['name']!r} is not a simple identifier")
        if s["geofence"] not in geofences:
            raise PipelineError(src, f"{where} geofence {s['geofence']!r} is not the name of a [[geofence]] entry")
        options = {k: v for k, v in s.items() if k not in SCENARIO_ONLY_KEYS}
        checked_options("scenarios", {**defaults, **options}, where, src)
        out.append(ScenarioFlight(str(s["name"]), str(s["geofence"]), options))
    names = [f.name for f in out]
    if len(set(names)) != len(names):
        raise PipelineError(src, "[[scenario]] names must be unique")
    return tuple(out)


def _logs(entries, base: Path, src: str) -> tuple[LogInput, ...]:
    if not isinstance(entries, list) or not entries:
        raise PipelineError(src, "[inputs] logs must be a non-empty list of {path = ...} tables")
    out: list[LogInput] = []
    for i, entry in enumerate(entries):
        if isinstance(entry, str):
            entry = {"path": entry}
        if not isinstance(entry, dict) or "path" not in entry:
            raise PipelineError(src, f"[inputs] logs #{i + 1} must be a table with a `path`")
        _no_unknown(entry, log_keys(), f"[inputs] logs #{i + 1}", src)
        pattern = str(base / entry["path"])
        matches = sorted(glob.glob(pattern)) if glob.has_magic(pattern) else [pattern]
        if not matches or not (Path(matches[0]).exists() or os.path.islink(matches[0])):  # a bad link: named below
            raise PipelineError(src, f"[inputs] logs #{i + 1}: no log matches {entry['path']!r}")
        role = entry.get("role", "identify")
        if role not in ROLES:
            raise PipelineError(src, f"[inputs] logs #{i + 1}: role must be one of {list(ROLES)}, got {role!r}")
        options = {k: v for k, v in entry.items() if k not in ("path", "role")}
        out.extend(LogInput(_input(Path(m), f"[inputs] logs #{i + 1}", src), options, role) for m in matches)
    if not any(log.role == "identify" for log in out):
        raise PipelineError(src, "[inputs] every log has role = \"validate\"; identification needs at least one")
    names = [log.name for log in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PipelineError(src, f"[inputs] two logs share the name(s) {dup}; rename one")
    return tuple(out)


def _input(path: Path, where: str, src: str) -> Path:
    """``path`` resolved, once it is known to be no FIFO, device, link loop or dangling link."""
    why = problem(path)
    if why:
        raise PipelineError(src, f"{where}: {path}: {why}")
    return path.resolve()


def _no_unknown(table: dict, allowed: set, where: str, src: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise PipelineError(src, f"{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}")
