"""`placebench data list|describe|verify` and the data-driven subcommand registration."""

from __future__ import annotations

import argparse
import json
import sys

import pytest

from placebench.cli import data as data_cli

BUILTIN = ("gardens_point", "pittsburgh30k", "pittsburgh250k", "west_lake")


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="placebench")
    data_cli.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_list_table(capsys):
    assert _run(["data", "list"]) == 0
    out = capsys.readouterr().out
    for name in BUILTIN:
        assert name in out
    assert "test: 10000 db / 6816 q" in out and "red: 44 db / 44 q" in out and "within 25 m" in out
    assert "day_left, day_right, night_right" in out and "±5 frames" in out


def test_list_json(capsys):
    assert _run(["data", "list", "--json"]) == 0
    manifests = json.loads(capsys.readouterr().out)
    assert {m["name"] for m in manifests} >= set(BUILTIN)


def test_describe(capsys):
    assert _run(["data", "describe", "pittsburgh30k"]) == 0
    out = capsys.readouterr().out
    assert "datasets/pitts30k_test.mat" in out and "patchnetvlad" in out and "split='test'" in out


def test_through_main_entry_point(capsys):
    from placebench.cli.main import main

    assert main(["data", "list"]) == 0
    assert "west_lake" in capsys.readouterr().out
    assert main(["data", "describe", "no_such_dataset"]) == 2  # PlacebenchError -> status 2 with the message
    assert "known: " in capsys.readouterr().err


def test_subcommands_are_data_and_missing_module_is_skipped(monkeypatch):
    monkeypatch.setattr(data_cli, "SUBCOMMANDS", [*data_cli.SUBCOMMANDS[:3], "placebench.cli.no_such_subcommand"])
    names = [m.__name__ for m in data_cli._subcommand_modules()]
    assert names == ["placebench.cli.data_list", "placebench.cli.data_describe", "placebench.cli.data_verify"]


def test_broken_subcommand_module_is_not_hidden(tmp_path, monkeypatch):
    (tmp_path / "pb_broken_subcommand.py").write_text("import a_dependency_that_is_not_installed\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(data_cli, "SUBCOMMANDS", ["pb_broken_subcommand"])
    with pytest.raises(ModuleNotFoundError, match="a_dependency_that_is_not_installed"):
        data_cli._subcommand_modules()
    sys.modules.pop("pb_broken_subcommand", None)


def test_verify_table_truncates_and_all_shows_everything(gardens_point_tree, capsys):
    for i in range(30):
        (gardens_point_tree / "day_left" / f"Image{i:03d}.jpg").unlink()
    assert _run(["data", "verify", "gardens_point", "--root", str(gardens_point_tree), "--no-decode"]) == 1
    out = capsys.readouterr().out
    assert "... and 10 more" in out and "30 missing" in out
    assert _run(["data", "verify", "gardens_point", "--root", str(gardens_point_tree), "--all", "--no-decode"]) == 1
    assert "Image029.jpg" in capsys.readouterr().out
