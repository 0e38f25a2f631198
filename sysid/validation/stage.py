"""The validate stage: a model and datasets in, ``metrics.json``, plots and ``report.html`` out.

:func:`run` is what ``sysid validate`` and the pipeline's ``validate`` stage call;
:class:`ValidateOptions` is the one definition of the stage's options (flags,
pipeline keys and keywords are derived from it, see :mod:`sysid.options`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from sysid.options import Options, ParameterError, boolean, declared, integer, names, number, option, optional
from sysid.viz.options import ViewerOptions

FORMATS = ("png", "svg", "pdf")
"""Formats the plots can be written in."""
MCAP = "validation.mcap"
"""The Foxglove file of option ``mcap`` in the output directory."""
RRD = "validation.rrd"
"""The Rerun recording of option ``rrd`` in the output directory."""


def _formats(v):
    if v in ((), [], "", "none"):
        return ()  # no figures: metrics.json and a report without plots (the figures are most of the time)
    out = names(FORMATS)(v)
    if "png" not in out and "svg" not in out:
        raise ValueError(f"must include png or svg (the report embeds one of them), got {', '.join(out)}")
    return tuple(dict.fromkeys(out))


def _horizons(v):
    items = [a for a in v.split(",") if a.strip()] if isinstance(v, str) else list(v)
    out = tuple(integer(minimum=1)(a) for a in items)
    if len(out) > 16 or (out and max(out) > 100_000):
        raise ValueError(f"at most 16 horizons of at most 100000 samples, got {v!r}")
    return tuple(sorted(set(out)))


@dataclass(frozen=True)
class ValidateOptions(Options):
    """Options of the validate stage."""

    stage = "validate"
    on_training: bool = option(False, "evaluate the TRAINING segments (labelled so; not a validation)")
    max_lag: int = option(25, "lags of the residual tests [samples]", convert=integer(minimum=1), metavar="L")
    confidence: float = option(0.99, "level of the test bands",
                               convert=number(0.0, 1.0, strict_min=True, strict_max=True), metavar="C")
    min_fit: float | None = option(None, "acceptance: smallest simulation fit accepted on every axis [percent]; "
                                   "unset: no fit threshold", convert=optional(number(-1e9, 100.0)),
                                   metavar="PERCENT", kind="float")
    require_white: bool = option(False, "acceptance: the residuals must be white on every axis",
                                 convert=boolean)
    require_uncorrelated: bool = option(False, "acceptance: the residuals must not follow any past reference "
                                        "on any axis", convert=boolean)
    predict_horizons: tuple = option((1, 10, 50), "horizons of the prediction from the measured state "
                                     "[samples], comma-separated: metrics.json 'prediction' gives the mean position "
                                     "error at each", convert=_horizons, metavar="H[,H...]", kind="list of int")
    uncertainty: str = option("leave-one-flight-out", "model set for the confidence regions and the bands on the "
                              "Bode and step plots: refit on all training flights but one, each in turn, or on "
                              "a block bootstrap of the training segments (slower), or none",
                              choices=("leave-one-flight-out", "bootstrap", "none"))
    uncertainty_n: int | None = option(None, "bootstrap refits (automatic: 20); only with uncertainty = bootstrap",
                                       convert=optional(integer(minimum=2, maximum=1000)), metavar="N",
                                       kind="int")
    uncertainty_seed: int = option(0, "seed of the bootstrap draws", convert=integer(minimum=0), metavar="SEED")
    disturbance_bound: bool = option(True, "measure the input disturbance bound w (a linear program per "
                                           "evaluated segment; off: the simulation error bound only)",
                                     convert=boolean, negated=True)
    formats: tuple = option(("png",), "plot formats, comma-separated (png, svg, pdf); the report embeds png "
                            "(or svg) and links the others; none (an empty list): no plots, metrics.json and "
                            "the report's tables only", convert=_formats, flag="--format",
                            metavar="png[,svg,pdf]|none", kind="list of \"png\" | \"svg\" | \"pdf\"")
    mcap: bool = declared(ViewerOptions, "mcap")
    rrd: bool = declared(ViewerOptions, "rrd")


    def validated(self):
        new = super().validated()
        if new.uncertainty_n is not None and new.uncertainty != "bootstrap":
            raise ParameterError("uncertainty_n", f"is the number of bootstrap refits; uncertainty is "
                                 f"{new.uncertainty!r} (set it to 'bootstrap' or leave {{name}} unset)")
        return new


def validate_keywords(options: ValidateOptions) -> dict:
    """The keywords of :func:`sysid.validation.validate.validate` that ``options`` set (the same for
    the stage and for ``sysid.validate`` in memory; the acceptance thresholds, figures and viewer
    files are the stage's own)."""
    return {name: getattr(options, name) for name in (
        "on_training", "max_lag", "confidence", "predict_horizons", "uncertainty", "uncertainty_n",
        "uncertainty_seed", "disturbance_bound")}


def run(model, datasets, out, options: ValidateOptions | None = None):
    """Validate ``model`` (a path to model.json or its directory) on ``datasets`` (dataset
    directories; a directory holding several means all of them) and write ``out/``
    atomically: metrics.json (with the ``verdict`` per axis and the ``acceptance`` record),
    every plot in each of ``options.formats``, report.html (validation.mcap with ``options.mcap``, validation.rrd
    with ``options.rrd``).

    Returns the :class:`~sysid.validation.validate.ValidationResult` and the metrics
    dictionary written.
    """
    from sysid.atomic import atomic_dir
    from sysid.data.dataset import Dataset
    from sysid.digest import file_sha256
    from sysid.identification.identify import dataset_paths
    from sysid.identification.model import load_model
    from sysid.outputs import check_out
    from sysid.validation.plots import encoded_figures, validation_figures
    from sysid.validation.report import render_report
    from sysid.validation.validate import validate
    from sysid.validation.verdict import acceptance

    options = (options or ValidateOptions()).validated()
    data_in = [str(p) for p in ([datasets] if isinstance(datasets, (str, Path)) else datasets)]
    check_out(out, stage="validate", inputs=[str(model), *data_in])
    model_path = Path(model)
    loaded = load_model(model_path)
    model_src = str(model_path / "model.json" if model_path.is_dir() else model_path)
    data = [str(p) for p in dataset_paths(data_in)]
    sets = [Dataset.load(p) for p in data]
    result = validate(loaded, sets, model_source=model_src, dataset_sources=data, **validate_keywords(options))
    metrics = result.metrics()
    metrics["inputs"] = {"model": model_src, "datasets": data}
    metrics.setdefault("model", {}).update(path=model_src, sha256=file_sha256(model_src))  # what these figures grade
    metrics["acceptance"] = acceptance(metrics, min_fit=options.min_fit, require_white=options.require_white,
                                       require_uncorrelated=options.require_uncorrelated,
                                       verdict_=metrics["verdict"])
    figures = validation_figures(result) if options.formats else {}
    encoded = encoded_figures(figures, options.formats)
    metrics["plots"] = encoded.listing(options.formats)
    title = "Model validation" + (" (ON TRAINING DATA)" if result.on_training else "")
    page = render_report(metrics, encoded.images, model=result.model, datasets=list(zip(data, sets)), title=title,
                         image_format=encoded.embed, links=encoded.links)
    out = Path(out)
    with atomic_dir(out) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
        for (stem, fmt), blob in encoded.files.items():
            (tmp / f"{stem}.{fmt}").write_bytes(blob)
        (tmp / "report.html").write_text(page, encoding="utf-8")
        if options.mcap or options.rrd:
            from sysid.validation.views import validation_scene
            from sysid.viz import foxglove, rrd

            scene = validation_scene(result, {"model": model_src, "model_sha256": metrics["model"]["sha256"]})
            if options.mcap:
                foxglove.write(scene, tmp / MCAP)
            if options.rrd:
                rrd.write(scene, tmp / RRD)
    return result, metrics


def summary_lines(result, metrics, out) -> list[str]:
    """What the command prints after a run: the verdict first, then the fits and the files."""
    from sysid.validation.verdict import STATUS_WORDS

    v = metrics.get("verdict") or {}
    lines = []
    if v:
        lines.append(f"verdict: {STATUS_WORDS.get(v['status'], v['status'])} ({v['status']}): {v['headline']}")
        for axis, a in v["axes"].items():
            checks = a["checks"]
            words = ", ".join(f"{label} {_word(checks[key]['passed'])}" for key, label in
                              (("fit", "fit vs baselines"), ("whiteness", "white residuals"),
                               ("input_correlation", "residuals independent of the references")))
            lines.append(f"   {axis}: {words}")
            if a["status"] != "green":
                lines += [f"      {m}" for m in a["messages"]]
    acc = metrics.get("acceptance")
    th = (acc or {}).get("thresholds") or {}
    if th.get("min_fit") is not None or th.get("require_white") or th.get("require_uncorrelated"):
        lines.append("acceptance: " + ("passed" if acc["passed"] else "FAILED (the bundle stage will refuse "
                                                                   "this model): " + " ".join(acc["failures"])))
    fit = ", ".join(f"{a} {v:.1f} %" for a, v in zip(result.outputs, result.fit_percent))
    base = metrics["baselines"].get("identity", {})
    ident = ", ".join(f"{a} {v:.1f} %" for a, v in base.items() if v is not None)
    lines.append(f"validated on {metrics['evaluated_on']} segments: fit {fit}"
                 + (f" (identity baseline {ident})" if ident else ""))
    for role, r in metrics.get("by_role", {}).items():
        lines.append(f"   {role}: fit " + ", ".join(f"{a} {v:.1f} %" for a, v in r["fit_percent"].items()
                                                   if v is not None))
    eb = metrics.get("error_bound") or {}
    if eb:
        axes = [a for a in result.outputs if isinstance(eb.get(a), dict)]
        text = ", ".join(f"{a} {_mm(eb[a]['max_abs_error'])} / {_mm(eb[a]['p99_abs_error'])}" for a in axes)
        lines.append(f"error bound (worst / 99 %) on {len(eb.get('flights') or [])} flight(s): {text} mm")
        if any("w" in eb[a] for a in axes):
            lines.append("   input disturbance w: " + ", ".join(f"{a} {_mm(eb[a].get('w'))}" for a in axes)
                         + " mm of reference")
    unc = metrics.get("uncertainty") or {}
    if unc:
        if unc.get("n_models"):
            dc = unc.get("dc_gain") or {}
            lines.append(f"model set ({unc['method']}, {unc['n_models']} refits): DC gain "
                         + ", ".join(f"{a} {d['nominal']:.4f} +- {d['se']:.4f}" for a, d in dc.items()
                                     if d.get("nominal") is not None and d.get("se") is not None))
        else:
            lines.append(f"no model set ({unc.get('method')}): {unc.get('unavailable')}")
    plots = metrics.get("plots") or {}
    n_plots = len({f.rsplit(".", 1)[0] for f in plots.get("files", [])}) or sum(1 for _ in Path(out).glob("*.png"))
    if plots.get("formats") == []:
        lines.append(f"wrote {out}/metrics.json and report.html (no plots: formats none)")
    else:
        fmts = ", ".join(plots.get("formats") or ["png"])
        lines.append(f"wrote {out}/metrics.json, {n_plots} plots ({fmts}), report.html")
    for name, viewer in ((MCAP, "Foxglove"), (RRD, "Rerun")):
        if (Path(out) / name).is_file():
            lines.append(f"wrote {out}/{name} (open it in {viewer}: docs/foxglove.md)")
    return lines


def _mm(v) -> str:
    return "n/a" if v is None else f"{1e3 * v:.1f}"


def _word(passed) -> str:
    return "not tested" if passed is None else ("pass" if passed else "FAIL")
