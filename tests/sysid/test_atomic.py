"""sysid.atomic: no partial artifact, nothing written through a link, nothing the user made replaced (issue 26)."""

from __future__ import annotations

import json

import pytest

from sysid.atomic import atomic_dir, atomic_file, write_json
from sysid.errors import OutputError
from sysid.ownership import RECORD


def _left(tmp_path):
    return sorted(p.name for p in tmp_path.iterdir() if p.name.endswith((".tmp", ".old")))


def test_a_file_is_never_written_through_a_link(tmp_path):
    victim = tmp_path / "victim.json"
    victim.write_text('{"user": 1}\n')
    (tmp_path / "out.json").symlink_to(victim)
    with pytest.raises(OutputError, match="symbolic link"):
        write_json(tmp_path / "out.json", {"sysid": 2})
    assert victim.read_text() == '{"user": 1}\n' and (tmp_path / "out.json").is_symlink()
    assert _left(tmp_path) == []


def test_a_directory_is_replaced_only_when_it_is_sysids(tmp_path):
    out = tmp_path / "out"
    with atomic_dir(out) as tmp:
        (tmp / "a.json").write_text("1")
        (tmp / "sub").mkdir()
        (tmp / "sub" / "b.bin").write_bytes(b"2")
    assert json.loads((out / RECORD).read_text())["files"].keys() == {"a.json", "sub/b.bin"}
    with atomic_dir(out) as tmp:  # its own earlier output
        (tmp / "a.json").write_text("3")
    assert (out / "a.json").read_text() == "3" and not (out / "sub").exists()
    (out / "sub").mkdir()
    (out / "sub" / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="sub/notes.txt, which sysid did not write"):
        with atomic_dir(out) as tmp:
            raise AssertionError("not reached: refused before the work")
    assert (out / "sub" / "notes.txt").read_text() == "mine" and _left(tmp_path) == []


def test_a_file_or_link_where_a_directory_goes_is_refused(tmp_path):
    mine = tmp_path / "mine"
    mine.write_text("a user's file")
    (tmp_path / "link").symlink_to(tmp_path)
    for path, why in ((mine, "is not a directory"), (tmp_path / "link", "is a symbolic link")):
        with pytest.raises(OutputError, match=why):
            with atomic_dir(path):
                pass
    assert mine.read_text() == "a user's file" and (tmp_path / "link").is_symlink()


def test_a_user_file_added_during_the_work_blocks_the_swap(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(OutputError, match="no record of the files sysid wrote"):
        with atomic_dir(out) as tmp:
            (tmp / "a.json").write_text("1")
            (out / "late.txt").write_text("written by the user meanwhile")
    assert (out / "late.txt").is_file() and _left(tmp_path) == []


def test_an_empty_directory_is_filled(tmp_path):
    (tmp_path / "out").mkdir()
    with atomic_dir(tmp_path / "out") as tmp:
        (tmp / "y.txt").write_text("y")
    assert (tmp_path / "out" / "y.txt").read_text() == "y"
    with atomic_file(tmp_path / "out" / "y.txt") as fh:  # a file replaced in place is not a link: written
        fh.write("z")
    assert (tmp_path / "out" / "y.txt").read_text() == "z"
