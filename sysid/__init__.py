"""Offline side: flight logs -> identified model -> certificates -> controller bundle."""

__version__ = "0.1.0"
