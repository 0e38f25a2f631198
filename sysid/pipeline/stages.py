"""The stages of a pipeline, declared (not run): command, inputs, outputs, parameters.

Each stage is the matching ``sysid`` subcommand, so a pipeline does exactly
what a user typing the commands would do.  Artifacts live under
``build/<pipeline>/<stage>/[<name>/]``; every stage directory holds the
subcommand's output and a ``manifest.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sysid import __version__
from sysid.pipeline.spec import LOG_KEYS, STAGE_KEYS, PipelineSpec

OUT = "{out}"
"""Placeholder in a stage's argv for the fresh path the subcommand writes to."""


@dataclass(frozen=True)
class Stage:
    """One task of the pipeline.

    Attributes
    ----------
    stage : str, ``ingest``, ``identify``, ``validate``, ``synthesize``, ``bundle`` or ``scenarios``
    name : str, task name (``stage`` or ``stage:<item>``)
    out_dir : Path, the stage's artifact directory
    argv : tuple of str, ``sysid`` arguments; :data:`OUT` stands for the fresh output path
    out_name : str, name of the subcommand's output inside ``out_dir`` ('' = the directory itself)
    file_dep : tuple of Path, files whose content the stage depends on
    targets : tuple of Path, the files it produces (downstream stages depend on these)
    params : dict, parameters that make the stage stale when changed (with the package version)
    quiet : tuple of str, arguments silencing the command's progress output, added when the
        pipeline runs with ``-q`` (not part of the recorded command or the parameters)
    """

    stage: str
    name: str
    out_dir: Path
    argv: tuple[str, ...]
    out_name: str
    file_dep: tuple[Path, ...]
    targets: tuple[Path, ...]
    params: dict = field(default_factory=dict)
    quiet: tuple[str, ...] = ()


STAGE_ORDER = ("ingest", "identify", "validate", "synthesize", "bundle", "scenarios")


INVERTED = {"enforce_stability": "--no-enforce-stability"}
"""Keys whose command flag switches the default off (``enforce_stability = false``)."""


def flag_of(key: str) -> str:
    """The command-line flag a pipeline key stands for: ``gap_max`` -> ``--gap-max``."""
    return INVERTED.get(key, "--" + key.replace("_", "-"))


def _flags(options: dict, keys) -> list[str]:
    """Command-line arguments for the ``keys`` present in ``options`` (pipeline key -> its flag)."""
    args: list[str] = []
    for key in sorted(keys) if isinstance(keys, (set, frozenset)) else keys:
        if key not in options:
            continue
        flag = flag_of(key)
        value = options[key]
        if key in INVERTED:
            if value is False:
                args.append(flag)
        elif isinstance(value, bool):
            if value:
                args.append(flag)
        elif isinstance(value, dict):
            args += [flag, ",".join(f"{k}={v}" for k, v in value.items())]
        elif isinstance(value, list):
            args += [flag, ",".join(str(v) for v in value)]
        else:
            args += [flag, str(value)]
    return args


def _log_files(path: Path) -> list[Path]:
    """Every file a log consists of (a bag directory's files; a Motive export's side reference)."""
    if path.is_dir():
        return sorted(p for p in path.rglob("*") if p.is_file())
    files = [path]
    side = path.with_name(path.stem + ".reference.csv")
    if side.is_file() and side != path:
        files.append(side)
    return files


def plan(spec: PipelineSpec, build_root: str | Path = "build") -> list[Stage]:
    """All stages of ``spec`` in dependency order."""
    root = Path(build_root) / spec.name
    P = spec.params
    stages: list[Stage] = []
    version = {"version": __version__}

    datasets: list[Path] = []
    identify_datasets: list[Path] = []
    for log in spec.logs:
        out_dir = root / "ingest" / log.name
        dataset = out_dir / "dataset"
        flags = _flags({**P["ingest"], **log.options}, (STAGE_KEYS["ingest"] | LOG_KEYS) - {"path", "role"})
        stages.append(Stage(
            "ingest", f"ingest:{log.name}", out_dir,
            ("ingest", str(log.path), "--out", OUT, *flags), "dataset",
            tuple(_log_files(log.path)),
            (dataset / "dataset.json", dataset / "samples.parquet"),
            {**version, "log": str(log.path), **P["ingest"], **log.options},
            quiet=("-q",),
        ))
        datasets.append(dataset)
        if log.role == "identify":
            identify_datasets.append(dataset)

    ident = root / "identify"
    model = ident / "model" / "model.json"
    stages.append(Stage(
        "identify", "identify", ident,
        ("identify", *map(str, identify_datasets), "--out", OUT,
         *_flags(P["identify"], STAGE_KEYS["identify"])),
        "model",
        tuple(p for d in identify_datasets for p in (d / "dataset.json", d / "samples.parquet")),
        (model,),
        {**version, **P["identify"]},
        quiet=("-q",),
    ))

    val = root / "validate"
    metrics = val / "report" / "metrics.json"
    stages.append(Stage(
        "validate", "validate", val,
        ("validate", str(model), "--data", *map(str, datasets), "--out", OUT,
         *_flags(P["validate"], STAGE_KEYS["validate"])),
        "report",
        (model, *(p for d in datasets for p in (d / "dataset.json", d / "samples.parquet"))),
        (metrics, val / "report" / "report.html"),
        {**version, **P["validate"]},
    ))

    for g in spec.geofences:
        syn = root / "synthesize" / g.name
        certs = syn / "certificates" / "certificates.json"
        stages.append(Stage(
            "synthesize", f"synthesize:{g.name}", syn,
            ("synthesize", str(model), "--geofence", str(g.file), "--out", OUT, "--objective", g.objective),
            "certificates", (model, g.file), (certs,), {**version, "objective": g.objective},
        ))
        bun = root / "bundle" / g.name
        bundle = bun / "bundle.json"
        stages.append(Stage(
            "bundle", f"bundle:{g.name}", bun,
            ("bundle", "--model", str(model), "--certificates", str(certs), "--geofence", str(g.file),
             "--validation", str(metrics), "--out", OUT,
             *_flags(P["bundle"], STAGE_KEYS["bundle"])),
            "bundle.json", (model, certs, g.file, metrics), (bundle,), {**version, **P["bundle"]},
        ))
        if g.scenario:
            scen = root / "scenarios" / g.name
            stages.append(Stage(
                "scenarios", f"scenarios:{g.name}", scen,
                ("scenario", str(bundle), "--scenario", g.scenario, "--out", OUT,
                 *_flags(P["scenarios"], STAGE_KEYS["scenarios"])),
                "run", (bundle,), (scen / "run" / "metrics.json",),
                {**version, "scenario": g.scenario, **P["scenarios"]},
            ))
    return stages
