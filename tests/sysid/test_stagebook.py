"""The stage book (sysid.stagebook): every list of stages is read from it, and each row is real."""

from __future__ import annotations

import inspect

import pytest

import sysid
from sysid import outputs, stagebook
from sysid.cli import build_parser
from sysid.options import Options
from sysid.pipeline import engine, spec


def _commands() -> dict:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return dict(sub.choices)


@pytest.mark.parametrize("row", stagebook.ROWS, ids=lambda r: r.name)
def test_every_row_names_what_exists(row):
    if row.options:
        assert issubclass(row.options_class(), Options)
    if row.module:
        run = row.run_module().run
        assert "options" in inspect.signature(run).parameters
    if row.command:
        assert row.command in _commands()
    if row.command and row.options:  # the command's flags are the book's options class's, every one
        from sysid.options import flag_of, spec_of

        given = {o for a in _commands()[row.command]._actions for o in a.option_strings}
        wanted = {flag_of(f) for f in row.options_class().option_fields() if spec_of(f).cli}
        assert wanted <= given, sorted(wanted - given)
    if row.level is not None:  # a pipeline stage plans its own tasks
        assert callable(stagebook.load(row.plan))
    if row.function:
        assert callable(getattr(sysid, row.function))
    if row.command and row.function:
        assert row.command.replace("-", "_") == row.function  # one name for the step, in the CLI and in Python
    if row.layout:
        kind = outputs.KINDS[row.name]
        assert (kind.layout, kind.primary) == (row.layout, row.primary)


def test_the_pipeline_reads_its_stages_from_the_book():
    assert set(spec.stage_options()) == {r.name for r in stagebook.ROWS if r.level is not None}
    assert spec.STAGE_TABLES == tuple(r.name for r in stagebook.ROWS if r.table)
    assert [s for level in engine.LEVELS for s in level] == sorted(stagebook.PIPELINE, key=lambda n: stagebook.BOOK[n].level)
    assert set(outputs.KINDS) == {r.name for r in stagebook.ROWS if r.layout}
    # the stage of every planned task is a row of the book (and the build directory is its name)
    from sysid.pipeline.stages import plan

    stages = plan(spec.load_pipeline("pipelines/paper.toml"))
    assert {s.stage for s in stages} <= set(stagebook.PIPELINE)
    assert all(s.out_dir.parts[2] == s.stage for s in stages)


def test_an_unknown_stage_names_the_stages():
    with pytest.raises(KeyError, match="expected one of ingest, fleet, identify"):
        stagebook.row("certify")


def test_the_python_front_door_has_every_command_of_the_book(tmp_path):
    """sysid.synthesize and sysid.scenario: the commands' steps by the commands' names."""
    import json

    from sysid.identification.model import load_model

    model = load_model("pipelines/models/paper-appendix.json")
    certs = sysid.synthesize(model, "pipelines/geofences/paper-2.toml", objective="lyapunov")
    doc = sysid.bundle(model, certs, out=tmp_path / "bundle.json")
    result = sysid.scenario(tmp_path / "bundle.json", "paper-2")
    assert result.metrics["violation_steps"] == 0 and doc["bundle_id"]
    # written with its plots: the lab's own shortest flight (one request held 1 s), not the paper's again
    written = sysid.scenario(tmp_path / "bundle.json", "mine", out=tmp_path / "fly", requests=[[-0.5, 0.5, -1.0, 1.0]])
    assert json.loads((tmp_path / "fly" / "metrics.json").read_text())["violation_steps"] == 0
    assert written.metrics["violation_steps"] == 0
    with pytest.raises(TypeError, match="bundle"):
        sysid.scenario(3, "paper-2")
    with pytest.raises(TypeError, match="scenario"):
        sysid.scenario(tmp_path / "bundle.json", 2)
    flight = sysid.simulate(tmp_path / "f.mcap", scenario="hover", seed=3)
    assert (tmp_path / "f.mcap").is_file() and flight.n_samples > 100
    assert len(sysid.ingest(tmp_path / "f.mcap").segments) >= 1
    c = sysid.export_c(tmp_path / "bundle.json", tmp_path / "c")
    assert sorted(p.name for p in c.iterdir() if not p.name.startswith(".")) == [
        "bundle.h", "erg.c", "erg.h", "export-c.json"]
