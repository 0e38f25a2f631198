"""The flight-side package imports numpy and nothing else of the third-party world."""

from __future__ import annotations

import json
import subprocess
import sys


def test_import_erg_pulls_only_numpy_and_the_standard_library():
    code = (
        "import sys, json; before = set(sys.modules); import erg, erg.governor, erg.margins, "
        "erg.navigation, erg.bundle; "
        "print(json.dumps(sorted({m.split('.')[0] for m in set(sys.modules) - before})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    top = set(json.loads(out.stdout))
    third_party = {m for m in top if m not in sys.stdlib_module_names and not m.startswith("_")}
    assert "numpy" in third_party
    assert third_party - {"numpy", "erg"} == set()
    assert hasattr(__import__("erg"), "Governor")
