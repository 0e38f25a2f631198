"""``sysid identify DATASET... --out DIR``: subspace identification, writes DIR/model.json."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from sysid.errors import IdentificationError
from sysid.progress import add_verbosity_arguments, sink_for, verbosity_of


def _order(text: str):
    """``auto``, a total state dimension ``N``, or per-axis orders ``x=3,y=3,z=2``."""
    if text == "auto":
        return "auto"
    if "=" in text:
        return _per_axis(text, "order", minimum=1)
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"order must be a positive integer (the model's state dimension), x=..,y=..,z=.. or 'auto', got {text!r}"
        ) from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"order must be >= 1, got {value}")
    return value


def _delay(text: str):
    """``auto``, or an input delay ``N`` [samples], or per axis ``x=2,y=2,z=3``."""
    if text == "auto":
        return "auto"
    if "=" in text:
        return _per_axis(text, "delay", minimum=0)
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"delay must be 'auto' or an integer >= 0 [samples], got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"delay must be >= 0 [samples], got {value}")
    return value


def _per_axis(text: str, what: str, minimum: int) -> dict:
    out = {}
    for part in text.split(","):
        axis, _, value = part.partition("=")
        axis = axis.strip()
        if axis not in ("x", "y", "z") or axis in out:
            raise argparse.ArgumentTypeError(f"{what} per axis is written x=..,y=..,z=.., got {text!r}")
        try:
            out[axis] = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{what} of axis {axis} must be an integer, got {value!r}") from None
        if out[axis] < minimum:
            raise argparse.ArgumentTypeError(f"{what} of axis {axis} must be >= {minimum}, got {out[axis]}")
    if set(out) != {"x", "y", "z"}:
        raise argparse.ArgumentTypeError(f"{what} per axis needs x, y and z, got {text!r}")
    return out


def _inputs(text: str) -> tuple[str, ...]:
    from sysid.data.dataset import INPUT_CHANNELS

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in INPUT_CHANNELS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(
            f"inputs are a comma-separated list of {', '.join(INPUT_CHANNELS)}, got {text!r}"
        )
    if "position" not in names:
        raise argparse.ArgumentTypeError(f"inputs must include position (the reference the governor commands), "
                                         f"got {text!r}")
    return names


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "identify",
        help="identify a linear model (N4SID) from ingested datasets",
        description="Subspace identification of reference -> position; writes DIR/model.json atomically.",
    )
    p.add_argument("datasets", nargs="+", metavar="DATASET",
                   help="dataset directories from `sysid ingest` (a directory holding several means all of them)")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (model.json)")
    p.add_argument("--order", type=_order, default="auto",
                   help="state dimension of the whole model (without delay states), per axis as x=3,y=3,z=2, "
                        "or 'auto' (default)")
    p.add_argument("--inputs", type=_inputs, default=("position",), metavar="position[,velocity]",
                   help="reference channels driving the model (default position); axis i gets (ref_i, ref_v_i)")
    p.add_argument("--delay", type=_delay, default=0, metavar="auto|N",
                   help="input delay [samples] per axis, added as states; 'auto' estimates it on held-out fit "
                        "(default 0)")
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
    from sysid.identification.identify import MissingInputError
    from sysid.outputs import check_out

    check_out(args.out, stage="identify", inputs=args.datasets)
    if args.horizon is not None and args.horizon < 2:
        raise IdentificationError("--horizon", f"must be >= 2, got {args.horizon}")
    if isinstance(args.order, int) and args.structure == "decoupled" and args.order % 3:
        k = args.order // 3
        raise IdentificationError(
            "--order", f"{args.order} states (the whole model) do not split evenly over the 3 axes of the "
            f"decoupled structure; give per-axis orders, e.g. --order x={k + 1},y={k + 1},z={max(k, 1)}"
        )
    try:
        model = _identify(args)
    except MissingInputError as exc:
        raise MissingInputError(exc.source, exc.missing, exc.requested, option="--inputs") from None
    path = model.save(Path(args.out) / "model.json")
    eig = np.linalg.eigvals(model.continuous.A)
    fit = model.decisions.get("holdout_fit")
    fit_text = ", ".join(f"{k} {v:.1f} %" for k, v in fit.items()) if fit else "none held out"
    delay = model.delay or {}
    delay_text = (", delay " + ", ".join(f"{a} {d['samples']} ({1e3 * d['seconds']:.0f} ms)" for a, d in delay.items())
                  if delay else "")
    print(f"wrote {path}: order {model.order} ({model.structure}; inputs {', '.join(model.inputs)}{delay_text}), "
          f"held-out fit {fit_text}")
    print("continuous eigenvalues: " + ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in eig))
    return 0


def _identify(args):
    from sysid.identification.identify import identify_paths

    return identify_paths(
        args.datasets,
        holdout=args.holdout,
        inputs=args.inputs,
        order=args.order,
        delay=args.delay,
        structure=args.structure,
        weight=args.weight,
        horizon=args.horizon,
        dc_gain_identity=args.dc_gain_identity,
        cb_zero=args.cb_zero,
        enforce_stability=not args.no_enforce_stability,
        progress=sink_for(verbosity_of(args)),
    )
