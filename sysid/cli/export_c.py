"""``sysid export-c BUNDLE --out DIR``: the bundle as a C99 header plus the governor runtime.

Writes DIR/bundle.h (the bundle's constants and ``static const erg_bundle
ERG_BUNDLE``), DIR/erg.h and DIR/erg.c (the C99 governor: ``erg_init``,
``erg_reset``, ``erg_step``) and DIR/export-c.json; then
``cc -std=c99 -O2 DIR/*.c main.c -lm`` builds.  The bundle is verified with
:func:`erg.load_bundle` first (a tampered or invalid bundle is refused, exit
code 2).  An existing DIR is replaced only if an earlier export-c wrote it.
"""

from __future__ import annotations

import sys


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export-c",
        help="export a verified bundle as a C99 header plus the C governor runtime",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("bundle", metavar="BUNDLE", help="bundle.json")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="directory to write (bundle.h, erg.h, erg.c, export-c.json)")
    p.add_argument("--accept-below-thresholds", action="store_true",
                   help="export a bundle whose validation verdict is FAIL (red) and was not accepted when bundled")
    p.set_defaults(func=run)


def run(args) -> int:
    from erg.bundle import BundleError, load_bundle

    from sysid.errors import InputError
    from sysid.deploy.export_c import HEADER, MARKER, RUNTIME_FILES, export_dir, is_marker
    from sysid.outputs import OutputKind, check_out
    from sysid.cli._checks import check_files

    check_files(args.bundle)  # erg.load_bundle would open a FIFO
    kind = OutputKind("export-c", "dir", is_marker, primary=MARKER)
    out = check_out(args.out, stage=kind, inputs=[args.bundle])
    try:
        bundle = load_bundle(args.bundle)
    except BundleError as exc:
        raise InputError(args.bundle, str(exc).removeprefix(f"{args.bundle}: ")) from None
    verdict = ((bundle.raw.get("validation") or {}).get("verdict") or {})
    if verdict.get("status") == "red" and not verdict.get("overridden") and not args.accept_below_thresholds:
        raise InputError(args.bundle, "its validation verdict is FAIL (red); re-identify, or pass "
                                      "--accept-below-thresholds to export it anyway")
    export_dir(out, bundle, source=args.bundle)
    print(f"wrote {args.out} ({', '.join([HEADER, *RUNTIME_FILES])})")
    if verdict.get("status") == "red":
        print(f"sysid export-c: warning: {args.bundle}: its validation verdict is FAIL (red), exported anyway",
              file=sys.stderr)
    return 0
