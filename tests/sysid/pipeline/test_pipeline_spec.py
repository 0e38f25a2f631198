"""Pipeline file keys of identification on real flights: inputs, delay, order tables, validate-only logs."""

from __future__ import annotations

import pytest

from sysid.cli import main
from sysid.cli.identify import _delay, _inputs, _order
from sysid.errors import PipelineError
from sysid.pipeline.spec import load_pipeline
from sysid.pipeline.stages import plan


def _write(tmp_path, identify: str, logs: str = '{ path = "a.mcap" }, { path = "b.mcap" }') -> object:
    for name in ("a.mcap", "b.mcap", "new.mcap"):
        (tmp_path / name).write_bytes(b"")
    p = tmp_path / "p.toml"
    p.write_text(f'name = "t"\n[inputs]\nlogs = [{logs}]\n[identify]\n{identify}\n')
    return p


def _argv(stages, name):
    return next(s.argv for s in stages if s.name == name)


def test_identify_keys_become_the_command_line_flags(tmp_path):
    p = _write(tmp_path, 'order = { x = 3, y = 3, z = 2 }\ninputs = ["position", "velocity"]\ndelay = "auto"')
    argv = _argv(plan(load_pipeline(p), tmp_path / "build"), "identify")
    i = argv.index("--order")
    assert argv[i + 1] == "x=3,y=3,z=2"
    assert argv[argv.index("--inputs") + 1] == "position,velocity"
    assert argv[argv.index("--delay") + 1] == "auto"
    # each value parses back with the command's own parsers (one definition of the option)
    assert _order(argv[i + 1]) == {"x": 3, "y": 3, "z": 2}
    assert _inputs("position,velocity") == ("position", "velocity") and _delay("auto") == "auto"
    argv = _argv(plan(load_pipeline(_write(tmp_path, "order = 6\ndelay = 3")), tmp_path / "build"), "identify")
    assert argv[argv.index("--order") + 1] == "6" and argv[argv.index("--delay") + 1] == "3"


def test_validate_only_logs_are_unseen_by_identification(tmp_path):
    p = _write(tmp_path, "order = 6", '{ path = "a.mcap" }, { path = "b.mcap" }, '
                                      '{ path = "new.mcap", role = "validate" }')
    stages = plan(load_pipeline(p), tmp_path / "build")
    ident, val = _argv(stages, "identify"), _argv(stages, "validate")
    assert not any("new" in a for a in ident) and any("/ingest/new/" in a for a in val)
    assert any("/ingest/a/" in a for a in ident) and "ingest:new" in {s.name for s in stages}
    identify = next(s for s in stages if s.name == "identify")
    assert not any("new" in str(f) for f in identify.file_dep)


@pytest.mark.parametrize("logs, match", [
    ('{ path = "a.mcap", role = "test" }', "role must be one of"),
    ('{ path = "a.mcap", role = "validate" }', "identification needs at least one"),
])
def test_bad_roles_are_refused(tmp_path, logs, match):
    with pytest.raises(PipelineError, match=match):
        load_pipeline(_write(tmp_path, "order = 6", logs))


def test_paper_pipeline_orders_the_whole_model():
    from pathlib import Path

    spec = load_pipeline(Path(__file__).resolve().parents[3] / "pipelines" / "paper.toml")
    assert spec.params["identify"]["order"] == 6 and spec.params["identify"]["structure"] == "decoupled"


def test_unknown_identify_key_is_still_refused(tmp_path, capsys):
    p = _write(tmp_path, "inputz = [\"position\"]")
    assert main(["run", str(p), "--dry-run"]) == 2
    assert "inputz" in capsys.readouterr().err


def test_every_pipeline_key_is_a_flag_of_its_stage_command():
    """Pipeline keys and command flags cannot drift: each key's flag exists in the stage's parser."""
    from sysid.cli import build_parser
    from sysid.pipeline.spec import LOG_KEYS, STAGE_KEYS
    from sysid.pipeline.stages import flag_of

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    command = {"ingest": "ingest", "identify": "identify", "validate": "validate", "bundle": "bundle",
               "scenarios": "scenario"}
    for stage, keys in STAGE_KEYS.items():
        extra = (LOG_KEYS - {"path", "role"}) if stage == "ingest" else set()
        options = {o for a in sub.choices[command[stage]]._actions for o in a.option_strings}
        missing = sorted(k for k in keys | extra if flag_of(k) not in options)
        assert not missing, f"[{stage}] keys without a {command[stage]} flag: {missing}"
