"""``sysid CMD ...`` is parsed by CMD's parser alone (:func:`sysid.cli.build_parser`), which must be
the parser the whole command line has for CMD: the same options, defaults, choices and help."""

from __future__ import annotations

import argparse

import pytest

from sysid.cli import build_parser, commands, main


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _described(parser: argparse.ArgumentParser) -> list[tuple]:
    return [(a.option_strings, a.dest, a.default, a.choices, a.nargs, a.required, a.help, type(a).__name__)
            for a in parser._actions]


def test_every_command_module_registers_its_own_name():
    assert sorted(_subparsers(build_parser())) == sorted(commands())


@pytest.mark.parametrize("command", commands())
def test_a_commands_own_parser_is_the_one_the_whole_line_has(command):
    alone = _subparsers(build_parser(command))
    assert list(alone) == [command]
    whole = _subparsers(build_parser())[command]
    assert _described(alone[command]) == _described(whole)
    assert alone[command].format_help() == whole.format_help()


def test_an_unknown_command_is_refused_naming_the_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["valdate", "model.json"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'valdate'" in err and all(c in err for c in commands())
