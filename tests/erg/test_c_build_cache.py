"""The compile cache of the C-runtime tests (helpers.erg_c.compile_c): one compile per distinct
input, never a stale build, never half a build when xdist workers ask for the same one at once."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from helpers import erg_c

TESTS = Path(__file__).resolve().parents[1]


def _program(tmp_path, name, ret, header="#define EXTRA 0\n"):
    d = tmp_path / name
    d.mkdir()
    (d / "extra.h").write_text(header)
    (d / "main.c").write_text(f'#include "extra.h"\nint main(void) {{ return {ret} + EXTRA; }}\n')
    return d / "main.c"


def test_the_same_files_anywhere_are_one_build_and_an_edit_is_another(tmp_path):
    cache = tmp_path / "cache"
    a = erg_c.compile_c([_program(tmp_path, "a", 3)], ["-O2"], workdir=cache)
    assert erg_c.compile_c([_program(tmp_path, "b", 3)], ["-O2"], workdir=cache) == a  # a copy elsewhere
    assert subprocess.run([str(a)]).returncode == 3
    edited = erg_c.compile_c([_program(tmp_path, "c", 3, "#define EXTRA 2\n")], ["-O2"], workdir=cache)
    assert edited != a and subprocess.run([str(edited)]).returncode == 5  # a header beside it changed
    other_flags = erg_c.compile_c([_program(tmp_path, "d", 3)], ["-O1"], workdir=cache)
    assert other_flags != a
    obj = erg_c.compile_c([_program(tmp_path, "e", 4)], ["-O2"], output="object", workdir=cache)
    linked = erg_c.compile_c([obj], workdir=cache)
    assert subprocess.run([str(linked)]).returncode == 4
    assert len([p for p in cache.iterdir() if not p.name.startswith(".")]) == 5  # a, edited, -O1, object, link


def test_workers_asking_at_once_get_one_whole_build(tmp_path):
    src, cache = _program(tmp_path, "a", 7), tmp_path / "cache"
    code = ("import sys; sys.path[:0] = sys.argv[1:3]; from helpers import erg_c; "
            f"print(erg_c.compile_c([{str(src)!r}], ['-O2'], workdir={str(cache)!r}))")
    procs = [subprocess.Popen([sys.executable, "-c", code, str(TESTS.parent), str(TESTS)], stdout=subprocess.PIPE,
                              text=True) for _ in range(4)]
    outs = {p.communicate(timeout=300)[0].strip() for p in procs}
    assert [p.returncode for p in procs] == [0] * 4 and len(outs) == 1
    assert subprocess.run([outs.pop()]).returncode == 7
    entries = [p.name for p in cache.iterdir() if not p.name.endswith(".lock")]
    assert len(entries) == 1 and not entries[0].startswith(".")  # no temporary directory left behind


def test_a_failed_compile_names_the_source_and_caches_nothing(tmp_path):
    cache = tmp_path / "cache"
    bad = tmp_path / "bad.c"
    bad.write_text("int main(void) { return undeclared; }\n")
    with pytest.raises(RuntimeError, match="bad.c.*undeclared"):
        erg_c.compile_c([bad], ["-O2"], workdir=cache)
    assert not [p for p in cache.iterdir() if not p.name.endswith(".lock")]
