"""`sysid run`: stale stages only (content hashes), atomic stage artifacts.

The pipeline here is the paper's chain without the closed-loop scenarios, on
three short simulated flights written by the project's own log writers.
"""

from __future__ import annotations

import json
import shutil
import textwrap

import pytest

from sysid.cli import main
from sysid.data import writers
from sysid.pipeline import engine
from sysid.ownership import RECORD
from sysid.pipeline.spec import load_pipeline
from sysid.sim.scenarios import simulate_scenario

GEOFENCE = """
[[wall]]
name = "net"
c = [1.0, 1.0, 0.0]
d = {d}
"""


LOGS = (("mcap", "a.mcap"), ("bag1", "b.bag"), ("csv", "c.csv"))


def _simulate_logs(root):
    for i, (fmt, name) in enumerate(LOGS):
        writers.write(fmt, simulate_scenario("random-steps", seed=10 + i, n_steps=8), root / name)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Three simulated flights written by three writers; simulated once per distinct code
    (helpers.build_cache) and copied here, since one test rewrites a log and puts it back."""
    from helpers.build_cache import cached_build

    cached = cached_build("pipeline-run-logs", [("logs", repr(LOGS).encode())], _simulate_logs)
    root = tmp_path_factory.mktemp("logs")
    out = []
    for _, name in LOGS:
        shutil.copyfile(cached / name, root / name)
        out.append(root / name)
    return out


def write_project(root, logs):
    if root.exists():
        shutil.rmtree(root)
    root.mkdir(parents=True)
    (root / "fence.toml").write_text(GEOFENCE.format(d=1.0))
    entries = ",\n".join(f'{{ path = "{p}" }}' for p in logs)
    (root / "p.toml").write_text(textwrap.dedent(f"""\
        name = "t"
        [inputs]
        logs = [
        {entries}
        ]
        [identify]
        order = 6
        structure = "decoupled"
        [validate]
        formats = []  # no figures: these tests are of the runner (figures: tests/sysid/validation/test_plots.py)
        uncertainty = "none"  # nor the model set's refits and the disturbance LPs (tests/sysid/validation)
        disturbance_bound = false
        [[geofence]]
        name = "wall"
        file = "fence.toml"
        """))
    return root


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """The one project path of this module: tests run one after another, each on a fresh tree there."""
    return tmp_path_factory.mktemp("pipeline") / "project"


@pytest.fixture
def project(workdir, logs):
    """A project that has never run."""
    return write_project(workdir, logs)


@pytest.fixture(scope="module")
def built_copy(workdir, logs, tmp_path_factory):
    """A project run once to completion, set aside (contents and mtimes) to be restored at ``workdir``.

    The build records absolute paths (the geofence file, the stage directories), so the copy is
    fresh only at the path it was built at: :func:`built` puts it back there.
    """
    write_project(workdir, logs)
    assert set(states(workdir).values()) == {"stale"}  # never run: every stage is stale
    assert run(workdir) == 0
    assert set(manifests(workdir)) == {
        "ingest:a", "ingest:b", "ingest:c", "identify", "validate", "synthesize:wall", "bundle:wall"}
    saved = tmp_path_factory.mktemp("built") / "project"
    shutil.copytree(workdir, saved)
    shutil.rmtree(workdir)
    return saved


@pytest.fixture
def built(workdir, built_copy):
    """A project whose every stage has run (one shared run, restored for each test)."""
    if workdir.exists():
        shutil.rmtree(workdir)
    shutil.copytree(built_copy, workdir)
    assert set(states(workdir).values()) == {"fresh"}, states(workdir)
    return workdir


def run(project, *extra) -> int:
    return main(["run", str(project / "p.toml"), "--build-dir", str(project / "build"), "-q", *extra])


def states(project) -> dict[str, str]:
    spec = load_pipeline(project / "p.toml")
    return {s.name: s.state for s in engine.status(spec, project / "build")}


def manifests(project) -> dict[str, str]:
    spec = load_pipeline(project / "p.toml")
    return {k: json.dumps(v, sort_keys=True) for k, v in engine.manifests(spec, project / "build").items()}


def test_second_run_does_nothing_and_changes_rerun_only_downstream(built, logs):
    """From the module's first run (:func:`built_copy`: every stage stale before it, all seven run by
    it, all fresh after it, :func:`built`), what each change re-runs."""
    project = built
    first = manifests(project)
    assert set(first) == {"ingest:a", "ingest:b", "ingest:c", "identify", "validate", "synthesize:wall", "bundle:wall"}
    assert set(states(project).values()) == {"fresh"}

    assert run(project) == 0  # touching nothing re-runs nothing
    assert manifests(project) == first

    # the geofence: synthesize and bundle only
    (project / "fence.toml").write_text(GEOFENCE.format(d=1.5))
    st = states(project)
    assert st["synthesize:wall"] == "stale" and st["bundle:wall"] in ("stale", "after")
    assert {k for k, v in st.items() if v != "fresh"} == {"synthesize:wall", "bundle:wall"}
    assert run(project) == 0
    second = manifests(project)
    changed = {k for k in first if first[k] != second[k]}
    assert changed == {"synthesize:wall", "bundle:wall"}

    # a parameter of identify: identify and everything after it
    text = (project / "p.toml").read_text().replace("order = 6", "order = 9")
    (project / "p.toml").write_text(text)
    st = states(project)
    assert {k for k, v in st.items() if v != "fresh"} == {"identify", "validate", "synthesize:wall", "bundle:wall"}
    assert run(project) == 0
    third = manifests(project)
    assert {k for k in second if second[k] != third[k]} == {"identify", "validate", "synthesize:wall", "bundle:wall"}

    # one log's content: that log's ingest and everything downstream of ingest (its last 0.4 s cut off:
    # other bytes, a shorter grid, without a simulation of another flight)
    original = logs[2].read_bytes()
    rows = original.decode().splitlines(keepends=True)
    logs[2].write_text("".join(rows[:-50]))
    try:
        st = states(project)
        assert st["ingest:c"] == "stale" and st["ingest:a"] == st["ingest:b"] == "fresh"
        assert run(project) == 0
        fourth = manifests(project)
        assert {k for k in third if third[k] != fourth[k]} == {
            "ingest:c", "identify", "validate", "synthesize:wall", "bundle:wall"}
    finally:  # the other tests share the logs
        logs[2].write_bytes(original)


def test_dry_run_lists_reasons_and_runs_nothing(project, capsys):
    assert main(["run", str(project / "p.toml"), "--build-dir", str(project / "build"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "ingest:a" in out and "never run" in out
    assert not (project / "build" / "t" / "ingest").exists()


def _killed_in_identify(pipeline, build) -> None:
    """In a forked child: the pipeline run, its process ended like SIGKILL (no cleanup, no ``finally``)
    right after identify wrote its output, before the stage's directory is swapped in."""
    import os

    import sysid.identification.stage as identify_stage

    real = identify_stage.run

    def killed_after_writing(*args, **kwargs):
        real(*args, **kwargs)
        os._exit(137)

    identify_stage.run = killed_after_writing
    os._exit(engine.run(load_pipeline(pipeline), build_root=build, verbosity=0))


def test_killed_stage_leaves_no_partial_artifact_and_is_redone(project):
    """The run is a forked child of this process (no interpreter to start: it has sysid imported), killed
    inside identify."""
    import multiprocessing

    build = project / "build"
    child = multiprocessing.get_context("fork").Process(target=_killed_in_identify,
                                                        args=(str(project / "p.toml"), str(build)))
    child.start()
    child.join(timeout=300)
    assert child.exitcode == 137
    ident = build / "t" / "identify"
    assert not (ident / "model" / "model.json").exists()  # nothing half-done in the artifact's place
    st = states(project)
    assert st["ingest:a"] == "fresh" and st["identify"] == "stale"
    assert run(project) == 0
    assert (ident / "model" / "model.json").is_file()
    leftovers = [p for p in (build / "t").rglob(".*") if p.name.endswith((".tmp", ".old"))]
    assert leftovers == []
    assert set(states(project).values()) == {"fresh"}


def test_failed_stage_keeps_previous_artifact(built, capsys):
    project = built
    model = project / "build" / "t" / "identify" / "model" / "model.json"
    before = model.read_bytes()
    text = (project / "p.toml").read_text().replace("order = 6", "order = 0")
    (project / "p.toml").write_text(text)
    assert run(project, "identify") == 2
    err = capsys.readouterr().err
    assert "identify" in err
    assert model.read_bytes() == before


def test_bad_pipeline_file_is_one_line(tmp_path, capsys):
    (tmp_path / "p.toml").write_text('name = "x"\n[inputs]\nlogs = [{ path = "nope.mcap" }]\n[identify]\nordr = 3\n')
    assert main(["run", str(tmp_path / "p.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "p.toml") in err[0]


def test_second_run_on_a_locked_build_directory_is_refused(project, capsys):
    from sysid.pipeline.engine import build_lock

    spec = load_pipeline(project / "p.toml")
    with build_lock(project / "build" / spec.name):
        rc = main(["run", str(project / "p.toml"), "--build-dir", str(project / "build"), "-q"])
    err = capsys.readouterr().err
    assert rc == 2 and "another `sysid run`" in err and f"pid {__import__('os').getpid()}" in err
    assert len(err.strip().splitlines()) == 1


def test_corrupt_dependency_database_is_moved_aside_and_everything_reruns(built, capsys):
    project = built
    db = project / "build" / "t" / ".doit.json"
    db.write_text('{"ingest:a": {')
    assert set(states(project).values()) == {"stale"}  # status survives the corrupt file
    assert run(project) == 0
    err = capsys.readouterr().err
    assert "corrupt dependency database" in err and (db.parent / ".doit.json.corrupt").is_file()
    assert set(states(project).values()) == {"fresh"}


def test_input_changed_while_a_stage_reads_it_fails_the_stage(project, logs, monkeypatch, capsys):
    """The stage read bytes that are no longer on disk: nothing is recorded, the next run redoes it."""
    import sysid.pipeline.engine as eng

    target = logs[0]
    original = target.read_bytes()
    import sysid.data.stage as ingest_stage

    real_run = ingest_stage.run

    def ingest_that_sees_the_log_change(logs, out, **kwargs):
        written = real_run(logs, out, **kwargs)
        if str(target) in map(str, logs):
            target.write_bytes(original + b"\0")  # appended while "reading"
        return written

    monkeypatch.setattr(ingest_stage, "run", ingest_that_sees_the_log_change)
    try:
        assert run(project, "ingest") == 2
        assert "changed while the stage read it" in capsys.readouterr().err
        st = states(project)
        assert st["ingest:a"] == "failed"  # redone by the next run
    finally:
        target.write_bytes(original)
    assert eng  # the module under test


def test_ctrl_c_exits_130_and_says_what_reruns(project, monkeypatch, capsys):
    import sysid.identification.stage as identify_stage

    def interrupted_identify(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(identify_stage, "run", interrupted_identify)
    rc = main(["run", str(project / "p.toml"), "--build-dir", str(project / "build"), "-q"])
    err = capsys.readouterr().err
    assert rc == 130 and "interrupted" in err and "identify" in err.split("re-run next time:")[1]
    assert states(project)["ingest:a"] == "fresh"


def test_status_names_changed_parameters_and_failed_stages(built, capsys, monkeypatch):
    project = built
    text = (project / "p.toml").read_text()
    (project / "p.toml").write_text(text.replace("order = 6", "order = 9"))
    spec = load_pipeline(project / "p.toml")
    identify = next(s for s in engine.status(spec, project / "build") if s.name == "identify")
    assert identify.state == "stale" and any("order 6 -> 9" in r for r in identify.reasons), identify
    import sysid.identification.stage as identify_stage
    from sysid.errors import IdentificationError

    def refused(*args, **kwargs):  # the data cannot support it: found only when the stage runs
        raise IdentificationError("datasets", "cannot support order 9")

    monkeypatch.setattr(identify_stage, "run", refused)
    assert run(project) == 2
    monkeypatch.undo()
    spec = load_pipeline(project / "p.toml")
    identify = next(s for s in engine.status(spec, project / "build") if s.name == "identify")
    assert identify.state == "failed" and "previous artifact kept" in identify.reasons[0]
    capsys.readouterr()
    assert main(["status", str(project / "p.toml"), "--build-dir", str(project / "build")]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"build directory: {(project / 'build' / 't').absolute()}"
    (project / "p.toml").write_text(text)
    assert run(project) == 0
    assert states(project)["identify"] == "fresh"


def test_dask_executor_gives_the_local_results_and_a_second_run_does_nothing(project, built_copy, capsys,
                                                                             dask_scheduler):
    """A real LocalCluster of 2 worker processes (the session's, tests/conftest.py) executes the
    stages; doit judges staleness."""
    local = built_copy  # the same project, run by the local executor
    assert main(["run", str(project / "p.toml"), "--build-dir", str(project / "build"), "-q",
                 "--executor", "dask", "--scheduler", dask_scheduler]) == 0
    assert set(states(project).values()) == {"fresh"}
    import numpy as np

    # the same numbers up to BLAS rounding (Dask's workers run single-threaded BLAS)
    a = json.loads((local / "build/t/identify/model/model.json").read_text())
    b = json.loads((project / "build/t/identify/model/model.json").read_text())
    for k in "ABCD":
        assert np.allclose(a["discrete"][k], b["discrete"][k], rtol=1e-9, atol=1e-12)
    a = json.loads((local / "build/t/bundle/wall/bundle.json").read_text())
    b = json.loads((project / "build/t/bundle/wall/bundle.json").read_text())
    assert np.allclose(a["certificates"][0]["P"], b["certificates"][0]["P"], rtol=1e-6, atol=1e-9)
    capsys.readouterr()
    assert main(["run", str(project / "p.toml"), "--build-dir", str(project / "build"),
                 "--executor", "dask", "--workers", "2"]) == 0  # its own LocalCluster, were there work
    out = capsys.readouterr().out
    assert "0 of 7 stage(s) to run" in out and "dask: executing" not in out  # no cluster for no work


def test_executor_options_are_checked(project, capsys):
    rc = main(["run", str(project / "p.toml"), "--build-dir", str(project / "build"), "--workers", "2"])
    assert rc == 2 and "executor 'dask'" in capsys.readouterr().err


def test_dask_worker_killed_mid_stage_is_recovered(built, dask_scheduler):
    """Kill the worker process running a stage: the scheduler runs the stage again (on the other worker,
    or on the one its nanny restarts; the workers of the session's LocalCluster, children of this process
    as a run's own would be).  The stage is identify, forced on the built project (the other six stages
    need not run again); only its worker is killed (each restart imports dask, numpy, scipy and sysid)."""
    import contextlib
    import os
    import threading
    import time

    import psutil
    from distributed import Client

    project = built
    result = {}

    def go():
        result["rc"] = main(["run", str(project / "p.toml"), "identify", "--force", "--build-dir",
                             str(project / "build"), "-q", "--executor", "dask", "--scheduler", dask_scheduler])

    thread = threading.Thread(target=go)
    thread.start()
    killed = 0
    deadline = time.monotonic() + 120
    with Client(dask_scheduler) as client:
        pids = client.run(os.getpid)  # worker address -> its process
        while thread.is_alive() and time.monotonic() < deadline and not killed:
            running = [w for w, keys in client.processing().items()
                       if any(str(k).startswith("sysid-identify-") for k in keys)]
            if running and list((project / "build").rglob(".*.tmp")):  # the stage is writing its output
                for w in running:  # the worker running the stage (its nanny restarts it)
                    with contextlib.suppress(psutil.Error, KeyError):
                        psutil.Process(pids[w]).kill()
                        killed += 1
            time.sleep(0.02)
    thread.join(timeout=600)
    assert killed >= 1, "no stage was caught running"
    assert result["rc"] == 0
    assert set(states(project).values()) == {"fresh"}
    assert not list((project / "build").rglob(".*.tmp")) or result["rc"] == 0


# -- issue 26: a build never writes through a link nor replaces what sysid did not write ------------------------
def _tree(root):
    """Every path under ``root``: a file's bytes, a link's target, a directory as None."""
    import os

    return {str(p.relative_to(root)): os.readlink(p) if p.is_symlink() else p.read_bytes() if p.is_file() else None
            for p in sorted(root.rglob("*"))}


def _refused(argv, capsys, root, *fragments):
    before = _tree(root)
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and all(f in err[0] for f in fragments), err
    assert _tree(root) == before
    return err[0]


def test_the_working_directory_is_never_the_build_directory(project, capsys, monkeypatch):
    monkeypatch.chdir(project)
    for build in (".", "..", str(project)):
        _refused(["run", "p.toml", "--build-dir", build, "-q"], capsys, project.parent, "working directory")


def test_a_users_directory_is_never_the_build_directory(project, capsys):
    mine = project / "mine"
    (mine / "t" / "ingest").mkdir(parents=True)
    (mine / "t" / "ingest" / "notes.txt").write_text("mine")
    _refused(["run", project / "p.toml", "--build-dir", mine, "-q"], capsys, project,
             str(mine / "t"), "not a build directory of sysid")
    (mine / "t" / "ingest" / "notes.txt").unlink()
    (mine / "t" / "ingest").rmdir()
    (mine / "t").rmdir()
    (mine / "photo.jpg").write_text("mine")  # the artifact root itself holds the user's file
    _refused(["run", project / "p.toml", "--build-dir", mine, "-q"], capsys, project, str(mine), "photo.jpg")
    (mine / "photo.jpg").unlink()
    (mine / "t").mkdir()
    shutil.copy(project / "fence.toml", mine / "t" / "fence.toml")  # an input inside the build directory
    text = (project / "p.toml").read_text().replace('file = "fence.toml"', f'file = "{mine / "t" / "fence.toml"}"')
    (project / "p.toml").write_text(text)
    _refused(["run", project / "p.toml", "--build-dir", mine, "-q"], capsys, project, "holds the pipeline's input")


def test_force_never_deletes_a_users_file_in_a_stage_directory(built, capsys):
    project = built
    ident, dataset = project / "build/t/identify", project / "build/t/ingest/a/dataset"
    for note in (ident / "notes.txt", dataset / "notes.txt"):
        note.write_text("mine")
        line = _refused(["run", project / "p.toml", "--build-dir", project / "build", "-q", "--force"], capsys,
                        project, "which sysid did not write")
        assert str(note.relative_to(project / "build/t").parts[0]) in line
        note.unlink()
    assert run(project, "--force", "identify") == 0  # nothing but its own output: recomputed


def _same_size_edit(path):
    text = path.read_text()
    i = text.index("0.")  # one digit changed: the same size, other content
    path.write_text(text[:i] + ("1" if text[i] != "1" else "2") + text[i + 1:])
    assert path.stat().st_size == len(text.encode())


def test_an_artifact_edited_to_the_same_size_is_kept(built, capsys):
    model = built / "build/t/identify/model/model.json"
    _same_size_edit(model)
    line = _refused(["run", built / "p.toml", "--build-dir", built / "build", "-q", "--force", "identify"], capsys,
                    built, str(model), "changed since sysid wrote it", "move it out of the build directory")
    assert "Traceback" not in line


# issue 26: `sysid status` called a stage "fresh" after its artifact was edited by hand
EDITED = ["identify/model/model.json", "synthesize/wall/certificates/certificates.json", "bundle/wall/bundle.json",
          "ingest/a/dataset/dataset.json"]


@pytest.mark.parametrize("artifact", EDITED)
def test_an_edited_artifact_is_not_fresh_and_run_keeps_the_edit(built, artifact, capsys):
    path = built / "build/t" / artifact
    _same_size_edit(path)  # an edit no size or timestamp check would see (the mtime changes too, doit's own test)
    task = {"identify": "identify", "synthesize": "synthesize:wall", "bundle": "bundle:wall",
            "ingest": "ingest:a"}[artifact.split("/")[0]]
    st = {s.name: s for s in engine.status(load_pipeline(built / "p.toml"), built / "build")}
    assert st[task].state == "edited", st[task]
    assert st[task].reasons[0].startswith("edited since written: ") and artifact.split("/", 2)[-1] in st[task].reasons[0]
    assert main(["status", str(built / "p.toml"), "--build-dir", str(built / "build")]) == 0
    assert any(line.startswith(f"edited {task}") for line in capsys.readouterr().out.splitlines())
    assert main(["run", str(built / "p.toml"), "--build-dir", str(built / "build"), "--dry-run"]) == 0
    assert any(line.startswith(f"edited {task}") for line in capsys.readouterr().out.splitlines())
    for extra in ([], ["--force"], ["--force", task]):  # --force recomputes, it never overwrites an edit
        _refused(["run", built / "p.toml", "--build-dir", built / "build", "-q", *extra], capsys, built,
                 str(path), "edited since", "move it out of the build directory")
    kept = built / "kept.json"
    path.rename(kept)  # the fix the line names: the edit kept elsewhere, then the stage re-runs
    assert states(built)[task] == "stale"
    assert run(built) == 0
    assert set(states(built).values()) == {"fresh"}
    assert path.is_file() and path.read_bytes() != kept.read_bytes()


def test_a_users_file_beside_a_fresh_artifact_blocks_nothing_that_need_not_run(built, capsys):
    note = built / "build/t/identify/model/notes.txt"
    note.write_text("mine")
    assert states(built)["identify"] == "fresh"
    assert run(built) == 0 and note.read_text() == "mine"
    plot = built / "build/t/validate/report/report.html"
    plot.unlink()  # a file sysid wrote, deleted: nothing of the user's to keep, the stage re-runs
    st = {s.name: s for s in engine.status(load_pipeline(built / "p.toml"), built / "build")}
    assert st["validate"].state == "stale" and "deleted" in "; ".join(st["validate"].reasons)
    assert run(built) == 0 and plot.is_file()


@pytest.mark.parametrize("state", [".lock", ".doit.json", "ingest/.a.failed", "identify"])
def test_build_state_that_is_a_symbolic_link_is_never_followed(built, state, capsys):
    victim = built / "victim.json"
    victim.write_text('{"user": "data"}\n')  # JSON: doit's database would load it and write itself into it
    link = built / "build/t" / state
    if link.is_dir():
        shutil.rmtree(link)
    link.unlink(missing_ok=True)
    link.symlink_to(victim)
    _refused(["run", built / "p.toml", "--build-dir", built / "build", "-q", "--force", "ingest:a"], capsys, built,
             str(link), "symbolic link")


def test_status_writes_nothing(built, capsys):
    db = built / "build/t/.doit.json"
    victim = built / "victim.json"
    shutil.copy(db, victim)
    db.unlink()
    db.symlink_to(victim)
    before = victim.read_bytes()
    assert main(["status", str(built / "p.toml"), "--build-dir", str(built / "build")]) == 0
    assert victim.read_bytes() == before and db.is_symlink()


def test_a_build_of_an_older_version_is_recognised_by_its_manifests(built):
    # stage directories written before the record of their files existed: manifest.json lists their outputs
    for record in (built / "build").rglob(RECORD):
        record.unlink()
    assert run(built, "--force", "identify") == 0
    assert (built / "build/t/identify" / RECORD).is_file()


def test_an_artifact_written_over_by_another_command_is_not_fresh(built, capsys):
    # `sysid bundle --out` into the build: sysid's own bytes (the record beside it says so), not the stage's
    t = built / "build/t"
    bundle = t / "bundle/wall/bundle.json"
    assert main(["bundle", "--model", str(t / "identify/model/model.json"), "--certificates",
                 str(t / "synthesize/wall/certificates/certificates.json"), "--kappa", "3", "--out", str(bundle)]) == 0
    st = {s.name: s for s in engine.status(load_pipeline(built / "p.toml"), built / "build")}
    assert st["bundle:wall"].state == "edited" and "differs from what stage bundle:wall wrote" in st[
        "bundle:wall"].reasons[0], st["bundle:wall"]
    capsys.readouterr()
    _refused(["run", built / "p.toml", "--build-dir", built / "build", "-q"], capsys, built, str(bundle))
