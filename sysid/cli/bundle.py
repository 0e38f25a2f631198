"""``sysid bundle --model MODEL --certificates CERTS --out bundle.json [options]``.

Writes the controller bundle of ``docs/bundle.md``: model, state map,
equilibrium map, estimator settings, geofence, certificates (re-checked
against the model), ERG parameters and the validation summary, hashed
(``bundle_id``) and written atomically.  The certificates file carries the
geofence; ``--geofence``, if given, must be the same geofence.

Exit codes: 0 ok; 2 bad input, including certificates that fail their check
with the given model (one line on stderr).
"""

from __future__ import annotations

import sys
from pathlib import Path

from sysid.errors import InfeasibleSynthesis


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "bundle",
        help="write the versioned, hashed controller bundle (bundle.json)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--model", required=True, metavar="MODEL", help="model.json (or its directory)")
    p.add_argument("--certificates", required=True, metavar="CERTS", help="certificates.json (or its directory)")
    p.add_argument("--out", required=True, metavar="FILE", help="bundle.json to write")
    p.add_argument("--geofence", metavar="FILE", help="geofence TOML (must match the certified one)")
    p.add_argument("--validation", metavar="FILE", help="metrics.json of sysid validate")
    p.add_argument("--kappa", type=float, default=2.0, help="DSM gain [1/s] (2)")
    p.add_argument("--eta", type=float, default=0.05, help="attraction smoothing radius [m] (0.05)")
    p.add_argument("--zeta", type=float, default=0.5, help="repulsion influence distance [m] (0.5)")
    p.add_argument("--delta", type=float, default=0.4, help="static safety margin [m] (0.4)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="estimator rate [Hz] (default 1/dt of the model)")
    p.set_defaults(func=run)


def run(args) -> int:
    from sysid.deploy.bundle import (ErgParameters, EstimatorSettings, build_bundle, file_sha256,
                          validation_summary, write_bundle)
    from sysid.certification.certificates import read_certificates
    from sysid.errors import InputError, ModelFormatError
    from sysid.certification.geofence import load_geofence
    from sysid.identification.model import load_model

    from sysid.outputs import check_out

    check_out(args.out, stage="bundle", inputs=[args.model, args.certificates, args.geofence, args.validation])
    model_path = Path(args.model)
    if model_path.is_dir():
        model_path = model_path / "model.json"
    certs_path = Path(args.certificates)
    if certs_path.is_dir():
        certs_path = certs_path / "certificates.json"
    for flag, given, path in (("--model", args.model, model_path), ("--certificates", args.certificates, certs_path),
                              ("--geofence", args.geofence, args.geofence), ("--validation", args.validation,
                                                                            args.validation)):
        if given is not None and not Path(path).is_file():
            raise InputError(str(given), f"no such file (given as {flag})")
    model = load_model(model_path)
    erg = ErgParameters(kappa=args.kappa, eta=args.eta, zeta=args.zeta, delta=args.delta).validated()
    estimator = None
    if args.rate is not None:
        if not args.rate > 0:
            raise InputError("--rate", f"must be > 0, got {args.rate}")
        estimator = EstimatorSettings(rate_hz=args.rate)
    inputs = [{"path": str(args.model), "sha256": file_sha256(model_path), "role": "model"},
              {"path": str(args.certificates), "sha256": file_sha256(certs_path), "role": "certificates"}]
    fence = None
    if args.geofence:
        fence = load_geofence(args.geofence)
        inputs.append({"path": str(args.geofence), "sha256": file_sha256(args.geofence), "role": "geofence"})
    validation = None
    if args.validation:
        validation = validation_summary(args.validation)
        if validation["model_sha256"] != file_sha256(model_path):
            raise InputError(str(args.validation), f"grades another model (sha256 {validation['model_sha256'][:12]}), "
                                                   f"not {model_path} ({file_sha256(model_path)[:12]}); "
                                                   f"validate this model first")
        inputs.append({"path": str(args.validation), "sha256": file_sha256(args.validation), "role": "validation"})
    try:
        certs = read_certificates(certs_path)
        doc = build_bundle(model, certs, geofence=fence, validation=validation, erg=erg,
                           estimator=estimator, inputs=inputs, source=str(certs_path))
    except ModelFormatError as exc:
        raise ModelFormatError(model_path, exc.problem) from None
    except InfeasibleSynthesis as exc:
        print(f"sysid bundle: error: {certs_path}: {exc}", file=sys.stderr)
        return 2
    out = write_bundle(args.out, doc)
    print(f"wrote {out} (bundle_id {doc['bundle_id']})")
    feed = input_feed(doc)
    if feed > FEED_WARN:
        print(f"sysid bundle: warning: {model_path}: C B reaches {feed:.2g} 1/s; the governor takes the measured "
              f"velocity as the model's velocity states, so it may hold; identify with --cb-zero", file=sys.stderr)
    return 0


FEED_WARN = 0.5
"""Largest |C B| [1/s] of a bundled model before ``sysid bundle`` warns (the paper's model: 0.06)."""


def input_feed(doc: dict) -> float:
    """max |C B| of the bundle's continuous model: how far the measured velocity is from the
    model's velocity states per metre of reference (0 when the model was identified with C B = 0)."""
    import numpy as np

    c = doc["model"]["continuous"]
    return float(np.max(np.abs(np.asarray(c["C"], float) @ np.asarray(c["B"], float))))
