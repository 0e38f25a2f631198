"""The README's Python code blocks run as written."""

from __future__ import annotations

import contextlib
import io
import json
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
    """A directory laid out as `make demo` leaves it, as far as the flight block reads it: the bundle of
    the paper's second scenario is the appendix model's, certified for pipelines/geofences/paper-2.toml
    (tests/helpers/sysid_bundles.py's ``"paper"``: the same build the erg tests load, made once)."""
    from helpers.sysid_bundles import sysid_bundles

    root = tmp_path_factory.mktemp("readme")
    for shipped in ("data", "pipelines"):  # what the "From Python" block reads, as in a checkout
        (root / shipped).symlink_to(ROOT / shipped)
    bundle = root / "build/paper/bundle/paper-2/bundle.json"
    bundle.parent.mkdir(parents=True)
    bundle.write_text(json.dumps(sysid_bundles()["paper"], allow_nan=False))
    return root


@pytest.mark.parametrize("index", range(len(python_blocks())))
def test_readme_python_block_runs_verbatim(index, demo_tree):
    """Each block in a fresh interpreter that imports only what the block imports."""
    code = python_blocks()[index]
    proc = subprocess.run([sys.executable, "-c", code], cwd=demo_tree, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    if "gov.diagnostics.status" in code:
        assert proc.stdout.split()[0] == "ok"


MAIN_C = """#include <stdio.h>
#include "erg.h"
#include "bundle.h"
static erg_governor gov;
int main(void) {
    double x[6] = {0, 0, -1, 0, 0, 0}, p_des[3] = {0.5, 0, -1}, v[3];
    if (erg_init(&gov, &ERG_BUNDLE) != 0) return 3;
    erg_reset(&gov, NULL);
    erg_step(&gov, x, p_des, 0.01, v);
    printf("%.3f\\n", v[0]);
    return 0;
}
"""


@pytest.mark.parametrize("doc", ["README.md", "docs/flying.md"])
def test_the_c_build_line_of_the_docs_builds_what_export_c_writes(doc, demo_tree, tmp_path):
    """The doc's own export and cc lines, as written (DIR and the main file named as the doc names them)."""
    text = (ROOT / doc).read_text(encoding="utf-8")
    line = re.search(r"(cc -std=c99 [^`\n]*-lm)", text).group(1)
    if doc == "README.md":  # the prose names a placeholder directory and main file
        out, line = "DIR", line.replace("your_main.c", "main.c")
    else:
        out = re.search(r"^ +sysid export-c \S+ --out (\S+)", text, flags=re.M).group(1)
    bundle = demo_tree / "build/paper/bundle/paper-2/bundle.json"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["export-c", str(bundle), "--out", str(tmp_path / out)]) == 0
    (tmp_path / "main.c").write_text(MAIN_C)
    build = subprocess.run(f"{line} -o gov", shell=True, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert build.returncode == 0, build.stderr
    run = subprocess.run([str(tmp_path / "gov")], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and float(run.stdout) >= 0.0
