"""Only the command line speaks in flags (issue 27, "options truly once"; STYLE.md rule 12).

A library message names an option by its Python name through :func:`sysid.errors.opt`;
``str(exc)`` says the Python keyword, the CLI's error printer the flag and ``sysid run``
the pipeline key.  The scan below reads every string of the package outside
``sysid/cli`` (docstrings aside: they may show a command line) and fails on a flag of
the ``sysid`` command line, unless the string defines a command line itself (an
``add_argument`` call) or :data:`ALLOWED` says why it may.
"""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

import pytest
from helpers.sources import walked

from sysid.errors import InputError, ParameterError, keyword, opt, options_in, pipeline_key, render

ROOT = Path(__file__).resolve().parents[1]
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]+")

ALLOWED = {
    ("sysid/pipeline/stages.py", flag): "the sysid command line each stage's manifest records (`command`)"
    for flag in ("--out", "--data", "--geofence", "--model", "--certificates", "--validation", "--scenario")
} | {
    ("sysid/pipeline/reference.py", "--gap-max"): "docs/pipeline.md says that a key is also a flag, by example",
    ("sysid/pipeline/reference.py", "--build-dir"): "docs/pipeline.md says how the command line's `--build-dir` differs from the file's `build_dir` key",
    ("sysid/pipeline/reference.py", "--dry-run"): "docs/pipeline.md shows the command `sysid run PIPELINE --dry-run`",
    ("sysid/validation/stage.py", "--format"): "the declared flag of the option `formats` (flag=...)",
    ("sysid/identification/feedforward.py", "--no-feedforward"): "names the `sysid design` command to run",
}
"""(file, flag) pairs a library string may hold, and why."""

NOT_YET: dict[str, str] = {}
"""Files not converted yet, and why."""


def _known_flags() -> set[str]:
    """Every flag of the ``sysid`` command line and of every stage's options."""
    from sysid.cli import build_parser

    found: set[str] = set()
    todo = [build_parser()]
    while todo:
        parser = todo.pop()
        for action in parser._actions:
            found.update(s for s in action.option_strings if s.startswith("--"))
            if isinstance(action, argparse._SubParsersAction):
                todo.extend(action.choices.values())
    found -= {"--help", "--version"}
    return found


def _docstrings(nodes) -> set[int]:
    out = set()
    for node in nodes:
        body = getattr(node, "body", None)
        if not isinstance(body, list):
            continue
        for i, stmt in enumerate(body):
            first = i == 0 and isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            after_assign = i > 0 and isinstance(body[i - 1], (ast.Assign, ast.AnnAssign))
            if (first or after_assign) and isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
                out.add(id(stmt.value))
    return out


def _command_line_definitions(nodes) -> set[int]:
    """Strings that are arguments of an ``add_argument`` call: a command line being defined."""
    out = set()
    for node in nodes:
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "add_argument":
            out.update(id(a) for a in node.args if isinstance(a, ast.Constant))
    return out


def _flags_in_messages(path: Path, known: set[str]):
    nodes = walked(path)
    skip = _docstrings(nodes) | _command_line_definitions(nodes)
    for node in nodes:
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in skip:
            for flag in FLAG.findall(node.value):
                if flag in known:
                    yield node.lineno, flag


def test_no_library_message_names_a_flag():
    known = _known_flags()
    assert {"--out", "--pose-topic", "--gap-max", "--force", "--format"} <= known
    found, used = [], set()
    for path in sorted((ROOT / "sysid").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("sysid/cli/") or rel in NOT_YET:
            continue
        for line, flag in _flags_in_messages(path, known):
            if (rel, flag) in ALLOWED:
                used.add((rel, flag))
            else:
                found.append(f"{rel}:{line}: {flag}")
    assert found == [], "name the option with sysid.errors.opt(...), not its flag:\n" + "\n".join(found)
    assert set(ALLOWED) - used == set(), "allowed but no longer there (remove the entry)"


def test_an_option_is_named_in_each_callers_words():
    exc = InputError("log.csv", f"pass {opt('pose_topic', 'TOPIC')} or {opt('salvage', True)}; check {opt('frame')}")
    assert str(exc) == "log.csv: pass pose_topic=TOPIC or salvage=True; check frame"
    assert exc.problem == "pass pose_topic=TOPIC or salvage=True; check frame"
    assert exc.rendered(pipeline_key) == "log.csv: pass pose_topic = TOPIC or salvage = true; check frame"
    from sysid.data.stage import IngestOptions
    from sysid.options import flags
    from sysid.validation.stage import ValidateOptions

    assert exc.rendered(flags(IngestOptions)) == "log.csv: pass --pose-topic TOPIC or --salvage; check --frame"
    assert render(opt("formats"), flags(ValidateOptions)) == "--format"  # a declared flag, not the rule's
    assert render(opt("out"), flags()) == "--out" and render(opt("out")) == keyword("out") == "out"
    assert options_in(exc.marked) == {"pose_topic", "salvage", "frame"}
    with pytest.raises(ValueError, match="identifier"):
        opt("--pose-topic")


def test_a_parameter_error_names_its_parameter_as_source_and_in_the_text():
    from sysid.options import flags

    exc = ParameterError("gap_max", "must be positive; {name} is in seconds")
    assert str(exc) == "gap_max: must be positive; gap_max is in seconds" and exc.parameter == "gap_max"
    assert exc.rendered(flags()) == "--gap-max: must be positive; --gap-max is in seconds"
    odd = ParameterError("datasets[1]", "is an empty path")  # no identifier: shown as given
    assert str(odd) == odd.rendered(flags()) == "datasets[1]: is an empty path"


def test_python_and_the_command_line_name_the_same_bad_option_differently(tmp_path, capsys):
    """The same bad input: Python hears the keyword, the command line the flag."""
    import sysid
    from sysid.cli import main
    from sysid.sim import fleet

    with pytest.raises(ParameterError) as err:
        fleet.write_fleet(tmp_path / "fleet", vehicles=0)
    assert str(err.value) == "vehicles: must be a positive integer, got 0"
    assert fleet.main([str(tmp_path / "fleet"), "--vehicles", "0"]) == 2
    assert capsys.readouterr().err == "error: --vehicles: must be a positive integer, got 0\n"

    with pytest.raises(InputError) as err:
        sysid.simulate(tmp_path / "flight.log")
    assert "cannot tell the format from the suffix; pass format=" in str(err.value)
    assert "--format" not in str(err.value)
    assert main(["simulate", "--out", str(tmp_path / "flight.log")]) == 2
    line = capsys.readouterr().err
    assert "cannot tell the format from the suffix; pass --format " in line and "format=" not in line

    with pytest.raises(ParameterError) as err:
        sysid.ingest(tmp_path / "none.mcap", rate=0)
    assert str(err.value).startswith("rate: must be >= 1")
    assert main(["ingest", str(tmp_path / "none.mcap"), "--rate", "0", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.startswith("sysid ingest: error: --rate: must be >= 1")


def test_the_pipeline_engine_names_an_option_by_its_key():
    from sysid.pipeline.engine import _message

    exc = InputError("flight.mcap", f"ambiguous; pass {opt('rigid_body', 'NAME')}")
    assert _message(exc) == "flight.mcap: ambiguous; pass rigid_body = NAME"


def test_a_missing_input_names_the_inputs_option_in_each_callers_words():
    from sysid.errors import MissingInputError
    from sysid.identification.options import IdentifyOptions
    from sysid.options import flags

    exc = MissingInputError("d1", ["ref_vx"], ["position", "velocity"])
    assert "(inputs=position,velocity needs a log that records it)" in str(exc)
    assert "(--inputs position,velocity needs" in exc.rendered(flags(IdentifyOptions))
    assert "(inputs = position,velocity needs" in exc.rendered(pipeline_key)


def test_a_re_raised_error_keeps_the_options_it_names():
    """``raise XError(path, exc.problem)`` would print the Python keyword on the command line (the
    marks are rendered away in ``problem``); a library re-raise passes ``exc.marked``."""
    found = []
    for path in sorted((ROOT / "sysid").rglob("*.py")):
        for node in walked(path):
            if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call):
                for arg in node.exc.args:
                    if isinstance(arg, ast.Attribute) and arg.attr == "problem":
                        found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert found == [], "re-raise with exc.marked, not exc.problem: " + ", ".join(found)
    from sysid.options import flags

    exc = InputError("model.json", f"or set {opt('accept_below_thresholds', True)}")
    again = InputError("other.json", exc.marked)
    assert again.rendered(flags()) == "other.json: or set --accept-below-thresholds"
