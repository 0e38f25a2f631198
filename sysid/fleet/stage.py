"""The fleet stage: many vehicles' logs in; a model per vehicle, a fleet model, ``fleet.json`` and a report out.

Identification never moves raw samples: each log's contribution to the Hankel
factor and to the B/D/x0 least squares is computed where the log is read and
merged by a tree reduction (:mod:`sysid.identification.merged`), in this process
or on a Dask cluster (``workers`` / ``scheduler``, every step on the workers).
``factorization`` says what a log contributes: 'auto' (and 'correlation') its Hankel
Gram matrix, merged by summation (the QR merge when the sum is not safely positive
definite), 'qr' its streaming-QR factor (the careful choice).  The last flight of each
vehicle (``holdout = "last"``) is held out and its simulation fit, on the model's grid as
its validation grades it, is the vehicle's ``fit_percent``; :mod:`sysid.validation.fleet`
says which vehicles drifted from the fleet.

:class:`FleetOptions` is the one definition of the ``[fleet]`` table's keys.
"""

from __future__ import annotations

import glob
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from sysid.errors import InputError, ParameterError
from sysid.identification.n4sid import N4SIDOptions
from sysid.identification.options import IdentifyOptions
from sysid.options import Options, boolean, declared, integer, number, option, optional


def _order(value):
    from sysid.identification.options import _order as order

    out = order(value)
    if out == "auto":
        raise ValueError("must be given (a fleet's merged identification cannot choose it on held-out data)")
    return out


def _text(value):
    if not isinstance(value, str) or not value:
        raise ValueError(f"must be text, got {value!r}")
    return value


@dataclass(frozen=True)
class FleetOptions(Options):
    """Options of the fleet stage."""

    stage = "fleet"
    logs: str = option("", "glob of the fleet's logs, relative to the pipeline file (e.g. fleet/*/flight-*.mcap)",
                       convert=_text, metavar="GLOB", cli=False)
    vehicle: str = option("directory", "where a log's vehicle id comes from: the name of its directory, or the "
                                       "log's metadata (MCAP 'fleet' record)", choices=("directory", "metadata"))
    order: object = option(6, "state dimension of each model (whole model), or per axis x=..,y=..,z=..",
                           convert=_order, kind="int | table")
    structure: str = declared(IdentifyOptions, "structure")
    weight: str = declared(IdentifyOptions, "weight")
    horizon: int | None = declared(IdentifyOptions, "horizon")
    holdout: str = declared(IdentifyOptions, "holdout")  # each vehicle's last flight
    # merged fits: 'auto' and 'correlation' ship each log's Hankel Gram matrix (summed where the logs
    # are read; the QR merge when the sum is not safely positive definite), 'qr' its QR factor
    factorization: str = declared(N4SIDOptions, "factorization")
    threshold: float = option(3.5, "robust z-score beyond which a vehicle is an outlier",
                              convert=number(0.0, strict_min=True), metavar="Z")
    geofence: str | None = option(None, "geofence file (relative to the pipeline file): each vehicle and the fleet "
                                        "also get certificates and a bundle", convert=optional(_text),
                                  metavar="FILE")
    plots: bool = option(True, "draw the report's figures (dominant poles, DC gains, fits, pole map); off: "
                               "fleet.json and the report's table only (the figures are a third of "
                               "the time of a small fleet's run)", convert=boolean, negated=True)
    workers: int = option(0, "Dask worker processes of a LocalCluster for the merges (0: in this process)",
                          convert=integer(minimum=0), metavar="N")
    scheduler: str | None = option(None, "address of a running Dask scheduler for the merges",
                                   convert=optional(_text), metavar="ADDR")

    def n4sid_options(self) -> dict:
        return {"order": self.order, "structure": self.structure, "weight": self.weight, "horizon": self.horizon,
                "factorization": self.factorization}


def fleet_logs(pattern: str, base: Path | None = None) -> list[Path]:
    full = str((base or Path(".")) / pattern) if not Path(pattern).is_absolute() else pattern
    return [Path(p).resolve() for p in sorted(glob.glob(full))]


def vehicles_of(logs, how: str) -> dict[str, list[str]]:
    """{vehicle id: [log paths]} in name order."""
    by: dict[str, list[str]] = {}
    for log in logs:
        if how == "metadata":
            from sysid.sim.fleet import read_vehicle_id

            vid = read_vehicle_id(log)
        else:
            vid = Path(log).parent.name
        if vid == "fleet":
            raise InputError(str(log), "vehicle id 'fleet' is the name of the fleet model; rename the vehicle")
        by.setdefault(vid, []).append(str(log))
    return {v: sorted(p) for v, p in sorted(by.items())}


def run(logs, out, options: FleetOptions | None = None) -> dict:
    """Identify every vehicle and the fleet from ``logs`` (paths) and write ``out/``: fleet.json,
    report.html (its figures unless ``options.plots`` is off), models/<vehicle>/model.json and
    models/fleet/model.json, validation/<vehicle>/metrics.json (its held-out flight) and, with a
    geofence, bundles/<vehicle>/bundle.json and bundles/fleet/bundle.json.  Returns the fleet document."""
    from sysid.atomic import atomic_dir
    from sysid.deploy.bundle import write_bundle
    from sysid.identification import merged
    from sysid.identification.merged import measured_only
    from sysid.outputs import check_out
    from sysid.validation import fleet as F

    options = (options or FleetOptions()).validated()
    logs = [str(p) for p in logs]
    if not logs:
        raise ParameterError("logs", f"matches no log ({options.logs!r})")
    check_out(out, stage="fleet", inputs=logs)
    by = vehicles_of(logs, options.vehicle)
    train, held = {}, {}
    for v, paths in by.items():
        if options.holdout == "last" and len(paths) < 2:
            raise InputError(paths[0], f"vehicle {v} has one flight; holdout = \"last\" needs two (or holdout = "
                                       "\"none\")")
        train[v] = paths[:-1] if options.holdout == "last" else paths
        held[v] = paths[-1:] if options.holdout == "last" else []
    client, cluster = None, None
    try:
        if _inside_a_dask_worker():  # `sysid run --executor dask`: the merges become tasks of that cluster
            from distributed import worker_client

            with worker_client() as wc:
                models, fleet_model = merged.fit_fleet_dask(wc, train, options.n4sid_options())
        elif options.scheduler or options.workers:
            from distributed import Client

            if options.scheduler:
                client = Client(options.scheduler)
            else:
                cluster = local_cluster(options.workers, CLUSTER_CONFIG)
                client = Client(cluster)
            models, fleet_model = merged.fit_fleet_dask(client, train, options.n4sid_options())
        else:
            models, fleet_model = merged.fit_fleet_local(train, options.n4sid_options(), load=_ReadOnce())
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    held_sets = _held_out_datasets(models, held)
    fits = {v: F.fit_on(models[v].model_, [s for ds in sets for s in measured_only(ds.io_segments())])
            for v, sets in held_sets.items()} or None
    doc = F.fleet_statistics({v: m.model_ for v, m in models.items()}, fleet_model.model_, fits,
                             flights={v: len(p) for v, p in by.items()}, threshold=options.threshold)
    doc["logs"] = {v: p for v, p in by.items()}
    doc["held_out"] = {v: p for v, p in held.items() if p}
    validations = _validations(models, held, held_sets)
    for v, metrics in validations.items():
        doc["vehicles"][v]["verdict"] = metrics["verdict"]["status"]
    bundles = _bundles(models, fleet_model, validations, options.geofence)
    with atomic_dir(Path(out)) as tmp:
        for v, metrics in validations.items():
            (tmp / "validation" / v).mkdir(parents=True, exist_ok=True)
            (tmp / "validation" / v / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False))
        for v, bdoc in bundles.items():
            (tmp / "bundles" / v).mkdir(parents=True, exist_ok=True)
            write_bundle(tmp / "bundles" / v / "bundle.json", bdoc)
        for v, est in [*models.items(), ("fleet", fleet_model)]:
            (tmp / "models" / v).mkdir(parents=True)
            est.model_.save(tmp / "models" / v / "model.json")
        F.write_fleet_json(tmp / "fleet.json", doc)
        if options.plots:
            F.write_fleet_report(tmp / "report.html", doc)
        else:
            (tmp / "report.html").write_text(F.render_fleet_report(doc, {}), encoding="utf-8")
    return doc


MONITOR_CONFIG = {"distributed.admin.system-monitor.interval": "5s", "distributed.admin.system-monitor.disk": False,
                  "distributed.admin.system-monitor.gil.enabled": False, "distributed.admin.tick.interval": "1s",
                  "distributed.worker.memory.monitor-interval": "1s"}
"""Dask configuration of every LocalCluster sysid starts (:func:`local_cluster`: this stage's, the
pipeline's dask executor's): its servers' periodic self-monitoring at the pace a cluster of a few workers
needs.  Dask's defaults sample each process's CPU, memory, host network and disk counters every 500 ms
(kept for the dashboard, which sysid's clusters do not serve), check the event loop every 20 ms and each
worker's memory every 100 ms: an idle cluster of 2 worker processes spends 6.4 s of CPU a minute on them,
1.3 s with these (measured with psutil).  The memory limits still hold (a worker pauses, spills and is
restarted at dask's fractions of its limit), checked every second; a blocked event loop is still reported
(after 3 s)."""

CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False, "distributed.scheduler.work-stealing": False}
"""Dask configuration of the LocalCluster the stage starts (beside :data:`MONITOR_CONFIG`): no statistical
profiler on the workers (it samples the busy thread every 10 ms: about 10 % of a worker's CPU in a merged
fit, measured by benchmarks/bench_fleet.py), and no work stealing (the merged fit places each task where
its logs were read and its factors are; a stolen task takes them with it)."""


CLUSTER_HTTP = {"dashboard_address": ":0", "scheduler_kwargs": {"dashboard": False}}
"""The HTTP server of the stage's LocalCluster: a free port, no dashboard (``dashboard_address=None``
would take 8787, or warn that another cluster has it)."""


def local_cluster(n_workers: int, config: dict, **kwargs):
    """A ``distributed.LocalCluster`` of ``n_workers`` worker processes of one thread each, its HTTP
    server as :data:`CLUSTER_HTTP`, run under :data:`MONITOR_CONFIG` and ``config`` (Dask keys, dotted).

    The scheduler and the nannies read the configuration when they start; each nanny is handed a copy
    of its own for the worker processes it starts and restarts (the nanny's default, a shallow copy of
    the global configuration, reverts with it: a worker restarted after a crash would run with Dask's
    defaults).  ``kwargs`` go to ``LocalCluster`` (e.g. ``silence_logs``).
    """
    import copy

    import dask
    from distributed import LocalCluster

    with dask.config.set({**MONITOR_CONFIG, **config}):
        own = {"distributed": copy.deepcopy(dask.config.get("distributed"))}
        return LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True, config=own,
                            **CLUSTER_HTTP, **kwargs)


def _inside_a_dask_worker() -> bool:
    if "distributed" not in sys.modules:  # no worker runs in a process that never imported dask's
        return False
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError):
        return False
    return True


class _ReadOnce:
    """A ``load`` for the in-process merges (:func:`sysid.identification.merged.fit_fleet_local`, which
    reads every log in each of its two rounds) that keeps the segments it read for round 2 while they
    total at most ``budget`` bytes (default :data:`KEPT_BYTES`); the logs beyond are read again.
    ``read(source, inputs)`` reads a log's segments (default
    :func:`sysid.identification.merged.load_segments`)."""

    def __init__(self, budget: int | None = None, read=None):
        self.budget = KEPT_BYTES if budget is None else int(budget)
        self.read = read
        self.kept: dict = {}
        self.nbytes = 0

    def __call__(self, source, inputs=("position",)):
        key = (str(source), tuple(inputs))
        if key in self.kept:
            return self.kept[key]
        if self.read is None:
            from sysid.identification.merged import load_segments as read
        else:
            read = self.read
        segs = read(source, inputs)
        size = sum(s.u.nbytes + s.y.nbytes for s in segs)
        if self.nbytes + size <= self.budget:
            self.kept[key], self.nbytes = segs, self.nbytes + size
        return segs


KEPT_BYTES = 128 * 2**20
"""Samples [bytes] :class:`_ReadOnce` keeps between the rounds of an in-process fleet fit (about 750
flights of 30 s at 120 Hz; a bigger fleet is partly read twice, its memory still bounded)."""


def _held_out_datasets(models, held) -> dict:
    """{vehicle: its held-out logs ingested on its model's grid}: what its fit and its validation grade."""
    from sysid.data.ingest import ingest_log

    # on the model's grid: each log's nominal rate is estimated from its own frames
    return {v: [ingest_log(p, rate=1.0 / models[v].model_.dt) for p in paths] for v, paths in held.items() if paths}


def _validations(models, held, held_sets) -> dict:
    """Each vehicle's model against its held-out flight (metrics.json content, with the verdict)."""
    from sysid.validation.validate import validate

    return {v: validate(models[v].model_, sets, dataset_sources=held[v]).metrics() for v, sets in held_sets.items()}


def _bundles(models, fleet_model, validations, geofence) -> dict:
    """Certificates and a bundle per vehicle and for the fleet, when a geofence is given."""
    if geofence is None:
        return {}
    from sysid import api
    from sysid.certification.geofence import load_geofence

    fence = load_geofence(geofence)
    out = {}
    for v, est in [*models.items(), ("fleet", fleet_model)]:
        certs = api.certify(est.model_, fence)
        out[v] = api.bundle(est.model_, certs, validation=validations.get(v))
    return out


def summary_lines(doc: dict, out) -> list[str]:
    outliers = doc.get("outliers") or []
    return [f"fleet: {len(doc.get('vehicles', {}))} vehicles; outliers: {', '.join(outliers) or 'none'}",
            f"wrote {Path(out) / 'fleet.json'}, {Path(out) / 'report.html'}"]
