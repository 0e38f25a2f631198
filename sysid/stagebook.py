"""THE stage book: one row per stage, read by the pipeline (spec, plan, engine), ``--out``
checks (:mod:`sysid.outputs`), the CLI and the Python API.

A row names what a stage is: its options class, the module whose ``run`` the pipeline calls,
the ``sysid`` command and :mod:`sysid` function that do the same by hand, its output (layout,
primary file, the function that recognises an earlier output), its level in a pipeline run
(stages of one level run side by side), whether it reports progress, and whether a pipeline
file has a ``[stage]`` table of its options.  Entries are lazy ``"module:attr"`` strings, so
reading the book imports nothing (this module is at the bottom of the layers).

Names: a row's ``name`` is the stage's one name: its pipeline task prefix, its build
directory, its key in a pipeline's parameters and in :data:`sysid.outputs.KINDS`.  Its command
and its :mod:`sysid` function have one name between them (``sysid synthesize`` /
:func:`sysid.synthesize`, ``sysid scenario`` / :func:`sysid.scenario`: one flight of the
pipeline's ``scenarios``); the package that holds its module is named for its concept
(:mod:`sysid.certification`, :mod:`sysid.closedloop`), recorded here and nowhere else.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass


def load(entry: str):
    """The object a ``"module:attr"`` (or ``"module"``) entry names."""
    module, _, attr = entry.partition(":")
    obj = importlib.import_module(module)
    return getattr(obj, attr) if attr else obj


@dataclass(frozen=True)
class Row:
    """One stage.

    Attributes
    ----------
    name : str, the stage's one name
    options : str, ``"module:Class"`` of its options (:class:`sysid.options.Options`); "" for none
    module : str, the module whose ``run(*args, out, options=...)`` a pipeline calls; "" for none
    command : str, the ``sysid`` subcommand ("" when there is none: the fleet runs in pipelines only)
    function : str, the :mod:`sysid` function ("" for none)
    layout : str, its ``--out``: 'file', 'file-in-dir' or 'dir' ("" when it keeps its own check)
    primary : str, the artifact that identifies an earlier output ('file-in-dir', 'dir')
    recognise : str, ``"module:function"``: whether a file is an earlier output of the stage
    level : int or None, its level in a pipeline run (None: not a pipeline stage)
    progress : bool, it reports progress (silenced by ``sysid run -q``)
    table : bool, a pipeline file has a ``[name]`` table of its options
    plan : str, ``"module:function"`` adding the stage's tasks to a pipeline's plan (a pipeline stage's)
    """

    name: str
    options: str = ""
    module: str = ""
    command: str = ""
    function: str = ""
    layout: str = ""
    primary: str = ""
    recognise: str = ""
    level: int | None = None
    progress: bool = False
    table: bool = False
    plan: str = ""

    def options_class(self):
        return load(self.options)

    def run_module(self):
        return load(self.module)


_PLAN = "sysid.pipeline.stages:"

ROWS: tuple[Row, ...] = (
    Row("ingest", "sysid.data.stage:IngestOptions", "sysid.data.stage", "ingest", "ingest",
        level=0, progress=True, table=True, plan=_PLAN + "plan_ingest"),
    Row("fleet", "sysid.fleet.stage:FleetOptions", "sysid.fleet.stage", "", "",
        "dir", "fleet.json", "sysid.outputs:_is_fleet", level=0, plan=_PLAN + "plan_fleet"),
    Row("identify", "sysid.identification.options:IdentifyOptions", "sysid.identification.stage", "identify",
        "identify", "file-in-dir", "model.json", "sysid.outputs:_is_model", level=1, progress=True, table=True,
        plan=_PLAN + "plan_identify"),
    Row("validate", "sysid.validation.stage:ValidateOptions", "sysid.validation.stage", "validate", "validate",
        "dir", "metrics.json", "sysid.outputs:_is_validation", level=2, table=True, plan=_PLAN + "plan_validate"),
    # beside validate: the pipeline's model and the [compare] table's models on the same flights
    Row("compare", "sysid.validation.compare:CompareOptions", "sysid.validation.compare_stage", "compare", "compare",
        "dir", "compare.json", "sysid.outputs:_is_comparison", level=2, table=True, plan=_PLAN + "plan_compare"),
    # after validate: robust certificates read the validation's metrics (robust_from)
    Row("synthesize", "sysid.certification.stage:SynthesizeOptions", "sysid.certification.stage", "synthesize",
        "synthesize", "file-in-dir", "certificates.json", "sysid.outputs:_is_certificates", level=3,
        plan=_PLAN + "plan_synthesize"),
    Row("bundle", "sysid.deploy.stage:BundleOptions", "sysid.deploy.stage", "bundle", "bundle",
        "file", "", "sysid.outputs:_is_bundle", level=4, table=True, plan=_PLAN + "plan_bundle"),
    Row("scenarios", "sysid.closedloop.stage:ScenarioOptions", "sysid.closedloop.stage", "scenario", "scenario",
        "dir", "metrics.json", "sysid.outputs:_is_scenario", level=5, table=True, plan=_PLAN + "plan_scenarios"),
    Row("design", "", "", "design", "design", "dir", "design.json", "sysid.outputs:_is_design"),
    Row("export-c", "sysid.deploy.export_c:ExportOptions", "", "export-c", "export_c"),
    Row("simulate", "sysid.sim.stage:SimulateOptions", "", "simulate", "simulate"),
)
"""Every stage, in pipeline order (a synthesize task's options are its ``[[geofence]]`` entry's,
a fleet's its ``[fleet]`` table's; ``design`` writes flights to fly, outside pipelines)."""

BOOK: dict[str, Row] = {r.name: r for r in ROWS}

PIPELINE: tuple[str, ...] = tuple(r.name for r in ROWS if r.level is not None)
"""The pipeline stages, in dependency order."""

TABLES: tuple[str, ...] = tuple(r.name for r in ROWS if r.table)
"""The stage tables of a pipeline file."""


def row(name: str) -> Row:
    """The row of stage ``name``; ``KeyError`` naming the stages for an unknown one."""
    try:
        return BOOK[name]
    except KeyError:
        raise KeyError(f"unknown stage {name!r}; expected one of {', '.join(BOOK)}") from None


def levels() -> tuple[tuple[str, ...], ...]:
    """The pipeline stages grouped by level, lowest first (stages of one level run side by side)."""
    top = max(r.level for r in ROWS if r.level is not None)
    return tuple(tuple(r.name for r in ROWS if r.level == k) for k in range(top + 1))


class _OptionsClasses(Mapping):
    """Pipeline stage -> its options class, imported when looked up (:func:`options_classes`)."""

    def __getitem__(self, name: str):
        r = BOOK[name]
        if r.level is None or not r.options:
            raise KeyError(name)
        return r.options_class()

    def __iter__(self):
        return (r.name for r in ROWS if r.level is not None and r.options)

    def __len__(self) -> int:
        return sum(1 for _ in self)


def options_classes() -> Mapping:
    """Pipeline stage -> its options class: the one definition of every key (:mod:`sysid.options`).

    A class is imported when it is looked up, not before: a pipeline without a ``[fleet]`` table never
    imports the fleet's stage (and through it the estimator and scipy.signal: 2.5 s of CPU at every
    ``sysid run`` / ``sysid status`` start); iterating the keys imports nothing."""
    return _OptionsClasses()
