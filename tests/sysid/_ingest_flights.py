"""Transitional alias of tests/helpers/ingest_flights.py, for the test modules that still import ``_ingest_flights`` by name.

Import ``from helpers.ingest_flights import ...`` instead; delete this file when nothing imports ``_ingest_flights``.
"""

from helpers.ingest_flights import *  # noqa: F401,F403
