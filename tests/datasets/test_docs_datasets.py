"""docs/datasets.md: its runnable example runs, and its `placebench data` commands exist."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

PAGE = Path(__file__).resolve().parents[2] / "docs" / "datasets.md"


def _section() -> str:
    return PAGE.read_text(encoding="utf-8")


def test_runnable_example(capsys):
    section = _section()
    marker = section.index("This runs as written")
    code = re.search(r"```python\n(.*?)```", section[marker:], re.S).group(1)
    exec(compile(code, "docs/datasets.md (example)", "exec"), {"__name__": "__readme__"})
    assert capsys.readouterr().out.split() == ["3", "3", "(32,", "48,", "3)", "[1", "2]"]


def test_data_commands_in_readme_parse():
    from placebench.cli import data as data_cli

    parser = argparse.ArgumentParser(prog="placebench")
    data_cli.add_parser(parser.add_subparsers(dest="command"))
    commands = re.findall(r"^placebench (data [^#\n]*?)\s*(?:#.*)?$", _section(), re.M)
    assert len(commands) >= 3
    for command in commands:
        args = parser.parse_args(command.split())
        assert callable(args.func)
    for name in ("gardens_point", "west_lake", "pittsburgh30k", "pittsburgh250k"):
        assert f"`{name}`" in _section()


@pytest.mark.parametrize("name", ["gardens_point", "west_lake", "pittsburgh30k", "pittsburgh250k"])
def test_readme_options_match_manifests(name):
    from placebench.datasets.manifest import get_manifest

    row = next(line for line in _section().splitlines() if line.startswith(f"| `{name}`"))
    for key, opt in get_manifest(name).options.items():
        assert f"`{key}={opt.default!r}`".replace("'", '"') in row, (key, row)
