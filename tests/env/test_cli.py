"""``placebench localizers list`` and ``placebench run``."""

from __future__ import annotations

import json

import pytest

from placebench.cli.main import main
from placebench.cli.run import parse_pairs, parse_value
from placebench.errors import EnvConfigError
from placebench.report import Report

SYNTH_ARGS = ["--env", "placebench/Synthetic-v0", "--env-arg", "num_frames=12", "--env-arg", "image_size=[24, 32]"]


def test_localizers_list_shows_the_sanity_baselines(capsys):
    assert main(["localizers", "list"]) == 0
    out = capsys.readouterr().out
    for name, target in (("random", "baselines.sanity:RandomLocalizer"), ("oracle", "baselines.sanity:OracleLocalizer"),
                         ("pixel-nn", "baselines.sanity:PixelNNLocalizer")):
        assert any(line.split()[:2] == [name, target] for line in out.splitlines()), out


def test_registry_entries_and_summaries():
    from placebench.registry import available_localizers, localizer_entries

    entries = {e.name: e for e in localizer_entries()}
    assert {"random", "oracle", "pixel-nn"} <= set(available_localizers()) == set(entries)
    assert entries["pixel-nn"].summary().startswith("Nearest neighbour on :func:`pixel_descriptor`")
    assert entries["pixel-nn"].distribution == "placebench"


def test_run_writes_a_report(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "pixel-nn", *SYNTH_ARGS, "--arg", "size=[12, 16]", "--arg", "patch=4",
                 "--out", str(out), "--reset-seed", "3", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "report written to" in printed and "precision" in printed
    report = Report.load(out)
    md = report.metadata
    assert md["localizer"]["name"] == "pixel-nn" and md["localizer"]["args"] == {"size": [12, 16], "patch": 4}
    assert md["localizer"]["config"]["size"] == [12, 16]
    assert md["env"] == {"id": "placebench/Synthetic-v0",
                         "kwargs": {"num_frames": 12, "image_size": [24, 32], "protocol": "full"}}
    assert md["protocol"]["name"] == "full" and md["protocol"]["reset_seed"] == 3


def test_run_the_oracle_with_random_starts(tmp_path):
    out = tmp_path / "oracle"
    env_kwargs = json.dumps({"num_frames": 12, "image_size": [24, 32], "episode_length": 4})
    assert main(["run", "oracle", *SYNTH_ARGS, "--env-arg", "episode_length=4", "--protocol", "random-starts",
                 "--episodes", "3", "--arg", "env=placebench/Synthetic-v0", "--arg", f"env_kwargs={env_kwargs}",
                 "--out", str(out), "--no-progress"]) == 0
    report = Report.load(out)
    assert len(report) == 12 and report.summary["precision"] == 1.0 and report.summary["recall"] == 1.0
    assert report.metadata["protocol"]["name"] == "random-starts"


def test_run_vectorised(tmp_path):
    out = tmp_path / "vec"
    assert main(["run", "random", *SYNTH_ARGS, "--num-envs", "2", "--episodes", "2", "--out", str(out),
                 "--no-progress"]) == 0
    report = Report.load(out)
    assert report.metadata["protocol"]["num_envs"] == 2 and report.queries["episode"].nunique() == 2


def test_unknown_localizer_and_env_list_the_known_ones(tmp_path, capsys):
    assert main(["run", "pixelnn", *SYNTH_ARGS, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "unknown localizer 'pixelnn'" in err and "pixel-nn" in err and "oracle" in err
    assert main(["run", "random", "--env", "placebench/Synth-v0", "--out", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert "placebench/Synth-v0" in err and "placebench/Synthetic-v0" in err
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_bad_arguments_are_clear_errors(tmp_path, capsys):
    assert main(["run", "random", *SYNTH_ARGS, "--arg", "seed", "--out", str(tmp_path / "z")]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["run", "random", *SYNTH_ARGS, "--arg", "sed=1", "--out", str(tmp_path / "z")]) == 2
    err = capsys.readouterr().err
    assert "does not accept the arguments ['sed']" in err and "seed" in err.split("parameters:")[1]
    assert main(["run", "random", *SYNTH_ARGS, "--env-arg", "protocol=full", "--out", str(tmp_path / "z")]) == 2
    assert "--protocol" in capsys.readouterr().err


def test_values_are_json_literals_or_bare_words():
    assert parse_value("3") == 3 and parse_value("0.5") == 0.5 and parse_value("true") is True
    assert parse_value("null") is None and parse_value("[64, 64]") == [64, 64] and parse_value('{"a": 1}') == {"a": 1}
    assert parse_value("day_left") == "day_left" and parse_value('"7"') == "7" and parse_value('""') == ""
    for word in ("placebench/Synthetic-v0", "/data/gardens_point", "~/runs/x.pt", "./data", "conv3", "a:b+c@d"):
        assert parse_value(word) == word
    assert parse_pairs(["a=1", 'b="x=y"'], "--arg") == {"a": 1, "b": "x=y"}
    with pytest.raises(EnvConfigError, match="twice"):
        parse_pairs(["a=1", "a=2"], "--arg")
    with pytest.raises(EnvConfigError, match="KEY=VALUE"):
        parse_pairs(["=1"], "--arg")


@pytest.mark.parametrize(("value", "needle"), [
    ("[32, 64", "neither JSON"), ("1,2", "neither JSON"), (".5", "neither JSON"), ("x=y", "neither JSON"),
    ("a b", "neither JSON"), ("", "empty value"), ("True", "JSON spells it true"), ("None", "JSON spells it null"),
    ("NaN", "no NaN"), ("-Infinity", "no NaN"), ("inf", "no NaN"), ("1e400", "1e400 beyond float's range"),
    ("[16, -1e999]", "-1e999 beyond"),  # they became infinity silently (issue 14 item 12)
])
def test_values_that_are_neither_json_nor_a_bare_word_are_refused_naming_the_key(value, needle):
    """Issue 14 (6): these used to become strings silently ('size=[32, 64' then failed deep inside)."""
    with pytest.raises(EnvConfigError, match=needle) as err:
        parse_pairs([f"size={value}"], "--arg")
    assert str(err.value).startswith("--arg size: ")
