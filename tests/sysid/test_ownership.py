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


# -- single files (a bundle, a model.json, a simulated log) and the pipeline's edits --------------------------
def test_a_single_file_is_sysids_only_while_its_record_lists_it_unchanged(tmp_path):
    from sysid.ownership import foreign_file, record_file

    log = tmp_path / "flight.mcap"
    log.write_bytes(b"MCAP written by sysid")
    assert "no record" in foreign_file(log)  # no record beside it: a user's file, or an older sysid's
    record_file(log)
    assert foreign_file(log) is None and foreign_file(tmp_path / "absent.mcap") is None
    (tmp_path / "notes.txt").write_text("mine")
    assert "no record" in foreign_file(tmp_path / "notes.txt")  # the record lists only what sysid wrote
    log.write_bytes(b"MCAP edited by hand!")  # same size, other bytes
    assert foreign_file(log) == "changed since sysid wrote it"
    record_file(log)  # written again by sysid: its own again
    assert foreign_file(log) is None
    assert "notes.txt, which sysid did not write" in foreign(tmp_path)  # the directory is not sysid's
    (tmp_path / "link.mcap").symlink_to(log)
    assert foreign_file(tmp_path / "link.mcap") == "is a symbolic link"


def test_a_file_inside_an_output_directory_is_covered_by_its_record(tmp_path):
    from sysid.ownership import foreign_file

    root = _written(tmp_path / "out")
    assert foreign_file(root / "plots" / "a.png") is None  # listed as plots/a.png by the record above it
    assert foreign_file(root / "ds" / "samples.parquet") is None  # by the nested record
    (root / "plots" / "a.png").write_bytes(b"\x89PNG two")
    assert foreign_file(root / "plots" / "a.png") == "changed since sysid wrote it"


def test_a_record_of_that_name_that_is_not_sysids_is_left_alone(tmp_path):
    from sysid.ownership import foreign_file, record_file

    (tmp_path / RECORD).write_text("my own notes, named oddly\n")
    (tmp_path / "bundle.json").write_text("{}\n")
    assert record_file(tmp_path / "bundle.json") is None
    assert (tmp_path / RECORD).read_text() == "my own notes, named oddly\n"
    assert foreign_file(tmp_path / "bundle.json") is not None  # unrecorded: never overwritten later


def test_edits_lists_every_changed_replaced_or_deleted_file_and_not_the_users_own(tmp_path):
    from sysid.ownership import edits

    root = _written(tmp_path / "out")
    assert edits(root) == []
    (root / "metrics.json").write_text('{"fit": 99.9}\n')  # same size
    (root / "plots" / "a.png").unlink()
    (root / "ds" / "samples.parquet").unlink()
    (root / "ds" / "samples.parquet").symlink_to(root / "metrics.json")
    (root / "notes.txt").write_text("mine")  # not an edit of sysid's files (foreign names it)
    assert edits(root) == [("ds/samples.parquet", "replaced by a symbolic link"),
                           ("metrics.json", "changed since sysid wrote it"), ("plots/a.png", "deleted")]
    assert edits(tmp_path / "absent") == [] and edits(root / "metrics.json") == []
