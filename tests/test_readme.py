"""The README's Python code blocks run as written."""

from __future__ import annotations

import contextlib
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(encoding="utf-8"), flags=re.S)


def test_readme_has_the_flight_code_block():
    assert any("erg.load_bundle" in b and "VelocityKF.from_bundle" in b for b in python_blocks())


@pytest.fixture(scope="module")
def demo_tree(tmp_path_factory):
    """A directory laid out as `make demo` leaves it, as far as the flight block reads it."""
    root = tmp_path_factory.mktemp("readme")
    for shipped in ("data", "pipelines"):  # what the "From Python" block reads, as in a checkout
        (root / shipped).symlink_to(ROOT / shipped)
    certs = root / "certs"
    bundle = root / "build/paper/bundle/paper-2/bundle.json"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synthesize", str(ROOT / "pipelines/models/paper-appendix.json"),
                     "--geofence", str(ROOT / "pipelines/geofences/paper-2.toml"), "--out", str(certs)]) == 0
        assert main(["bundle", "--model", str(ROOT / "pipelines/models/paper-appendix.json"),
                     "--certificates", str(certs), "--out", str(bundle)]) == 0
    return root


@pytest.mark.parametrize("index", range(len(python_blocks())))
def test_readme_python_block_runs_verbatim(index, demo_tree):
    """Each block in a fresh interpreter that imports only what the block imports."""
    code = python_blocks()[index]
    proc = subprocess.run([sys.executable, "-c", code], cwd=demo_tree, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    if "gov.diagnostics.status" in code:
        assert proc.stdout.split()[0] == "ok"
