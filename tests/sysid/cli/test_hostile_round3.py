"""Hostile inputs, round three (issue 26): one line naming the file, exit 2, no traceback, no hang.

A diverging model, symbolic link loops and dangling links, named pipes and
devices where a file is read or written, a read-only build directory, a
file-size limit during a pipeline stage, and a pipeline file too large to plan.
A case that would hang runs in a forked child with a deadline, so a regression
fails the test instead of stopping the suite.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import multiprocessing
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sysid.cli import main

ROOT = Path(__file__).resolve().parents[3]
DATA = ROOT / "data"
PAPER_MODEL = ROOT / "pipelines/models/paper-appendix.json"
GEOFENCE = ROOT / "pipelines/geofences/paper-2.toml"


def _quiet(argv) -> int:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return main([str(a) for a in argv])


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """flight-04 (the smallest sample log) ingested."""
    out = tmp_path_factory.mktemp("round3") / "ds"
    assert _quiet(["ingest", DATA / "flight-04.mcap", "--out", out, "-q"]) == 0
    return out


def _refused(rc: int, err: str, *words) -> None:
    """Exit 2 and one line on stderr, holding every word, no traceback, no warning."""
    lines = err.strip().splitlines()
    assert rc == 2, (rc, err)
    assert len(lines) == 1 and "Traceback" not in err and "Warning" not in err, err
    assert all(w in lines[0] for w in words), (words, lines[0])


def _child(argv, conn, file_size_limit) -> None:
    if file_size_limit is not None:  # a write past it fails with EFBIG instead of killing the child
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, file_size_limit))
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        rc = main([str(a) for a in argv])
    conn.send((rc, err.getvalue()))


def _within(argv, seconds: float = 20.0, file_size_limit: int | None = None) -> tuple[int, str]:
    """``main(argv)`` in a forked child (with ``RLIMIT_FSIZE`` at ``file_size_limit`` bytes, if given):
    ``(exit code, stderr)``; a child still running after ``seconds`` is killed and the test fails (it hung)."""
    ctx = multiprocessing.get_context("fork")
    here, there = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_child, args=(argv, there, file_size_limit))
    child.start()
    ready = here.poll(seconds)
    if not ready:
        child.kill()
    child.join()
    assert ready, f"sysid {' '.join(map(str, argv))} still running after {seconds} s (it hangs)"
    return here.recv()


# -- a model whose simulation diverges -------------------------------------------------------


def _discrete_only(tmp_path: Path, dt: float, pole: float) -> Path:
    """The paper's appendix model sampled at ``dt``, written with only ``discrete`` and ``dt``,
    its z axis replaced by the poles ``pole`` (position) and 0.9 (velocity)."""
    from sysid.identification.realization import c2d_zoh

    doc = json.loads(PAPER_MODEL.read_text())
    c = doc.pop("continuous")
    A, B = c2d_zoh(np.array(c["A"]), np.array(c["B"]), dt)
    A[[2, 5], :] = 0.0
    A[:, [2, 5]] = 0.0
    A[2, 2], A[5, 5] = pole, 0.9
    doc.update(dt=dt, discrete={"A": A.tolist(), "B": B.tolist(), "C": c["C"], "D": c["D"]})
    path = tmp_path / "model.json"
    path.write_text(json.dumps(doc))
    return path


def test_a_discrete_only_model_with_a_pole_at_1_05_is_refused_in_one_line(dataset, tmp_path, capsys):
    dt = json.loads((dataset / "dataset.json").read_text())["dt"]
    model = _discrete_only(tmp_path, dt, 1.05)
    rc = main(["validate", str(model), "--data", str(dataset), "--out", str(tmp_path / "val")])
    _refused(rc, capsys.readouterr().err, str(model), "|z| = 1.05", "diverges")
    assert not (tmp_path / "val").exists()


def test_a_slightly_unstable_model_whose_simulation_stays_bounded_is_validated(dataset, tmp_path):
    from sysid.data.dataset import Dataset
    from sysid.identification.model import load_model
    from sysid.validation.validate import check_bounded

    dt = json.loads((dataset / "dataset.json").read_text())["dt"]
    segments = Dataset.load(dataset).io_segments()
    check_bounded(load_model(_discrete_only(tmp_path, dt, 1.0002)), segments)  # grows by ~10x: graded, not refused


# -- symbolic link loops and dangling links ----------------------------------------------------


def _loop(path: Path) -> Path:
    path.symlink_to(path.name)
    return path


LOOP_CASES = [
    ("a log", lambda t: ["ingest", _loop(t / "loop.mcap"), "--out", t / "ds"], "loop.mcap"),
    ("an --out", lambda t: ["synthesize", PAPER_MODEL, "--geofence", GEOFENCE, "--out", _loop(t / "out")], "out"),
    ("a geofence file", lambda t: ["synthesize", PAPER_MODEL, "--geofence", _loop(t / "fence.toml"),
                                   "--out", t / "certs"], "fence.toml"),
    ("a pipeline's geofence file", lambda t: ["run", _pipeline(t, 'file = "fence.toml"', _loop(t / "fence.toml")),
                                              "--dry-run", "--build-dir", t / "build"], "fence.toml"),
]


def _pipeline(root: Path, geofence_line: str, *_made) -> Path:
    text = (ROOT / "pipelines/paper.toml").read_text().replace("../data/", f"{DATA}/")
    text = text.replace('file = "geofences/paper-1.toml"', geofence_line)
    path = root / "p.toml"
    path.write_text(text.replace("geofences/paper-2.toml", str(GEOFENCE)))
    return path


@pytest.mark.parametrize("name,argv,named", LOOP_CASES, ids=[c[0] for c in LOOP_CASES])
def test_a_symbolic_link_loop_is_one_line_exit_2(tmp_path, capsys, name, argv, named):
    rc = main([str(a) for a in argv(tmp_path)])
    _refused(rc, capsys.readouterr().err, named, "symbolic link loop")


DANGLING_CASES = [
    ("synthesize", lambda t, out: ["synthesize", PAPER_MODEL, "--geofence", GEOFENCE, "--out", out]),
    ("bundle", lambda t, out: ["bundle", "--model", PAPER_MODEL, "--certificates", t / "certs", "--out", out]),
    ("validate", lambda t, out: ["validate", PAPER_MODEL, "--data", t / "ds", "--out", out]),
    ("ingest", lambda t, out: ["ingest", DATA / "flight-04.mcap", "--out", out]),
]


@pytest.mark.parametrize("stage,argv", DANGLING_CASES, ids=[c[0] for c in DANGLING_CASES])
def test_a_dangling_symbolic_link_as_out_is_named_as_such(tmp_path, capsys, stage, argv):
    out = tmp_path / "out"
    out.symlink_to(tmp_path / "gone" / "away")
    rc = main([str(a) for a in argv(tmp_path, out)])
    _refused(rc, capsys.readouterr().err, str(out), "--out is a dangling symbolic link")
    assert not (tmp_path / "gone").exists()


# -- named pipes and devices ---------------------------------------------------------------------


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


def _fifo_samples(t: Path, dataset: Path) -> Path:
    shutil.copytree(dataset, t / "ds")
    (t / "ds/samples.parquet").unlink()
    _fifo(t / "ds/samples.parquet")
    return t / "ds"


SPECIAL_CASES = [
    ("bundle --out a FIFO", lambda t, d: ["bundle", "--model", PAPER_MODEL, "--certificates", t / "certs",
                                          "--out", _fifo(t / "bundle.json")], "bundle.json", "named pipe"),
    ("pipeline file a FIFO", lambda t, d: ["run", _fifo(t / "p.toml"), "--dry-run"], "p.toml", "named pipe"),
    ("status of a FIFO", lambda t, d: ["status", _fifo(t / "p.toml")], "p.toml", "named pipe"),
    ("model a FIFO", lambda t, d: ["synthesize", _fifo(t / "model.json"), "--geofence", GEOFENCE,
                                   "--out", t / "certs"], "model.json", "named pipe"),
    ("geofence a FIFO", lambda t, d: ["synthesize", PAPER_MODEL, "--geofence", _fifo(t / "fence.toml"),
                                      "--out", t / "certs"], "fence.toml", "named pipe"),
    ("log a FIFO", lambda t, d: ["ingest", _fifo(t / "f.mcap"), "--out", t / "ds2"], "f.mcap", "named pipe"),
    ("bundle a FIFO", lambda t, d: ["export-c", _fifo(t / "b.json"), "--out", t / "c"], "b.json", "named pipe"),
    ("samples a FIFO", lambda t, d: ["identify", _fifo_samples(t, d), "--out", t / "m"], "samples.parquet",
     "named pipe"),
    ("model /dev/zero", lambda t, d: ["validate", "/dev/zero", "--data", d, "--out", t / "v"], "/dev/zero",
     "a device"),
]


@pytest.mark.parametrize("name,argv,named,what", SPECIAL_CASES, ids=[c[0] for c in SPECIAL_CASES])
def test_a_fifo_or_device_is_refused_before_it_is_opened(dataset, tmp_path, name, argv, named, what):
    args = argv(tmp_path, dataset)
    rc, err = _within(args)
    _refused(rc, err, named, what)
    assert [p.name for p in tmp_path.iterdir() if p.name in ("certs", "ds2", "c", "m", "v")] == []


# -- pipeline files too large to plan ------------------------------------------------------------


def test_a_10_mb_pipeline_file_is_refused_before_it_is_parsed(tmp_path):
    shutil.copy(GEOFENCE, tmp_path / "fence.toml")
    head = _pipeline(tmp_path, 'file = "fence.toml"').read_text().split("[[geofence]]")[0]
    entry = ('[[geofence]]\nname = "g{i}"\nfile = "fence.toml"\nobjective = "trace"\nscenario = "paper-2"\n'
             'eps = 1e-9  # a geofence chain of the lab, certified with the paper\'s objective, padded\n\n')
    path = tmp_path / "big.toml"
    path.write_text(head + "".join(entry.format(i=i) for i in range(60_000)))
    assert path.stat().st_size > 10**7
    rc, err = _within(["run", path, "--dry-run", "--build-dir", tmp_path / "build"])
    _refused(rc, err, str(path), "too large for a pipeline file", "1 MiB")


def test_more_geofence_entries_than_the_bound_are_refused(tmp_path, capsys):
    shutil.copy(GEOFENCE, tmp_path / "fence.toml")
    head = _pipeline(tmp_path, 'file = "fence.toml"').read_text().split("[[geofence]]")[0]
    entry = '[[geofence]]\nname = "g{i}"\nfile = "fence.toml"\n\n'
    path = tmp_path / "many.toml"
    path.write_text(head + "".join(entry.format(i=i) for i in range(300)))  # sysid.pipeline.spec.MAX_GEOFENCES: 256
    rc = main(["run", str(path), "--dry-run", "--build-dir", str(tmp_path / "build")])
    _refused(rc, capsys.readouterr().err, str(path), "300 [[geofence]] entries", "at most 256")


# -- the build directory: read-only, and a file-size limit ---------------------------------------


def _as_user(argv, cwd: Path, **kwargs) -> subprocess.CompletedProcess:
    """``sysid argv`` in a child subject to file permissions (root drops its override)."""
    cmd = [sys.executable, "-m", "sysid", *map(str, argv)]
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None and not os.environ.get("CI"):  # required under CI (util-linux ships it)
            pytest.skip("running as root without setpriv (util-linux): permissions cannot be enforced")
        assert setpriv is not None, "setpriv (util-linux) is required under CI to drop root's file override"
        drop = "-dac_override,-dac_read_search"
        cmd = [setpriv, f"--bounding-set={drop}", f"--inh-caps={drop}", *cmd]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120, **kwargs)


def _listing(root: Path) -> dict:
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns) for p in sorted(root.rglob("*"))}


def test_a_read_only_build_directory_is_refused_naming_it(tmp_path):
    project = tmp_path / "project"
    mine = project / "build" / "paper"
    mine.mkdir(parents=True)
    (mine / ".lock").write_text("")  # sysid's build state, left writable: only the directory is read-only
    pipeline = _pipeline(project, 'file = "fence.toml"')
    shutil.copy(GEOFENCE, project / "fence.toml")
    mine.chmod(0o555)
    try:
        before = _listing(project / "build")
        done = _as_user(["run", pipeline, "--build-dir", "build"], project)
        _refused(done.returncode, done.stderr, str(mine), "cannot write")
        assert _listing(project / "build") == before
        shown = _as_user(["status", pipeline, "--build-dir", "build"], project)  # reading needs no write
        assert shown.returncode == 0 and "never run" in shown.stdout and shown.stderr == "", shown.stderr
    finally:
        mine.chmod(0o755)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A copy of pipelines/paper.toml on two sample flights, run up to validate, without figures (``formats =
    []``: they were most of the stage's time; its validation.mcap is over the file-size limit below), nor
    the model set's refits and the disturbance bound's linear programs (``uncertainty = "none"``,
    ``disturbance_bound = false``: what is tested is the stage's writing, not these figures, which
    tests/sysid/validation/ checks)."""
    project = tmp_path_factory.mktemp("built")
    text = (ROOT / "pipelines/paper.toml").read_text().split("[[geofence]]")[0]
    text = re.sub(r"(?m)^build_dir = .*\n", "", text)  # the copy builds next to itself (build/)
    start, stop = text.index("logs = ["), text.index("]\n", text.index("logs = [")) + 2
    logs = f'logs = [{{ path = "{DATA}/flight-04.mcap" }}, {{ path = "{DATA}/flight-01.mcap", role = "validate" }}]\n'
    rest = text[stop:].replace('holdout = "last"', 'holdout = "none"')
    rest = rest.replace("[validate]\n", "[validate]\nformats = []\nuncertainty = \"none\"\ndisturbance_bound = false\n")
    (project / "p.toml").write_text(text[:start] + logs + rest)
    old = Path.cwd()
    os.chdir(project)
    try:
        assert _quiet(["run", "p.toml", "validate", "-q"]) == 0
    finally:
        os.chdir(old)
    return project


def _digests(root: Path) -> dict:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_a_file_size_limit_during_a_stage_is_one_line_and_keeps_the_previous_artifact(built):
    """``sysid run`` in a forked child under a file-size limit (the process boundary of ``sysid run``
    itself is tested by the read-only build directory's test)."""
    validate = built / "build/paper/validate"
    before = _digests(validate)
    assert max((validate / p).stat().st_size for p in before) > 512 << 10  # validation.mcap: over the limit below
    rc, err = _within(["run", built / "p.toml", "--force", "validate", "-q"], seconds=300, file_size_limit=512 << 10)
    _refused(rc, err, "stage validate", "File too large", "previous artifact kept")
    assert _digests(validate) == before
    assert not [p for p in validate.parent.iterdir() if p.name.endswith((".tmp", ".old"))]


def test_a_warning_that_reaches_the_command_line_is_one_line(tmp_path):
    leak = ("import sys, numpy as np, sysid.cli.status as status\n"
            "from sysid.cli import main\n"
            "def overflowing(args):\n"
            "    np.float64(1e308) * np.float64(10.0)  # what no stage may leak; if one does, one line\n"
            "    return 0\n"
            "status.run = overflowing\n"
            "sys.exit(main(['status', 'p.toml']))\n")
    done = subprocess.run([sys.executable, "-c", leak], cwd=tmp_path, capture_output=True, text=True, timeout=60)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 0 and len(lines) == 1, done.stderr
    assert lines[0].startswith("sysid status: warning: RuntimeWarning: overflow"), lines
