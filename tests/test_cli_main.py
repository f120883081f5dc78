"""The command-line dispatcher: core commands, plugin commands, and a broken plugin."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

from placebench.cli import main as cli_main


def test_core_commands_are_present() -> None:
    parser = cli_main.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"data", "localizers", "run", "leaderboard"} <= set(sub.choices)


def test_a_broken_plugin_command_is_left_out_with_a_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    broken = EntryPoint(name="broken", value="no_such_module_xyz:add_parser", group="placebench.commands")
    real = cli_main._command_modules

    def with_broken() -> dict[str, object]:
        return {**real(), "broken": broken}

    monkeypatch.setattr(cli_main, "_command_modules", with_broken)
    with pytest.warns(RuntimeWarning, match="'broken'.*no_such_module_xyz"):
        parser = cli_main.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert "broken" not in sub.choices and "data" in sub.choices


def test_version_flag(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("placebench ")


def _all_parsers(parser):
    import argparse

    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in {id(p): p for p in action.choices.values()}.values():
                yield from _all_parsers(sub)


def test_help_shows_no_rest_markup() -> None:
    """Issue 14 (10): ``placebench --help`` showed the docstring's raw ``placebench``, ``train`` a ``...``."""
    parsers = list(_all_parsers(cli_main.build_parser()))
    assert len(parsers) > 5
    for parser in parsers:
        text = parser.format_help() + parser.format_usage()
        assert "``" not in text and ":func:`" not in text and ":class:`" not in text, parser.prog
    top = parsers[0].format_help()
    assert "placebench: the command-line entry point" not in top and "visual place recognition" in top


def test_plain_text_strips_rest_roles_and_literals() -> None:
    assert cli_main.plain_text("``run`` calls :func:`placebench.evaluate` and :class:`~placebench.report.Report`"
                               ) == "run calls placebench.evaluate and Report"
    assert cli_main.plain_text(":ref:`the docs <docs>`") == "the docs"


def test_debug_is_accepted_before_and_after_every_command() -> None:
    parser = cli_main.build_parser()
    assert parser.parse_args(["--debug", "localizers", "list"]).debug is True
    assert parser.parse_args(["localizers", "list", "--debug"]).debug is True
    assert parser.parse_args(["localizers", "list"]).debug is False
