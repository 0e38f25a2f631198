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

Every argument is checked before any work, as the command line checks its
arguments: a value of the wrong type raises :class:`TypeError` naming the
argument (``datasets[1]: expected a Dataset or a dataset directory, got int``),
an empty list, a bad option value or a bad file raises
:class:`sysid.errors.InputError` (a ``ValueError``) naming it; a path to write
(``out``) is refused before anything is computed (:func:`sysid.outputs.check_out`).
"""

from __future__ import annotations

import os
from pathlib import Path

from sysid.errors import IdentificationError, ParameterError


def _is_path(x) -> bool:
    return isinstance(x, (str, os.PathLike))


def _type_error(name: str, expected: str, got) -> TypeError:
    return TypeError(f"{name}: expected {expected}, got {type(got).__name__}")


def _one(value, name: str, types: tuple, expected: str, *, optional: bool = False):
    """``value`` if it is a path (str or os.PathLike) or one of ``types``; else TypeError naming ``name``."""
    if (optional and value is None) or _is_path(value) or (types and isinstance(value, types)):
        if isinstance(value, str) and not value.strip():
            raise ParameterError(name, "is an empty path")
        return value
    raise _type_error(name, expected, value)


def _many(value, name: str, types: tuple, expected: str) -> tuple[list, bool]:
    """``(items, single)``: ``value`` as a non-empty list of paths or ``types``, and whether it was one item."""
    if _is_path(value) or (types and isinstance(value, types)):
        return [_one(value, name, types, expected)], True
    if not isinstance(value, (list, tuple)):
        raise _type_error(name, f"{expected}, or a list of them", value)
    if not value:
        raise ParameterError(name, f"is empty: give at least one ({expected})")
    return [_one(x, f"{name}[{i}]", types, expected) for i, x in enumerate(value)], False


def _progress(progress):
    if progress is None or callable(progress):
        return progress
    raise _type_error("progress", "None or a progress sink (sysid.progress.ProgressSink, or a callable "
                      "(total, label) -> Progress)", progress)


def _out(out):
    return _one(out, "out", (), "a path to write (str or os.PathLike)", optional=True)


def _viewer_files(opts, out, stem: str) -> None:
    """Options ``mcap`` / ``rrd`` write files into ``out``: refused without it, never ignored."""
    for name in ("mcap", "rrd"):
        if getattr(opts, name) and out is None:
            raise ParameterError(name, f"writes {stem}.{name} into the output directory: give out")


def _model(model, name: str = "model"):
    from sysid.identification.model import StateSpaceModel

    return _one(model, name, (StateSpaceModel,), "a StateSpaceModel or a model.json path")


def _geofence(geofence):
    from sysid.certification.geofence import Geofence

    return _one(geofence, "geofence", (Geofence,), "a Geofence or a geofence TOML path")


def _datasets(datasets, name: str = "datasets") -> tuple[list, bool]:
    from sysid.data.dataset import Dataset

    return _many(datasets, name, (Dataset,), "a Dataset or a dataset directory")


def ingest(log, out=None, *, progress=None, **options):
    """One flight log -> :class:`~sysid.data.dataset.Dataset` (a list of logs -> a list).

    ``options`` are the ingest stage's (:class:`sysid.data.stage.IngestOptions`), e.g.
    ``pose_topic``, ``frame``, ``rigid_body``, ``rate``.  With ``out`` the dataset
    directory is written too (several logs: one subdirectory each).
    """
    from sysid.data import stage
    from sysid.data.ingest import ingest as read

    logs, single = _many(log, "log", (), "a log path (str or os.PathLike)")
    out, progress = _out(out), _progress(progress)
    opts = stage.IngestOptions.from_mapping(options)
    if out is not None:
        datasets = [ds for _, ds in stage.run(logs, out, opts, progress=progress)]
    else:
        datasets = read([str(p) for p in logs], progress=progress, **opts.ingest_keywords())
    return datasets[0] if single else datasets


def identify(datasets, out=None, *, progress=None, **options):
    """Datasets (objects or directories) -> identified :class:`~sysid.identification.model.StateSpaceModel`.

    ``options`` are the identify stage's (:class:`sysid.identification.stage.IdentifyOptions`):
    ``order``, ``structure``, ``weight``, ``inputs``, ``delay``, ``holdout``, ...
    """
    from sysid.data.dataset import Dataset
    from sysid.identification import stage
    from sysid.identification.identify import identify as fit

    items, _ = _datasets(datasets)
    out, progress = _out(out), _progress(progress)
    opts = stage.IdentifyOptions.from_mapping(options)
    if out is not None and all(_is_path(d) for d in items):
        return stage.run(items, out, opts, progress=progress)
    paths = [str(d) if _is_path(d) else None for d in items]
    if out is not None:  # refused before the work, not after
        from sysid.outputs import check_out

        check_out(out, stage="identify", inputs=[p for p in paths if p])
    loaded = [Dataset.load(d) if _is_path(d) else d for d in items]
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
    ``on_training``, ``uncertainty``, ``disturbance_bound``, ...).  With ``out`` (and a model and
    datasets given as paths) the stage writes metrics.json (with the acceptance thresholds), plots and
    report.html; in memory the result is the same validation, the figures and thresholds aside.
    """
    from sysid.data.dataset import Dataset
    from sysid.identification.model import load_model
    from sysid.validation import stage
    from sysid.validation.validate import validate as check

    model = _model(model)
    items, _ = _datasets(datasets)
    out = _out(out)
    opts = stage.ValidateOptions.from_mapping(options)
    _viewer_files(opts, out, "validation")
    if out is not None:
        if not _is_path(model) or not all(_is_path(d) for d in items):
            raise TypeError("validate(..., out=...) writes the report of files: give the model and the "
                            "datasets as paths (model.json, dataset directories)")
        return stage.run(model, items, out, opts)[0]
    m = load_model(model) if _is_path(model) else model
    loaded = [Dataset.load(d) if _is_path(d) else d for d in items]
    return check(m, loaded, **stage.validate_keywords(opts))


def compare(models, datasets, out=None, **options):
    """Several models on the same flights -> :class:`~sysid.validation.compare.CompareResult`: ``sysid compare``.

    ``models``: models or model.json paths (a list; at least one); ``datasets``: Datasets or
    dataset directories.  ``options``: :class:`sysid.validation.compare.CompareOptions` (``names``,
    ``on_training``, ``max_lag``, ``confidence``, ``formats``).  Models given as paths are named
    after their files or directories, others ``model 1``, ``model 2``, ... (unless ``names``).
    With ``out`` (models and datasets as paths) compare.json, the plots and report.html are written.
    """
    from sysid.data.dataset import Dataset
    from sysid.identification.model import StateSpaceModel, load_model as load
    from sysid.validation import compare_stage
    from sysid.validation.compare import CompareOptions, compare as grade

    items, _ = _many(models, "models", (StateSpaceModel,), "a StateSpaceModel or a model.json path")
    sets, _ = _datasets(datasets)
    out = _out(out)
    opts = CompareOptions.from_mapping(options)
    if out is not None:
        if not all(_is_path(m) for m in items) or not all(_is_path(d) for d in sets):
            raise TypeError("compare(..., out=...) writes the report of files: give the models and the "
                            "datasets as paths (model.json, dataset directories)")
        return compare_stage.run(items, sets, out, opts)[0]
    files = compare_stage.model_files(items) if all(_is_path(m) for m in items) else None
    loaded = [load(m) if _is_path(m) else m for m in items]
    paths = [str(d) for d in sets] if all(_is_path(d) for d in sets) else None
    return grade(loaded, [Dataset.load(d) if _is_path(d) else d for d in sets], opts, model_sources=files,
                 dataset_sources=paths)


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

    model, geofence, out = _model(model), _geofence(geofence), _out(out)
    opts = stage.SynthesizeOptions.from_mapping(options)
    inputs = [str(p) for p in (model, geofence) if _is_path(p)]
    if out is not None:  # refused before the synthesis, not after
        from sysid.outputs import check_out

        check_out(out, stage="synthesize", inputs=inputs)
    m = load_model(model) if _is_path(model) else model
    fence = load_geofence(geofence) if _is_path(geofence) else geofence
    certs, families = stage.certify_model(m, fence, opts)
    A, C = stage.certified_matrices(m)
    if out is not None:
        from sysid.outputs import check_out, written

        check_out(out, stage="synthesize", inputs=inputs)
        write_certificates(Path(out) / "certificates.json", A, C, fence, opts.synthesis_options(), certs, families)
        written(Path(out) / "certificates.json")
    return CertificateSet(A, C, fence, opts.synthesis_options(), tuple(certs), tuple(families))


def synthesize(model, geofence, out=None, **options):
    """``sysid synthesize`` by its command's name: :func:`certify` (the same function)."""
    return certify(model, geofence, out, **options)


def scenario(bundle, scenario="requests", out=None, **options):
    """Fly a scenario in closed loop with a bundle's governor: ``sysid scenario``.

    ``bundle``: a bundle.json (or a loaded :class:`erg.Bundle`); ``scenario``: a scenario name
    (:data:`sysid.closedloop.stage.NAMES`), or any name with ``requests=[[x, y, z, t], ...]``.
    ``options``: :class:`sysid.closedloop.stage.ScenarioOptions` (``plant``, ``requests``,
    ``seed``, ``circulation``, ...).  Returns the flight's result (``.metrics``); with ``out``,
    metrics.json and the plots (unless ``plots=False``) are written there too.
    """
    from erg import Bundle
    from sysid.closedloop import stage

    _one(bundle, "bundle", (Bundle,), "a bundle.json or an erg.Bundle")
    if not isinstance(scenario, str):
        raise _type_error("scenario", "a scenario name", scenario)
    out = _out(out)
    opts = stage.ScenarioOptions.from_mapping(options)
    _viewer_files(opts, out, "scenario")
    if out is not None:
        if not _is_path(bundle):
            raise TypeError("bundle: give the bundle.json path to write a scenario (its outputs name it)")
        return stage.run(bundle, scenario, out, opts)
    loaded = stage.load(bundle) if _is_path(bundle) else bundle
    result, _ = stage.fly(loaded, scenario, opts)
    return result


def simulate(out, **options):
    """Fly a named scenario on the simulator and write it as a log at ``out``: ``sysid simulate``.

    ``options``: :class:`sysid.sim.stage.SimulateOptions` (``scenario``, ``seed``, ``duration``,
    ``format``, ``truth``, ``force``).  Returns the :class:`sysid.sim.flight.Flight` (its ground truth included).
    """
    from sysid.sim.stage import SimulateOptions, run

    _one(out, "out", (), "a path to write (str or os.PathLike)")
    flight, _ = run(out, SimulateOptions.from_mapping(options))
    return flight


def export_c(bundle, out, **options):
    """The bundle as a C99 header plus the governor runtime in directory ``out``: ``sysid export-c``.

    ``bundle``: a bundle.json (verified by :func:`erg.load_bundle` first); ``options``:
    :class:`sysid.deploy.export_c.ExportOptions` (``accept_below_thresholds``).  Returns the directory
    (a :class:`pathlib.Path`); an existing ``out`` is replaced only if an earlier export wrote it.
    """
    from sysid.deploy.export_c import ExportOptions, run

    _one(bundle, "bundle", (), "a bundle.json path")
    if out is None:
        raise TypeError("out: give the directory to write the C files to")
    out = _out(out)
    import warnings as _warnings

    path, notes = run(bundle, out, ExportOptions.from_mapping(options))
    for line in notes:
        _warnings.warn(line, stacklevel=2)
    return path


def bundle(model, certificates, *, validation=None, out=None, **options) -> dict:
    """The controller bundle document (``bundle.json``; :func:`erg.load_bundle` reads it).

    ``model``: a model or model.json; ``certificates``: what :func:`certify` returned (or a
    certificates.json); ``validation``: what :func:`validate` returned, a metrics dict, or a
    metrics.json.  ``options``: :class:`sysid.deploy.stage.BundleOptions` (``kappa``, ``eta``,
    ``zeta``, ``delta``, ``rate``).  With ``out`` the bundle is written atomically.
    """
    from sysid.certification.certificates import CertificateSet, read_certificates
    from sysid.deploy import stage
    from sysid.deploy.bundle import (EstimatorSettings, build_bundle, read_validation, validation_summary,
                                     write_bundle)
    from sysid.identification.model import load_model
    from sysid.validation.validate import ValidationResult

    model, out = _model(model), _out(out)
    certificates = _one(certificates, "certificates", (CertificateSet,),
                        "a CertificateSet (what certify returns) or a certificates.json path")
    validation = _one(validation, "validation", (ValidationResult, dict),
                      "a ValidationResult (what validate returns), a metrics dict or a metrics.json path",
                      optional=True)
    opts = stage.BundleOptions.from_mapping(options)
    inputs = [str(p) for p in (model, certificates, validation) if _is_path(p)]
    if out is not None:  # refused before the bundle is built, not after
        from sysid.outputs import check_out

        check_out(out, stage="bundle", inputs=inputs)
    m = load_model(model) if _is_path(model) else model
    certs = read_certificates(certificates) if _is_path(certificates) else certificates
    summary = None
    if validation is not None:
        # the same summary, verdict and acceptance thresholds as `sysid bundle --validation`
        in_file = _is_path(validation)
        metrics = read_validation(validation) if in_file else (
            validation if isinstance(validation, dict) else validation.metrics())
        where = validation if in_file else "validation"
        summary = validation_summary(metrics, where=where, graded=in_file)
        summary.update(stage.judged(metrics, where, opts))
    estimator = EstimatorSettings(rate_hz=opts.rate) if opts.rate is not None else None
    doc = build_bundle(m, certs, geofence=certs.geofence, validation=summary, erg=opts.erg_parameters(),
                       estimator=estimator, accept_below_thresholds=opts.accept_below_thresholds)
    if out is not None:
        from sysid.outputs import check_out, written

        check_out(out, stage="bundle", inputs=inputs)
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

    geofence, out = _geofence(geofence), _out(out)
    opts = experiment.DesignOptions.from_mapping(options)
    if out is not None:
        return experiment.run(geofence, out, opts)
    fence = load_geofence(geofence) if _is_path(geofence) else geofence
    return experiment.design(fence, opts)


def load_model(path):
    """model.json (or the directory holding it) -> :class:`~sysid.identification.model.StateSpaceModel`."""
    from sysid.identification.model import load_model as load

    return load(_one(path, "path", (), "a model.json path (str or os.PathLike)"))


def load_dataset(path):
    """A dataset directory (what ``sysid ingest`` writes) -> :class:`~sysid.data.dataset.Dataset`."""
    from sysid.data.dataset import Dataset

    return Dataset.load(_one(path, "path", (), "a dataset directory path (str or os.PathLike)"))


def load_geofence(path):
    """A geofence TOML file -> :class:`~sysid.certification.geofence.Geofence`."""
    from sysid.certification.geofence import load_geofence as load

    return load(_one(path, "path", (), "a geofence TOML path (str or os.PathLike)"))


def _n4sid_class():
    from sysid.identification import n4sid

    class N4SID(n4sid.N4SID):
        __doc__ = n4sid.N4SID.__doc__

        def fit(self, data, y=None, *, dt=None, progress=None) -> "N4SID":
            _check_fit_data(data, y)
            _progress(progress)
            _check_max_order(self._validate())
            return super().fit(data, y, dt=dt, progress=progress)

        fit.__doc__ = n4sid.N4SID.fit.__doc__

        def _fitted(self, name):
            from sysid.errors import NotFittedError

            try:
                return super()._fitted(name)
            except AttributeError as exc:
                raise NotFittedError(str(exc)) from None

    N4SID.__module__, N4SID.__qualname__ = __name__, "N4SID"
    return N4SID


def _check_max_order(opts) -> None:
    """``max_order`` within the bound of ``order`` (:data:`sysid.identification.stage.MAX_ORDER`)."""
    from sysid.identification.options import AXES, MAX_ORDER

    top = MAX_ORDER // len(AXES) if opts.structure == "decoupled" else MAX_ORDER
    if opts.max_order is not None and opts.max_order > top:
        raise ParameterError("max_order", f"must be <= {top} per identified block ({opts.structure}), "
                                          f"got {opts.max_order}")


def _check_fit_data(data, y) -> None:
    """What :meth:`N4SID.fit` takes, checked first: no arrays without samples or channels, no other types."""
    import numpy as np

    from sysid.data.dataset import Dataset, IOData

    if data is None or isinstance(data, (str, bytes, os.PathLike, dict, set)) or np.isscalar(data):
        raise _type_error("data", "a Dataset, a list of Datasets or IOData, or an input array u (N, m)", data)
    if y is None:
        return
    single = isinstance(data, np.ndarray) or (isinstance(data, (list, tuple)) and data and np.ndim(data[0]) <= 1
                                              and not isinstance(data[0], np.ndarray))
    pairs = [("u", data), ("y", y)] if single else [
        (f"{arg}[{k}]", a) for arg, arrays in (("u", data), ("y", y)) if isinstance(arrays, (list, tuple))
        for k, a in enumerate(arrays)]
    for name, a in pairs:
        if isinstance(a, (Dataset, IOData)):
            raise _type_error(name, "an array (N, channels) beside y", a)
        try:
            shape = np.shape(a) if isinstance(a, (np.ndarray, list, tuple)) else None
        except ValueError:  # nested lists of unequal lengths
            raise IdentificationError(name, "is not a rectangular array (rows of unequal lengths)") from None
        if shape is not None and (len(shape) == 0 or 0 in shape):
            raise IdentificationError(name, f"holds no samples (shape {shape}); give an array (N, channels), N > 0")


def __getattr__(name: str):
    if name == "N4SID":
        value = globals()["N4SID"] = _n4sid_class()
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
