"""``sysid identify DATASET... --out DIR``: subspace identification, writes DIR/model.json."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ..errors import IdentificationError
from ..progress import add_verbosity_arguments, sink_for, verbosity_of


def _order(text: str):
    if text == "auto":
        return "auto"
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"order must be a positive integer or 'auto', got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"order must be >= 1, got {value}")
    return value


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "identify",
        help="identify a linear model (N4SID) from ingested datasets",
        description="Subspace identification of reference -> position; writes DIR/model.json atomically.",
    )
    p.add_argument("datasets", nargs="+", metavar="DATASET", help="dataset directories from `sysid ingest`")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (model.json)")
    p.add_argument("--order", type=_order, default="auto", help="state dimension (per axis if decoupled) or 'auto'")
    p.add_argument("--structure", choices=("full", "decoupled"), default="decoupled")
    p.add_argument("--weight", choices=("n4sid", "moesp", "cva"), default="moesp")
    p.add_argument("--horizon", type=int, default=None, help="block rows of the Hankel matrix (default: automatic)")
    p.add_argument("--holdout", choices=("last", "none"), default="last",
                   help="hold out the last flight (or last segment) for validation")
    p.add_argument("--dc-gain-identity", action="store_true", help="constrain the DC gain to the identity")
    p.add_argument("--cb-zero", action="store_true",
                   help="constrain C B = 0 so the second state block is exactly the velocity")
    p.add_argument("--no-enforce-stability", action="store_true", help="keep an unstable A as identified")
    add_verbosity_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..identify import identify_paths
    from ..outputs import check_out

    check_out(args.out, stage="identify", inputs=args.datasets)
    if args.horizon is not None and args.horizon < 2:
        raise IdentificationError("--horizon", f"must be >= 2, got {args.horizon}")
    model = identify_paths(
        args.datasets,
        holdout=args.holdout,
        order=args.order,
        structure=args.structure,
        weight=args.weight,
        horizon=args.horizon,
        dc_gain_identity=args.dc_gain_identity,
        cb_zero=args.cb_zero,
        enforce_stability=not args.no_enforce_stability,
        progress=sink_for(verbosity_of(args)),
    )
    path = model.save(Path(args.out) / "model.json")
    eig = np.linalg.eigvals(model.continuous.A)
    fit = model.decisions.get("holdout_fit")
    fit_text = ", ".join(f"{k} {v:.1f} %" for k, v in fit.items()) if fit else "none held out"
    print(f"wrote {path}: order {model.order} ({model.structure}), held-out fit {fit_text}")
    print("continuous eigenvalues: " + ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in eig))
    return 0
