"""``sysid export-c BUNDLE --out HEADER``: the bundle's constants as a C99 header.

The bundle is verified with :func:`erg.load_bundle` first (a tampered or
invalid bundle is refused, exit code 2).
"""

from __future__ import annotations


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export-c",
        help="export a verified bundle as a C99 header",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("bundle", metavar="BUNDLE", help="bundle.json")
    p.add_argument("--out", required=True, metavar="HEADER", help="header file to write (.h)")
    p.set_defaults(func=run)


def run(args) -> int:
    from erg.bundle import BundleError, load_bundle

    from ..errors import InputError
    from ..export_c import write_header

    try:
        bundle = load_bundle(args.bundle)
    except BundleError as exc:
        raise InputError(args.bundle, str(exc).removeprefix(f"{args.bundle}: ")) from None
    out = write_header(args.out, bundle)
    print(f"wrote {out}")
    return 0
