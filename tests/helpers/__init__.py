"""Shared test helpers (a package, so that the suite runs under ``--import-mode=importlib``).

Importable as ``helpers`` because pyproject's ``[tool.pytest.ini_options] pythonpath`` puts
``tests/`` on ``sys.path``.  Test modules import helpers from here, never from ``conftest``
or from each other.  Every helper generates its data with the project's own code.
"""
