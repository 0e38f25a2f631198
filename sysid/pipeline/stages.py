"""The stages of a pipeline, declared (not run): function, inputs, outputs, parameters.

Each stage calls the stage function of its package (the stage book, :mod:`sysid.stagebook`), the
same one the matching ``sysid`` subcommand calls, with the options of the
pipeline file (defined once, :mod:`sysid.options`); ``command`` records the
equivalent ``sysid`` command line.  Artifacts live under
``build/<pipeline>/<stage>/[<name>/]``; every stage directory holds the
stage's output and a ``manifest.json``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sysid import __version__
from sysid.pipeline.spec import PipelineSpec, stage_options

OUT = "{out}"
"""Placeholder in a stage's command for the path the stage writes to."""



@dataclass(frozen=True)
class Stage:
    """One task of the pipeline.

    Attributes
    ----------
    stage : str, ``ingest``, ``identify``, ``validate``, ``synthesize``, ``bundle`` or ``scenarios``
    name : str, task name (``stage`` or ``stage:<item>``)
    out_dir : Path, the stage's artifact directory
    args : tuple, positional arguments of the stage function before ``out``
    keywords : dict, keyword arguments of the stage function (input paths)
    options : dict, the stage's options as given in the pipeline file (keys of its options class)
    out_name : str, name of the stage's output inside ``out_dir`` ('' = the directory itself)
    file_dep : tuple of Path, files whose content the stage depends on
    targets : tuple of Path, the files it produces (downstream stages depend on these)
    params : dict, parameters that make the stage stale when changed (with the package version)
    command : tuple of str, the equivalent ``sysid`` command (:data:`OUT` for the output path)
    """

    stage: str
    name: str
    out_dir: Path
    args: tuple
    out_name: str
    file_dep: tuple[Path, ...]
    targets: tuple[Path, ...]
    params: dict = field(default_factory=dict)
    options: dict = field(default_factory=dict)
    keywords: dict = field(default_factory=dict)
    command: tuple[str, ...] = ()

    def options_object(self):
        """The stage's checked options object."""
        return stage_options()[self.stage].from_mapping(self.options, where=f"[{self.stage}]")



def _command(stage: str, words, options: dict) -> tuple[str, ...]:
    flags = stage_options()[stage].from_mapping(options, where=stage).to_argv()
    return (*words, *flags)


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

    if spec.fleet is not None:
        fleet = root / "fleet"
        stages.append(Stage(
            "fleet", "fleet", fleet, ([str(p) for p in spec.fleet_logs],), "fleet",
            tuple(spec.fleet_logs) + ((Path(spec.fleet["geofence"]),) if spec.fleet.get("geofence") else ()),
            (fleet / "fleet" / "fleet.json", fleet / "fleet" / "report.html"),
            {**version, **_plain(spec.fleet)}, options=dict(spec.fleet),
            command=("fleet", "(pipeline stage)", "--out", OUT),
        ))
    if not spec.logs:
        return stages
    datasets: list[Path] = []
    identify_datasets: list[Path] = []
    for log in spec.logs:
        out_dir = root / "ingest" / log.name
        dataset = out_dir / "dataset"
        options = {**P["ingest"], **log.options}
        stages.append(Stage(
            "ingest", f"ingest:{log.name}", out_dir, ([str(log.path)],), "dataset",
            tuple(_log_files(log.path)),
            (dataset / "dataset.json", dataset / "samples.parquet"),
            {**version, "log": str(log.path), **P["ingest"], **log.options},
            options=options,
            command=_command("ingest", ("ingest", str(log.path), "--out", OUT), options),
        ))
        datasets.append(dataset)
        if log.role == "identify":
            identify_datasets.append(dataset)

    ident = root / "identify"
    model = ident / "model" / "model.json"
    stages.append(Stage(
        "identify", "identify", ident, ([str(d) for d in identify_datasets],), "model",
        tuple(p for d in identify_datasets for p in (d / "dataset.json", d / "samples.parquet")),
        (model,),
        {**version, **P["identify"]},
        options=dict(P["identify"]),
        command=_command("identify", ("identify", *map(str, identify_datasets), "--out", OUT), P["identify"]),
    ))

    val = root / "validate"
    metrics = val / "report" / "metrics.json"
    stages.append(Stage(
        "validate", "validate", val, (str(model), [str(d) for d in datasets]), "report",
        (model, *(p for d in datasets for p in (d / "dataset.json", d / "samples.parquet"))),
        (metrics, val / "report" / "report.html"),
        {**version, **P["validate"]},
        options=dict(P["validate"]),
        command=_command("validate", ("validate", str(model), "--data", *map(str, datasets), "--out", OUT),
                         P["validate"]),
    ))

    for g in spec.geofences:
        syn = root / "synthesize" / g.name
        certs = syn / "certificates" / "certificates.json"
        syn_options = {"objective": g.objective, **g.options}
        syn_deps = (model, g.file)
        if syn_options.get("robust_from") is not None:  # robust: certified on what validate measured
            rf = syn_options["robust_from"]
            rf = metrics if rf == "validate" else (spec.path.parent / rf if not Path(rf).is_absolute() else Path(rf))
            syn_options["robust_from"] = str(rf)
            syn_deps = (*syn_deps, rf)
        stages.append(Stage(
            "synthesize", f"synthesize:{g.name}", syn, (str(model), str(g.file)),
            "certificates", syn_deps, (certs,), {**version, **syn_options},
            options=syn_options,
            command=_command("synthesize", ("synthesize", str(model), "--geofence", str(g.file), "--out", OUT),
                             syn_options),
        ))
        bun = root / "bundle" / g.name
        bundle = bun / "bundle.json"
        stages.append(Stage(
            "bundle", f"bundle:{g.name}", bun, (str(model), str(certs)),
            "bundle.json", (model, certs, g.file, metrics), (bundle,), {**version, **P["bundle"]},
            options=dict(P["bundle"]),
            keywords={"geofence": str(g.file), "validation": str(metrics)},
            command=_command("bundle", ("bundle", "--model", str(model), "--certificates", str(certs),
                                        "--geofence", str(g.file), "--validation", str(metrics), "--out", OUT),
                             P["bundle"]),
        ))
        if g.scenario:
            scen = root / "scenarios" / g.name
            stages.append(Stage(
                "scenarios", f"scenarios:{g.name}", scen, (str(bundle), g.scenario),
                "run", (bundle,), (scen / "run" / "metrics.json",),
                {**version, "scenario": g.scenario, **P["scenarios"]},
                options=dict(P["scenarios"]),
                command=_command("scenarios", ("scenario", str(bundle), "--scenario", g.scenario, "--out", OUT),
                                 P["scenarios"]),
            ))
    for f in spec.flights:
        bundle = root / "bundle" / f.geofence / "bundle.json"
        scen = root / "scenarios" / f.name
        options = {**P["scenarios"], **f.options}
        stages.append(Stage(
            "scenarios", f"scenarios:{f.name}", scen, (str(bundle), f.name),
            "run", (bundle,), (scen / "run" / "metrics.json",),
            {**version, "scenario": f.name, **_plain(options)},
            options=options,
            command=_command("scenarios", ("scenario", str(bundle), "--scenario", f.name, "--out", OUT), options),
        ))
    return stages


def _plain(options: dict) -> dict:
    """Parameters as JSON values (doit compares them)."""
    import json

    return json.loads(json.dumps(options))
