"""sysid.ownership: a directory is sysid's only when it holds nothing but its recorded files, unchanged."""

from __future__ import annotations

import json
import shutil

from sysid.ownership import RECORD, foreign, write_record


def _written(root):
    """A directory as :func:`sysid.atomic.atomic_dir` leaves it: two files, a nested output with its own record."""
    root.mkdir()
    (root / "metrics.json").write_text('{"fit": 98.5}\n')
    (root / "plots").mkdir()
    (root / "plots" / "a.png").write_bytes(b"\x89PNG one")
    (root / "ds").mkdir()
    (root / "ds" / "samples.parquet").write_bytes(b"PAR1 data")
    write_record(root / "ds")
    write_record(root)
    return root


def test_an_untouched_output_and_a_copy_of_it_are_sysids(tmp_path):
    root = _written(tmp_path / "out")
    assert foreign(root) is None
    assert set(json.loads((root / RECORD).read_text())["files"]) == {"metrics.json", "plots/a.png", f"ds/{RECORD}"}
    shutil.copytree(root, tmp_path / "copy")
    assert foreign(tmp_path / "copy") is None
    (root / "plots" / "a.png").unlink()  # a file sysid wrote, deleted: nothing of the user's to lose
    assert foreign(root) is None


def test_anything_else_is_the_users(tmp_path):
    cases = {
        "notes.txt": lambda r: (r / "notes.txt").write_text("mine"),
        "plots/photo.png": lambda r: (r / "plots" / "photo.png").write_bytes(b"\x89PNG mine"),
        "ds/notes.txt": lambda r: (r / "ds" / "notes.txt").write_text("mine"),
        "ds/samples.parquet, changed": lambda r: (r / "ds" / "samples.parquet").write_bytes(b"PAR1 edit"),
        "metrics.json, changed": lambda r: (r / "metrics.json").write_text('{"fit": 99}\n'),
        "link, a symbolic link": lambda r: (r / "link").symlink_to(r / "metrics.json"),
        "no record": lambda r: (r / RECORD).unlink(),
        f"ds/{RECORD}, changed": lambda r: (r / "ds" / RECORD).write_text((r / "ds" / RECORD).read_text() + " "),
    }
    for i, (expected, edit) in enumerate(cases.items()):
        root = _written(tmp_path / f"case{i}")
        edit(root)
        why = foreign(root)
        assert why is not None and expected in why, (expected, why)


def test_names_and_sizes_only_when_asked(tmp_path):
    root = _written(tmp_path / "out")
    (root / "metrics.json").write_text('{"fit": 11.1}\n')  # same size, other content
    assert foreign(root, content=False) is None
    assert "metrics.json, changed since sysid wrote it" in foreign(root)


def test_empty_absent_and_not_a_directory(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("x")
    (tmp_path / "link").symlink_to(tmp_path / "empty")
    assert foreign(tmp_path / "empty") is None and foreign(tmp_path / "absent") is None
    assert foreign(tmp_path / "file") == "is not a directory"
    assert foreign(tmp_path / "link") == "is a symbolic link"


def test_a_pipeline_stage_of_an_older_version_is_recognised_by_its_manifest(tmp_path):
    from sysid.digest import file_sha256

    root = tmp_path / "identify"
    (root / "model").mkdir(parents=True)
    (root / "model" / "model.json").write_text('{"format": "sysid-model"}\n')
    outputs = {"model/model.json": file_sha256(root / "model" / "model.json")}
    (root / "manifest.json").write_text(json.dumps({"stage": "identify", "task": "identify", "outputs": outputs}))
    assert foreign(root) is None
    (root / "model" / "notes.txt").write_text("mine")
    assert "model/notes.txt" in foreign(root)


def test_a_large_file_is_recorded_by_its_size_and_modification_time(tmp_path):
    import os

    from sysid.ownership import HASH_MAX

    root = tmp_path / "ds"
    root.mkdir()
    big = root / "samples.parquet"
    big.write_bytes(b"\0" * (HASH_MAX + 1))  # a dataset's samples: hashing them would cost more than writing
    write_record(root)
    assert foreign(root) is None
    stamp = big.stat().st_mtime_ns
    big.write_bytes(b"\0" * (HASH_MAX + 1))  # written again (same bytes): the user's now
    os.utime(big, ns=(stamp, stamp + 1))
    assert "samples.parquet, changed since sysid wrote it" in foreign(root, content=False)
    os.utime(big, ns=(stamp, stamp))
    assert foreign(root) is None
