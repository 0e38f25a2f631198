"""Subcommands of ``sysid``; each module exposes ``register(subparsers)``."""
