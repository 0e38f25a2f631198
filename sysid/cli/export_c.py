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
    from sysid.deploy.export_c import ExportOptions

    p = subparsers.add_parser(
        "export-c",
        help="export a verified bundle as a C99 header plus the C governor runtime",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("bundle", metavar="BUNDLE", help="bundle.json")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="directory to write (bundle.h, erg.h, erg.c, export-c.json)")
    ExportOptions.add_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from sysid.deploy.export_c import HEADER, RUNTIME_FILES, ExportOptions
    from sysid.deploy.export_c import run as export

    _, warnings = export(args.bundle, args.out, ExportOptions.from_args(args))
    print(f"wrote {args.out} ({', '.join([HEADER, *RUNTIME_FILES])})")
    for line in warnings:
        print(f"sysid export-c: warning: {line}", file=sys.stderr)
    return 0
