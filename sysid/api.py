"""The Python front door: the pipeline's stages as functions, chained in memory.

::

    import sysid

    flights = [sysid.ingest(p) for p in ("data/flight-01.mcap", "data/flight-02.bag")]
    model = sysid.identify(flights, order=6, weight="n4sid")
    result = sysid.validate(model, flights)
    certs = sysid.certify(model, sysid.load_geofence("pipelines/geofences/paper-1.toml"))
    doc = sysid.bundle(model, certs, validation=result, out="build/bundle.json")

Each function takes the stage's options as keywords, with the names of the
pipeline file's keys (``sysid.options`` derives both, and the CLI flags, from
one definition), and writes its artifacts when given ``out`` (the same stage
function ``sysid <stage>`` and ``sysid run`` call).  Without ``out`` nothing is
written and the result stays in memory.
"""

from __future__ import annotations

from pathlib import Path


def _paths_or_objects(items, load):
    items = [items] if isinstance(items, (str, Path)) or not isinstance(items, (list, tuple)) else list(items)
    return [load(x) if isinstance(x, (str, Path)) else x for x in items]


def ingest(log, out=None, *, progress=None, **options):
    """One flight log -> :class:`~sysid.data.dataset.Dataset` (a list of logs -> a list).

    ``options`` are the ingest stage's (:class:`sysid.data.stage.IngestOptions`), e.g.
    ``pose_topic``, ``frame``, ``rigid_body``, ``rate``.  With ``out`` the dataset
    directory is written too (several logs: one subdirectory each).
    """
    from sysid.data import stage
    from sysid.data.ingest import ingest as read

    opts = stage.IngestOptions.from_mapping(options)
    logs = [log] if isinstance(log, (str, Path)) else list(log)
    if out is not None:
        datasets = [ds for _, ds in stage.run(logs, out, opts, progress=progress)]
    else:
        datasets = read([str(p) for p in logs], progress=progress, **opts.ingest_keywords())
    return datasets[0] if isinstance(log, (str, Path)) else datasets


def identify(datasets, out=None, *, progress=None, **options):
    """Datasets (objects or directories) -> identified :class:`~sysid.identification.model.StateSpaceModel`.

    ``options`` are the identify stage's (:class:`sysid.identification.stage.IdentifyOptions`):
    ``order``, ``structure``, ``weight``, ``inputs``, ``delay``, ``holdout``, ...
    """
    from sysid.data.dataset import Dataset
    from sysid.identification import stage
    from sysid.identification.identify import identify as fit

    opts = stage.IdentifyOptions.from_mapping(options)
    items = [datasets] if isinstance(datasets, (str, Path, Dataset)) else list(datasets)
    if out is not None and all(isinstance(d, (str, Path)) for d in items):
        return stage.run(items, out, opts, progress=progress)
    paths = [str(d) if isinstance(d, (str, Path)) else None for d in items]
    loaded = [Dataset.load(d) if isinstance(d, (str, Path)) else d for d in items]
    model = fit(loaded, holdout=opts.holdout, inputs=opts.inputs, progress=progress,
                paths=paths if any(paths) else None, **opts.n4sid_keywords())
    if out is not None:
        from sysid.outputs import check_out, written

        check_out(out, stage="identify", inputs=[p for p in paths if p])
        model.save(Path(out) / "model.json")
        written(Path(out) / "model.json")
    return model


def validate(model, datasets, out=None, **options):
    """A model against datasets it was not fitted on -> :class:`~sysid.validation.validate.ValidationResult`.

    ``options``: :class:`sysid.validation.stage.ValidateOptions` (``max_lag``, ``confidence``,
    ``on_training``).  With ``out`` (and a model and datasets given as paths) the stage writes
    metrics.json, plots and report.html.
    """
    from sysid.data.dataset import Dataset
    from sysid.identification.model import load_model
    from sysid.validation import stage
    from sysid.validation.validate import validate as check

    opts = stage.ValidateOptions.from_mapping(options)
    items = [datasets] if isinstance(datasets, (str, Path, Dataset)) else list(datasets)
    if out is not None:
        if not isinstance(model, (str, Path)) or not all(isinstance(d, (str, Path)) for d in items):
            raise TypeError("validate(..., out=...) writes the report of files: give the model and the "
                            "datasets as paths (model.json, dataset directories)")
        return stage.run(model, items, out, opts)[0]
    m = load_model(model) if isinstance(model, (str, Path)) else model
    loaded = [Dataset.load(d) if isinstance(d, (str, Path)) else d for d in items]
    return check(m, loaded, on_training=opts.on_training, max_lag=opts.max_lag, confidence=opts.confidence,
                 predict_horizons=opts.predict_horizons)


def certify(model, geofence, out=None, **options):
    """Lyapunov certificates of a model for a geofence -> :class:`~sysid.certification.certificates.CertificateSet`.

    ``model``: a model or model.json; ``geofence``: a :class:`~sysid.certification.geofence.Geofence`
    or its TOML file.  ``options``: :class:`sysid.certification.stage.SynthesizeOptions`
    (``objective``, ``eps``).  The result is what :func:`bundle` takes.
    """
    from sysid.certification import stage
    from sysid.certification.certificates import CertificateSet, write_certificates
    from sysid.certification.geofence import load_geofence
    from sysid.identification.model import load_model

    opts = stage.SynthesizeOptions.from_mapping(options)
    m = load_model(model) if isinstance(model, (str, Path)) else model
    fence = load_geofence(geofence) if isinstance(geofence, (str, Path)) else geofence
    certs, families = stage.certify_model(m, fence, opts)
    A, C = m.continuous.A, m.continuous.C
    if out is not None:
        from sysid.outputs import check_out, written

        check_out(out, stage="synthesize", inputs=[str(p) for p in (model, geofence) if isinstance(p, (str, Path))])
        write_certificates(Path(out) / "certificates.json", A, C, fence, opts.synthesis_options(), certs, families)
        written(Path(out) / "certificates.json")
    return CertificateSet(A, C, fence, opts.synthesis_options(), tuple(certs), tuple(families))


def bundle(model, certificates, *, validation=None, out=None, **options) -> dict:
    """The controller bundle document (``bundle.json``; :func:`erg.load_bundle` reads it).

    ``model``: a model or model.json; ``certificates``: what :func:`certify` returned (or a
    certificates.json); ``validation``: what :func:`validate` returned, a metrics dict, or a
    metrics.json.  ``options``: :class:`sysid.deploy.stage.BundleOptions` (``kappa``, ``eta``,
    ``zeta``, ``delta``, ``rate``).  With ``out`` the bundle is written atomically.
    """
    from sysid.certification.certificates import read_certificates
    from sysid.deploy import stage
    from sysid.deploy.bundle import (EstimatorSettings, build_bundle, read_validation, validation_summary,
                                     write_bundle)
    from sysid.identification.model import load_model

    opts = stage.BundleOptions.from_mapping(options)
    m = load_model(model) if isinstance(model, (str, Path)) else model
    certs = read_certificates(certificates) if isinstance(certificates, (str, Path)) else certificates
    summary = None
    if validation is not None:
        # the same summary, verdict and acceptance thresholds as `sysid bundle --validation`
        in_file = isinstance(validation, (str, Path))
        metrics = read_validation(validation) if in_file else (
            validation if isinstance(validation, dict) else validation.metrics())
        where = validation if in_file else "validation"
        summary = validation_summary(metrics, where=where, graded=in_file)
        summary.update(stage.judged(metrics, where, opts))
    estimator = EstimatorSettings(rate_hz=opts.rate) if opts.rate is not None else None
    doc = build_bundle(m, certs, geofence=certs.geofence, validation=summary, erg=opts.erg_parameters(),
                       estimator=estimator)
    if out is not None:
        from sysid.outputs import check_out, written

        check_out(out, stage="bundle", inputs=[str(p) for p in (model, certificates, validation)
                                                if isinstance(p, (str, Path))])
        write_bundle(out, doc)
        written(out)
    return doc


def design(geofence, out=None, **options):
    """Identification flights inside ``geofence`` (a TOML path or a Geofence): ``sysid design``.

    ``options``: :class:`sysid.experiment.DesignOptions` (``signals``, ``amplitude``, ``bandwidth``, ...).
    Returns ``{"flights": {name: array (n, 4 or 7)}, "design": dict}``; with ``out`` the CSVs and
    design.json are written there too.
    """
    from sysid import experiment
    from sysid.certification.geofence import load_geofence

    opts = experiment.DesignOptions.from_mapping(options)
    if out is not None:
        return experiment.run(geofence, out, opts)
    fence = load_geofence(geofence) if isinstance(geofence, (str, Path)) else geofence
    return experiment.design(fence, opts)
