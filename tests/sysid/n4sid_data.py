"""Transitional alias of tests/helpers/n4sid_data.py, for the test modules that still import ``n4sid_data`` by name.

Import ``from helpers.n4sid_data import ...`` instead; delete this file when nothing imports ``n4sid_data``.
"""

from helpers.n4sid_data import *  # noqa: F401,F403
