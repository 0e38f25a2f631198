"""``sysid validate MODEL --data DATASET... --out DIR``: held-out fit, residual tests, plots, report.

Writes ``DIR/metrics.json``, every plot in each ``--format`` (png by default;
svg and pdf for print) and ``DIR/report.html`` (self-contained; it embeds the
PNG, or the SVG, and links the other formats).  Every segment given that the
model was not trained on is evaluated: its own held-out split, and flights
identification never saw (labelled ``unseen``); training segments are skipped
with a note.  ``--on-training`` evaluates the training segments instead and
says so in every output.  ``DIR`` appears complete or not at all.

The verdict (printed first, in metrics.json and atop the report) grades each
axis: the fit against the baselines, white residuals, residuals independent of
the references, each with what it means.  ``--min-fit``, ``--require-white``
and ``--require-uncorrelated`` make them requirements: the result is recorded
as ``acceptance`` in metrics.json, for ``sysid bundle`` to refuse a model that
fails it.  Positions are in the paper's frame: x north, y east, z down.
"""

from __future__ import annotations

from sysid.validation.stage import ValidateOptions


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
    ValidateOptions.add_arguments(p)
    p.set_defaults(func=run, options=ValidateOptions)


def run(args) -> int:
    from sysid.cli._checks import check_datasets
    from sysid.validation import stage

    check_datasets(args.data)
    result, metrics = stage.run(args.model, args.data, args.out, ValidateOptions.from_args(args))
    print("\n".join(stage.summary_lines(result, metrics, args.out)))
    return 0
