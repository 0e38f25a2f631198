"""Transitional alias of tests/helpers/validation_data.py, for the test modules that still import ``_validation_data`` by name.

Import ``from helpers.validation_data import ...`` instead; delete this file when nothing imports ``_validation_data``.
"""

from helpers.validation_data import *  # noqa: F401,F403
