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
