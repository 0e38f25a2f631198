"""No stage deletes or overwrites what it did not create (issue 17, item 1).

A table of hostile ``--out`` values per stage: each must give one line on
stderr, exit code 2, and leave every file in the tree exactly as it was.
Then a property test throws random ``--out`` collisions at every stage.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "data"
GEOFENCE = ROOT / "pipelines" / "geofences" / "paper-2.toml"


CHEAP_VALIDATE = ["--format", "none", "--uncertainty", "none", "--no-disturbance-bound"]
"""The guard is under test, not the validation: no plots, no refits for a model set, no disturbance LPs."""


def _run(argv, capsys):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A user's working tree: datasets, a model, a validation, certificates, a bundle, notes.

    The stages' outputs are made once per distinct code (helpers.build_cache) and copied here with
    their records and modification times, as a user's copy of the tree would be."""
    from helpers.build_cache import cached_build

    def stages(lab):
        import contextlib
        import io

        root = lab / "work"
        root.mkdir()
        sink = io.StringIO()
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            assert main(["ingest", str(DATA / "flight-01.mcap"), str(DATA / "flight-04.mcap"),
                         "--out", str(root / "ds"), "-q"]) == 0
            assert main(["identify", str(root / "ds/flight-01"), str(root / "ds/flight-04"),
                         "--out", str(root / "model"), "-q"]) == 0
            assert main(["validate", str(root / "model/model.json"), "--data", str(root / "ds/flight-01"),
                         str(root / "ds/flight-04"), "--out", str(root / "validation"), *CHEAP_VALIDATE]) == 0
            assert main(["synthesize", str(root / "model/model.json"), "--geofence", str(GEOFENCE),
                         "--out", str(root / "certs")]) == 0
            assert main(["bundle", "--model", str(root / "model/model.json"), "--certificates",
                         str(root / "certs/certificates.json"), "--validation", str(root / "validation/metrics.json"),
                         "--out", str(root / "bundle.json")]) == 0

    cached = cached_build("out-guard-work", [(p.name, p) for p in (DATA / "flight-01.mcap", DATA / "flight-04.mcap",
                                                                   GEOFENCE)], stages)
    lab = tmp_path_factory.mktemp("guard") / "lab"  # '..' is a directory of this test's own
    lab.mkdir()
    root = lab / "work"
    shutil.copytree(cached / "work", root)
    (root / "model" / "notes.txt").write_text("my notes on this model\n")
    (root / "notes.txt").write_text("lab notebook\n")
    (root / "unrelated").mkdir()
    (root / "unrelated" / "photo.txt").write_text("not an artifact\n")
    (root / "empty").mkdir()
    return root


def _snapshot(root: Path) -> dict:
    """Every path under ``root`` with the digest of its content (directories as None)."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
    return out


def _stage_argv(stage: str, root: Path, out) -> list:
    m, ds1, ds4 = root / "model/model.json", root / "ds/flight-01", root / "ds/flight-04"
    return {
        "identify": ["identify", ds1, ds4, "--out", out, "-q"],
        "validate": ["validate", m, "--data", ds1, ds4, "--out", out, *CHEAP_VALIDATE],  # the guard, not plots
        "synthesize": ["synthesize", m, "--geofence", GEOFENCE, "--out", out],
        "bundle": ["bundle", "--model", m, "--certificates", root / "certs/certificates.json", "--out", out],
        "scenario": _scenario(root, out),
    }[stage]


# (stage, --out relative to the work tree, why it must be refused)
HOSTILE = [
    ("identify", "ds/flight-01", "its own input"),
    ("identify", "ds", "a directory of datasets"),
    ("identify", "ds/flight-01/model", "inside an input dataset"),
    ("identify", "notes.txt", "a user file"),
    ("identify", "bundle.json", "another stage's file"),
    ("identify", ".", "the working directory holding its inputs"),
    ("identify", "..", "the parent of the working directory"),
    ("validate", "ds", "a directory of datasets"),
    ("validate", "ds/flight-04", "its own input"),
    ("validate", "model", "the model's directory, with the user's notes"),
    ("validate", "notes.txt", "a user file"),
    ("validate", "unrelated", "an existing unrelated directory"),
    ("validate", "certs", "another stage's directory"),
    ("validate", ".", "the working directory"),
    ("validate", "..", "the parent of the working directory"),
    ("synthesize", "model", "the model's directory"),
    ("synthesize", "ds", "a directory of datasets"),
    ("synthesize", "notes.txt", "a user file"),
    ("synthesize", ".", "the working directory"),
    ("synthesize", "..", "the parent"),
    ("bundle", "model/model.json", "its own input (the model)"),
    ("bundle", "certs/certificates.json", "its own input (the certificates)"),
    ("bundle", "notes.txt", "a user file"),
    ("bundle", "unrelated", "an existing directory"),
    ("bundle", ".", "the working directory"),
    ("bundle", "..", "the parent"),
    ("bundle", "validation/metrics.json", "another stage's file"),
    ("scenario", ".", "the working directory holding the bundle"),
    ("scenario", "..", "the parent"),
    ("scenario", "bundle.json", "its own input"),
    ("scenario", "notes.txt", "a user file"),
    ("scenario", "unrelated", "an existing unrelated directory"),
    ("scenario", "validation", "another stage's directory"),
    ("scenario", "model", "the model's directory, with the user's notes"),
]


@pytest.mark.parametrize("stage,out,why", HOSTILE, ids=[f"{s}:{o}:{w}" for s, o, w in HOSTILE])
def test_hostile_out_is_refused_and_nothing_changes(work, stage, out, why, capsys, monkeypatch):
    monkeypatch.chdir(work)
    before = _snapshot(work.parent)
    rc, _, err = _run(_stage_argv(stage, work, out), capsys)
    assert rc == 2, f"{stage} --out {out} ({why}) was not refused"
    lines = err.strip().splitlines()
    assert len(lines) == 1 and out.rstrip("/") in lines[0] and "Traceback" not in err, err
    assert _snapshot(work.parent) == before


def test_unwritable_out_is_one_line(work, capsys, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        if os.access(locked, os.W_OK):  # root ignores permission bits: make the parent a file instead
            target = tmp_path / "a-file" / "model"
            (tmp_path / "a-file").write_text("x")
        else:
            target = locked / "model"
        rc, _, err = _run(_stage_argv("identify", work, target), capsys)
    finally:
        locked.chmod(0o700)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("stage", ["identify", "synthesize", "bundle", "scenario"])  # validate: below
def test_an_earlier_output_of_the_same_stage_is_replaced(work, stage, capsys, tmp_path):
    out = tmp_path / ("bundle.json" if stage == "bundle" else "out")
    assert _run(_stage_argv(stage, work, out), capsys)[0] == 0
    if out.is_dir():
        (out / "keep.txt").write_text("mine") if stage in ("identify", "synthesize") else None
    assert _run(_stage_argv(stage, work, out), capsys)[0] == 0
    if stage in ("identify", "synthesize"):
        assert (out / "keep.txt").read_text() == "mine"  # a file-in-directory stage leaves the rest alone


def test_empty_directory_may_be_filled_and_an_earlier_validation_is_replaced(work, capsys, tmp_path):
    # one test fills an empty directory, then replaces that output
    (tmp_path / "v").mkdir()
    assert _run(_stage_argv("validate", work, tmp_path / "v"), capsys)[0] == 0
    assert (tmp_path / "v" / "report.html").is_file()
    assert _run(_stage_argv("validate", work, tmp_path / "v"), capsys)[0] == 0  # its own earlier output
    assert (tmp_path / "v" / "report.html").is_file()


CANDIDATES = [
    ".", "..", "ds", "ds/flight-01", "ds/flight-01/dataset.json", "ds/flight-01/x", "ds/flight-04",
    "model", "model/model.json", "model/model.json/x", "model/notes.txt", "validation",
    "validation/metrics.json", "validation/report.html", "certs", "certs/certificates.json", "bundle.json",
    "notes.txt", "unrelated", "unrelated/photo.txt", "empty", "new-dir", "new-file.json",
]
"""--out values the property test draws from: every kind of path in the work tree, plus new ones."""


@settings(max_examples=40)
@given(data=st.data())
def test_random_out_collisions_never_change_a_file_the_stage_did_not_write(work_copy, data):
    """Any --out at any stage: either refused with nothing changed, or only the stage's own output changed."""
    root = work_copy
    stage = data.draw(st.sampled_from(["identify", "validate", "synthesize", "bundle", "scenario"]))
    out = data.draw(st.sampled_from(CANDIDATES))
    before = _snapshot(root.parent)
    cwd = os.getcwd()
    os.chdir(root)
    try:
        import contextlib
        import io

        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rc = main([str(a) for a in _stage_argv(stage, root, out)])
    finally:
        os.chdir(cwd)
    after = _snapshot(root.parent)
    assert rc in (0, 2)
    if rc == 2:
        assert after == before
        return
    target = (root / out).resolve()
    allowed = {target} | ({target / "model.json"} if stage == "identify" else set()) | (
        {target / "certificates.json"} if stage == "synthesize" else set())
    for rel, digest in before.items():
        p = (root.parent / rel).resolve()
        if any(p == a or a in p.parents for a in allowed):
            continue
        assert after.get(rel, "gone") == digest, f"{stage} --out {out} changed {rel}"


@pytest.fixture(scope="module")
def work_copy(work, tmp_path_factory):
    """A copy of the work tree that the property test may let stages write into."""
    dst = tmp_path_factory.mktemp("prop") / "lab" / "work"
    dst.parent.mkdir()
    shutil.copytree(work, dst)
    return dst


# -- issue 26: an earlier output holding the user's own file, or edited, is the user's ------------------------
def _refused(argv, capsys, root, *fragments):
    before = _snapshot(root)
    rc, _, err = _run(argv, capsys)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert all(f in lines[0] for f in fragments), lines[0]
    assert _snapshot(root) == before


def _scenario(work, out) -> list:
    """The shortest ``sysid scenario``: one request held 1 s, without its PNGs (the guard is under test, not
    the figures: tests/sysid/closedloop checks them)."""
    return ["scenario", work / "bundle.json", "--scenario", "mine", "--requests=-0.5,0.5,-1.0,1", "--no-plots",
            "--out", out]


@pytest.fixture(scope="module")
def flown(work, tmp_path_factory):
    """One ``sysid scenario`` output (:func:`_scenario`), flown once for the tests that copy it (a copy of
    an earlier output, with its record, is still sysid's; its own earlier output replaced:
    test_an_earlier_output_of_the_same_stage_is_replaced[scenario])."""
    import contextlib
    import io

    run = tmp_path_factory.mktemp("flown") / "run"
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main([str(a) for a in _scenario(work, run)]) == 0
    return run


def test_a_user_file_named_like_an_artifact_blocks_the_replacement(work, flown, capsys, tmp_path):
    # a user's photo.png in an earlier scenario run, a figure.png beside an earlier report: kept, refused
    run = tmp_path / "run"
    shutil.copytree(flown, run)  # an earlier scenario run, sysid's own until the user adds to it
    (run / "photo.png").write_bytes(b"\x89PNG a user's photo")
    _refused(_scenario(work, run), capsys, tmp_path, str(run), "photo.png, which sysid did not write")
    report = tmp_path / "validation"
    shutil.copytree(work / "validation", report)  # a copy of an earlier output is still sysid's ...
    (report / "figure.png").write_bytes(b"\x89PNG a user's figure")  # ... until the user adds to it
    _refused(_stage_argv("validate", work, report), capsys, tmp_path, str(report), "figure.png")


def test_an_artifact_edited_since_is_the_users(work, flown, capsys, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(flown, run)  # an earlier scenario run (a copy is still sysid's)
    metrics = run / "metrics.json"
    metrics.write_text(metrics.read_text().replace("{", '{"reviewed": true, ', 1))
    _refused(_scenario(work, run), capsys, tmp_path, str(run), "metrics.json, changed since sysid wrote it")


def test_an_output_that_is_a_symbolic_link_is_refused(work, capsys, tmp_path):
    mine = tmp_path / "mine.json"
    mine.write_text('{"mine": true}\n')
    (tmp_path / "bundle.json").symlink_to(mine)
    _refused(_stage_argv("bundle", work, tmp_path / "bundle.json"), capsys, tmp_path, "symbolic link")
    (tmp_path / "report").symlink_to(work / "validation")  # a link to an earlier output: not replaced either
    _refused(_stage_argv("validate", work, tmp_path / "report"), capsys, work.parent, "symbolic link")
    (tmp_path / "model").mkdir()
    (tmp_path / "model" / "model.json").symlink_to(work / "model" / "model.json")
    _refused(_stage_argv("identify", work, tmp_path / "model"), capsys, work.parent, "model.json", "symbolic link")
    assert all(p.is_symlink() for p in (tmp_path / "bundle.json", tmp_path / "report", tmp_path / "model/model.json"))


# -- issue 26: a bundle, model.json or certificates.json edited by hand is the user's --------------------------
SINGLE = {"bundle": ("bundle.json", ""), "identify": ("out", "model.json"), "synthesize": ("out", "certificates.json")}


def _edit_same_size(path: Path) -> None:
    text = path.read_text()
    i = text.index("0.")
    path.write_text(text[:i] + ("1" if text[i] != "1" else "2") + text[i + 1:])  # one digit: same size, same JSON


@pytest.mark.parametrize("stage", sorted(SINGLE))
def test_a_file_edited_since_sysid_wrote_it_is_not_overwritten(work, stage, capsys, tmp_path):
    out = tmp_path / SINGLE[stage][0]
    assert _run(_stage_argv(stage, work, out), capsys)[0] == 0
    artifact = out / SINGLE[stage][1] if SINGLE[stage][1] else out
    _edit_same_size(artifact)
    _refused(_stage_argv(stage, work, out), capsys, tmp_path, str(out), "edited since", "move it away")


@pytest.mark.parametrize("stage", sorted(SINGLE))
def test_a_copy_of_an_output_with_no_record_is_not_overwritten(work, stage, capsys, tmp_path):
    # the same bytes sysid wrote elsewhere (or a version of sysid before the record): nothing says they are sysid's
    out = tmp_path / "first" / SINGLE[stage][0]
    out.parent.mkdir()
    assert _run(_stage_argv(stage, work, out), capsys)[0] == 0
    artifact = out / SINGLE[stage][1] if SINGLE[stage][1] else out
    copy = tmp_path / "copy" / SINGLE[stage][0]
    target = copy / SINGLE[stage][1] if SINGLE[stage][1] else copy
    target.parent.mkdir(parents=True)
    shutil.copy2(artifact, target)
    _refused(_stage_argv(stage, work, copy), capsys, tmp_path, str(copy), "no record of being written by sysid")


def test_the_python_front_door_keeps_an_edited_bundle_too(work, tmp_path):
    import sysid
    from sysid.errors import OutputError

    out = tmp_path / "b.json"
    model, certs = work / "model/model.json", work / "certs/certificates.json"
    sysid.bundle(model, certs, out=out)
    sysid.bundle(model, certs, out=out)  # its own earlier output: replaced
    _edit_same_size(out)
    before = out.read_bytes()
    with pytest.raises(OutputError, match="edited since"):
        sysid.bundle(model, certs, out=out)
    assert out.read_bytes() == before
