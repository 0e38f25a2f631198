"""``sysid synthesize MODEL --geofence FILE --out DIR [--objective trace|logdet|lyapunov] [--robust-from METRICS]``.

Computes one Lyapunov certificate per geofence constraint for the model's
continuous state matrix, and one per ``[[family]]`` (every wall with a
horizontal normal, every vertical cylinder, ...: what run-time updates may
use), checks each independently of the solver, and writes
``DIR/certificates.json`` (the geofence and the model's A, C included).  A
hand-written model.json holding only ``continuous`` is accepted.

With ``--robust-from METRICS`` (a ``sysid validate`` metrics.json of this model) the
certificates hold for every model of the validation's model set and reference
disturbances up to its measured ``w``: one common P per constraint, and the
geofence tightened by the worst deviation they can cause (printed per
constraint, with the scenario-approach confidence and the claim in words).

Exit codes: 0 ok; 2 bad input (model, geofence, option) and also an
infeasible synthesis or a failed check, which is caused by the input (an
unstable model, a degenerate geofence): one line on stderr.
"""

from __future__ import annotations

import sys

from sysid.certification.stage import SynthesizeOptions
from sysid.errors import InfeasibleSynthesis


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synthesize",
        help="Lyapunov certificates for a geofence (certificates.json)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("model", metavar="MODEL", help="model.json (or the directory holding it)")
    p.add_argument("--geofence", required=True, metavar="FILE", help="geofence TOML")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (certificates.json)")
    SynthesizeOptions.add_arguments(p)
    p.set_defaults(func=run, options=SynthesizeOptions)


def run(args) -> int:
    from sysid.certification import stage

    options = SynthesizeOptions.from_args(args)
    try:
        certs, families = stage.run(args.model, args.geofence, args.out, options)
    except InfeasibleSynthesis as exc:
        print(f"sysid synthesize: error: {args.model} with {args.geofence}: {exc}", file=sys.stderr)
        return 2
    lines = stage.summary_lines(certs, families, args.out)
    if options.robust_from:
        from pathlib import Path

        from sysid.certification.certificates import read_certificates

        lines[-1:-1] = stage.robust_lines(read_certificates(Path(args.out) / "certificates.json").robust)
    print("\n".join(lines))
    return 0
