"""``sysid synthesize MODEL --geofence FILE --out DIR [--objective trace|logdet|lyapunov]``.

Computes one Lyapunov certificate per geofence constraint for the model's
continuous state matrix, and one per ``[[family]]`` (every wall with a
horizontal normal, every vertical cylinder, ...: what run-time updates may
use), checks each independently of the solver, and writes
``DIR/certificates.json`` (the geofence and the model's A, C included).  A
hand-written model.json holding only ``continuous`` is accepted.

Exit codes: 0 ok; 2 bad input (model, geofence, option) and also an
infeasible synthesis or a failed check, which is caused by the input (an
unstable model, a degenerate geofence): one line on stderr.
"""

from __future__ import annotations

import sys
from pathlib import Path

from sysid.errors import InfeasibleSynthesis, InputError
from sysid.certification.lyapunov import OBJECTIVES


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "synthesize",
        help="Lyapunov certificates for a geofence (certificates.json)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("model", metavar="MODEL", help="model.json (or the directory holding it)")
    p.add_argument("--geofence", required=True, metavar="FILE", help="geofence TOML")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (certificates.json)")
    p.add_argument("--objective", choices=OBJECTIVES, default="trace", help="SDP objective (trace)")
    p.add_argument("--eps", type=float, default=None, metavar="E",
                   help="lower eigenvalue bound P >= eps I (default: 1e-6; logdet 1e-3)")
    p.set_defaults(func=run)


def run(args) -> int:
    from sysid.certification.certificates import certify, write_certificates
    from sysid.errors import ModelFormatError
    from sysid.certification.geofence import load_geofence
    from sysid.certification.lyapunov import SynthesisOptions
    from sysid.identification.model import load_model

    from sysid.outputs import check_out

    check_out(args.out, stage="synthesize", inputs=[args.model, args.geofence])
    if args.eps is not None and not (args.eps > 0 and args.eps < float("inf")):
        raise InputError("--eps", f"must be a finite number > 0, got {args.eps}")
    model = load_model(args.model)
    if model.continuous is None:
        raise ModelFormatError(args.model, "needs the continuous matrices (certificates are continuous-time)")
    if model.continuous.C.shape[0] != 3:
        raise ModelFormatError(args.model, f"expected 3 position outputs, got {model.continuous.C.shape[0]}")
    fence = load_geofence(args.geofence)
    options = SynthesisOptions(objective=args.objective, eps=args.eps)
    A, C = model.continuous.A, model.continuous.C
    from sysid.certification.families import certify_families

    try:
        certs = certify(A, C, fence, options)
        families = certify_families(A, C, fence, options)
    except InfeasibleSynthesis as exc:
        print(f"sysid synthesize: error: {args.model} with {args.geofence}: {exc}", file=sys.stderr)
        return 2
    out = write_certificates(Path(args.out) / "certificates.json", A, C, fence, options, certs, families)
    for cert in certs:
        ch = cert.checks
        print(f"{cert.name:>12s} {cert.kind:8s} max eig(A'P+PA) {ch['lyapunov_max_eig']: .3e}  "
              f"min eig(P-GG') {ch['cover_min_eig']: .3e}  min eig(P) {ch['P_min_eig']:.3e}")
    for fam in families:
        ch = fam.checks
        print(f"{'family':>12s} {fam.key:8s} max eig(A'P+PA) {ch['lyapunov_max_eig']: .3e}  "
              f"min eig(P-GG') {ch['cover_min_eig']: .3e}  min eig(P) {ch['P_min_eig']:.3e}")
    print(f"wrote {out}")
    return 0
