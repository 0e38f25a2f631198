"""The validate stage: a model and datasets in, ``metrics.json``, plots and ``report.html`` out.

:func:`run` is what ``sysid validate`` and the pipeline's ``validate`` stage call;
:class:`ValidateOptions` is the one definition of the stage's options (flags,
pipeline keys and keywords are derived from it, see :mod:`sysid.options`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from sysid.options import Options, integer, number, option


@dataclass(frozen=True)
class ValidateOptions(Options):
    """Options of the validate stage."""

    stage = "validate"
    on_training: bool = option(False, "evaluate the TRAINING segments (labelled so; not a validation)")
    max_lag: int = option(25, "lags of the residual tests [samples]", convert=integer(minimum=1), metavar="L")
    confidence: float = option(0.99, "level of the test bands",
                               convert=number(0.0, 1.0, strict_min=True, strict_max=True), metavar="C")


def run(model, datasets, out, options: ValidateOptions | None = None):
    """Validate ``model`` (a path to model.json or its directory) on ``datasets`` (dataset
    directories; a directory holding several means all of them) and write ``out/``
    atomically: metrics.json, one PNG per plot, report.html.

    Returns the :class:`~sysid.validation.validate.ValidationResult` and the metrics
    dictionary written.
    """
    from sysid.atomic import atomic_dir
    from sysid.data.dataset import Dataset
    from sysid.deploy.bundle import file_sha256
    from sysid.identification.identify import dataset_paths
    from sysid.identification.model import load_model
    from sysid.outputs import check_out
    from sysid.validation.plots import png_bytes, validation_figures
    from sysid.validation.report import render_report
    from sysid.validation.validate import validate

    options = (options or ValidateOptions()).validated()
    data_in = [str(p) for p in ([datasets] if isinstance(datasets, (str, Path)) else datasets)]
    check_out(out, stage="validate", inputs=[str(model), *data_in])
    model_path = Path(model)
    loaded = load_model(model_path)
    model_src = str(model_path / "model.json" if model_path.is_dir() else model_path)
    data = [str(p) for p in dataset_paths(data_in)]
    sets = [Dataset.load(p) for p in data]
    result = validate(loaded, sets, on_training=options.on_training, max_lag=options.max_lag,
                      confidence=options.confidence, model_source=model_src, dataset_sources=data)
    metrics = result.metrics()
    metrics["inputs"] = {"model": model_src, "datasets": data}
    metrics.setdefault("model", {}).update(path=model_src, sha256=file_sha256(model_src))  # what these figures grade
    figures = validation_figures(result)
    images = {stem: png_bytes(fig) for stem, fig in figures.items()}
    title = "Model validation" + (" (ON TRAINING DATA)" if result.on_training else "")
    page = render_report(metrics, images, model=result.model, datasets=list(zip(data, sets)), title=title)
    out = Path(out)
    with atomic_dir(out) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
        for stem, png in images.items():
            (tmp / f"{stem}.png").write_bytes(png)
        (tmp / "report.html").write_text(page, encoding="utf-8")
    return result, metrics


def summary_lines(result, metrics, out) -> list[str]:
    """What the command prints after a run."""
    fit = ", ".join(f"{a} {v:.1f} %" for a, v in zip(result.outputs, result.fit_percent))
    base = metrics["baselines"].get("identity", {})
    ident = ", ".join(f"{a} {v:.1f} %" for a, v in base.items() if v is not None)
    lines = [f"validated on {metrics['evaluated_on']} segments: fit {fit}"
             + (f" (identity baseline {ident})" if ident else "")]
    for role, r in metrics.get("by_role", {}).items():
        lines.append(f"   {role}: fit " + ", ".join(f"{a} {v:.1f} %" for a, v in r["fit_percent"].items()
                                                   if v is not None))
    n_plots = sum(1 for p in Path(out).glob("*.png"))
    lines.append(f"wrote {out}/metrics.json, {n_plots} plots, report.html")
    return lines
