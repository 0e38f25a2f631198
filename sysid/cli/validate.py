"""``sysid validate MODEL --data DATASET... --out DIR``: held-out fit, residual tests, plots, report.

Writes ``DIR/metrics.json``, one PNG per plot and ``DIR/report.html``
(self-contained).  Every segment given that the model was not trained on is
evaluated: its own held-out split, and flights identification never saw
(labelled ``unseen``); training segments are skipped with a note.
``--on-training`` evaluates the training segments instead and says so in every
output.  ``DIR`` appears complete or not at all.
"""

from __future__ import annotations

import json
from pathlib import Path

from sysid.errors import DatasetError, InputError


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "validate",
        help="validate an identified model on held-out flights (metrics.json, plots, report.html)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("model", metavar="MODEL", help="model.json (or the directory holding it)")
    p.add_argument("--data", nargs="+", required=True, metavar="DATASET",
                   help="dataset directories (sysid ingest; a directory holding several means all of them)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--on-training", action="store_true", help="evaluate the TRAINING segments (labelled so; not a validation)"
    )
    p.add_argument("--max-lag", type=int, default=25, metavar="L", help="lags of the residual tests [samples] (25)")
    p.add_argument("--confidence", type=float, default=0.99, metavar="C", help="level of the test bands (0.99)")
    p.set_defaults(func=run)


def run(args) -> int:
    from sysid.atomic import atomic_dir
    from sysid.data.dataset import Dataset
    from sysid.identification.identify import dataset_paths
    from sysid.identification.model import load_model
    from sysid.validation.plots import png_bytes, validation_figures
    from sysid.validation.report import render_report
    from sysid.validation.validate import validate

    if args.max_lag < 1:
        raise InputError("--max-lag", f"must be >= 1, got {args.max_lag}")
    if not 0.0 < args.confidence < 1.0:
        raise InputError("--confidence", f"must be in (0, 1), got {args.confidence}")
    from sysid.outputs import check_out

    check_out(args.out, stage="validate", inputs=[args.model, *args.data])
    model_path = Path(args.model)
    model = load_model(model_path)
    model_src = str(model_path / "model.json" if model_path.is_dir() else model_path)
    data = [str(p) for p in dataset_paths(args.data)]  # a directory of datasets means all of them
    datasets = [Dataset.load(p) for p in data]
    out = Path(args.out)
    for p in args.data:
        if Path(p).resolve() == out.resolve():
            raise DatasetError(args.out, "--out is one of the input datasets; it would be replaced")
    result = validate(
        model,
        datasets,
        on_training=args.on_training,
        max_lag=args.max_lag,
        confidence=args.confidence,
        model_source=model_src,
        dataset_sources=data,
    )
    metrics = result.metrics()
    from sysid.deploy.bundle import file_sha256

    metrics["inputs"] = {"model": model_src, "datasets": data}
    metrics.setdefault("model", {}).update(path=model_src, sha256=file_sha256(model_src))  # what these figures grade
    figures = validation_figures(result)
    images = {stem: png_bytes(fig) for stem, fig in figures.items()}
    title = "Model validation" + (" (ON TRAINING DATA)" if result.on_training else "")
    page = render_report(metrics, images, model=result.model, datasets=list(zip(data, datasets)), title=title)
    with atomic_dir(out) as tmp:
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
        for stem, png in images.items():
            (tmp / f"{stem}.png").write_bytes(png)
        (tmp / "report.html").write_text(page, encoding="utf-8")
    fit = ", ".join(f"{a} {v:.1f} %" for a, v in zip(result.outputs, result.fit_percent))
    base = metrics["baselines"].get("identity", {})
    ident = ", ".join(f"{a} {v:.1f} %" for a, v in base.items() if v is not None)
    print(f"validated on {metrics['evaluated_on']} segments: fit {fit}" + (f" (identity baseline {ident})" if ident else ""))
    for role, r in metrics.get("by_role", {}).items():
        print(f"   {role}: fit " + ", ".join(f"{a} {v:.1f} %" for a, v in r["fit_percent"].items() if v is not None))
    print(f"wrote {out}/metrics.json, {len(images)} plots, report.html")
    return 0
