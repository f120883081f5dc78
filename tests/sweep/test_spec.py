"""The sweep spec: grid expansion, stable cell ids, and every error refused by name before any cell runs."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from placebench.cli.main import main
from placebench.errors import PlacebenchError
from placebench.sweep.cells import Cell
from placebench.sweep.spec import SweepSpecError, check_cells, load_spec, parse_spec


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


def test_grid_is_the_cartesian_product_with_defaults_filled(grid: str, tmp_path: Path) -> None:
    spec = load_spec(write(tmp_path, grid))
    assert len(spec.cells) == 8
    first = spec.cells[0]
    assert first == Cell(localizer="random", args={}, env="placebench/Synthetic-v0",
                         env_args={"num_frames": 20, "image_size": [32, 32], "preset": "easy"},
                         protocol="full", episodes=1, reset_seed=0)
    assert spec.cells[1].reset_seed == 1 and spec.cells[2].env_args["preset"] == "hard"
    assert spec.cells[0].env_args is not spec.cells[2].env_args  # no shared mutable table
    assert len({c.id for c in spec.cells}) == 8
    check_cells(spec.cells, source="grid")


def test_cell_id_is_stable_from_content_not_from_spelling() -> None:
    a = parse_spec({"fixed": {"localizer": "random", "seed": 0, "env_args": {"b": 1, "a": 2}}}).cells[0]
    b = parse_spec({"fixed": {"env_args": {"a": 2, "b": 1}, "localizer": "random", "protocol": "full"}}).cells[0]
    assert a.id == b.id and a.id.startswith("random_Synthetic-v0_s0_")
    c = parse_spec({"fixed": {"localizer": "random", "seed": 1, "env_args": {"b": 1, "a": 2}}}).cells[0]
    assert c.id != a.id
    # pinned: the id must not change between placebench versions, or resumes would rerun everything
    assert Cell(localizer="random").id == "random_Synthetic-v0_s0_" + Cell(localizer="random").digest[:12]
    assert Cell(localizer="pkg.mod:My Loc").id.startswith("My-Loc_Synthetic-v0_s0_")


@pytest.mark.parametrize(("text", "match"), [
    ("[fixed]\nlocalizer = 'random'\nepisode = 2\n", "unknown key 'episode'"),
    ("[fixed]\nlocalizer = 'random'\n[extra]\na = 1\n", r"unknown table \[extra\]"),
    ("[fixed]\nlocalizer = 'random'\nepisodes = '3'\n", r"fixed.episodes = '3' \(str\): expected an integer"),
    ("[fixed]\nlocalizer = 'random'\nepisodes = 0\n", "fixed.episodes = 0"),
    ("[fixed]\nlocalizer = 'random'\nseed = true\n", "fixed.seed = True"),
    ("[fixed]\nlocalizer = 'random'\nenv_args = [1]\n", "fixed.env_args = \\[1\\].*expected a table"),
    ("[fixed]\nlocalizer = 'random'\n[axes]\nseed = []\n", "axes.seed = \\[\\]: an axis is a non-empty array"),
    ("[fixed]\nlocalizer = 'random'\n[axes]\nseed = 3\n", "axes.seed = 3"),
    ("[fixed]\nlocalizer = 'random'\n[axes]\n'seed.x' = [1]\n", "a dotted key addresses a field of args or env_args"),
    ("[fixed]\nlocalizer = 'random'\n[axes]\nlocalizer = ['pixel-nn']\n", "'localizer' is also in \\[fixed\\]"),
    ("[fixed]\nlocalizer = 'random'\nenv_args = {preset = 'easy'}\n[axes]\n'env_args.preset' = ['hard']\n",
     "field 'preset' is also set by fixed.env_args"),
    ("[fixed]\nlocalizer = 'random'\n[axes]\nseed = [1, 1]\n", "an axis lists a value twice"),
    ("[fixed]\nlocalizer = 'random'\nwhen = 1979-05-27\n", "unknown key 'when'"),
    ("[fixed]\nlocalizer = 'random'\nargs = { when = 1979-05-27 }\n", "fixed.args.when = datetime.date"),
    ("[fixed]\nseed = 1\n", "no localizer"),
    ("[fixed\n", "not valid TOML"),
])
def test_malformed_spec_is_refused_naming_the_key(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(SweepSpecError, match=match):
        load_spec(write(tmp_path, text))


@pytest.mark.parametrize(("fixed", "match"), [
    ({"localizer": "no-such-localizer"}, "unknown localizer 'no-such-localizer'"),
    ({"localizer": "placebench.sweep.testing:NoSuch"}, "cannot import 'NoSuch'"),
    ({"localizer": "random", "env": "placebench/NoSuch-v0"}, "unknown environment id 'placebench/NoSuch-v0'"),
    ({"localizer": "random", "protocol": "sideways"}, "protocol 'sideways' is unknown"),
    ({"localizer": "pixel-nn", "args": {"bogus": 1}}, "does not accept the arguments \\['bogus'\\]"),
    ({"localizer": "random", "env_args": {"preset": "nope"}}, "unknown synthetic preset 'nope'"),
    ({"localizer": "random", "env_args": {"protocol": "full"}}, "give the protocol with the key 'protocol'"),
])
def test_missing_localizer_env_or_bad_argument_is_refused_before_running(fixed: dict, match: str) -> None:
    spec = parse_spec({"fixed": {**fixed}}, source="s.toml")
    with pytest.raises(SweepSpecError, match=match) as info:
        check_cells(spec.cells, source="s.toml")
    assert "s.toml: cell " in str(info.value) and isinstance(info.value, PlacebenchError)


def test_cli_refuses_a_bad_spec_before_any_cell_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = write(tmp_path, "[fixed]\nlocalizer = 'random'\n[axes]\nseed = [0, 1]\nepisodes = [1, 'x']\n")
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "axes.episodes[1] = 'x'" in err and not out.exists()


def test_without_ray_the_command_says_how_to_install_it(grid: str, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str],
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    spec = write(tmp_path, grid)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "pip install 'placebench[ray]'" in err
    assert main(["extract", "pixel-nn", "--shards", "2"]) == 2
    assert "pip install 'placebench[ray]'" in capsys.readouterr().err


def test_core_sweep_modules_import_neither_ray_nor_torch() -> None:
    import subprocess

    code = ("import sys, placebench.cli.main as m; m.build_parser(); import placebench.sweep.runner, "
            "placebench.sweep.extraction, placebench.sweep.spec; "
            "bad = [x for x in ('ray', 'torch') if x in sys.modules]; print(bad); sys.exit(bool(bad))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_plot_labels_name_the_axis_values_of_each_cell(grid: str, tmp_path: Path) -> None:
    from placebench.sweep.plot import cell_labels

    spec = load_spec(write(tmp_path, grid))
    labels = cell_labels(spec.cells, list(spec.axes))
    assert labels[spec.cells[0].id] == "random preset=easy seed=0"
    assert len(set(labels.values())) == 8
    same = [Cell(localizer="random", reset_seed=0), Cell(localizer="random", reset_seed=1)]
    assert cell_labels(same, []) == {c.id: f"random ({c.id})" for c in same}  # no axis tells them apart


# --- issue 21: a hypothesis search over sweep specs ------------------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_leaf = st.one_of(st.none(), st.booleans(), st.integers(-3, 3), st.integers(), st.floats(allow_nan=True),
                  st.text(max_size=6), st.sampled_from(["random", "pixel-nn", "os:system", "builtins:open",
                                                         "placebench.sweep.testing:BusyLocalizer", "full",
                                                         "placebench/Synthetic-v0", "env_args.preset", "args.k"]))
_values = st.recursive(_leaf, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                      st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                       max_leaves=8)
_keys = st.sampled_from(["localizer", "args", "env", "env_args", "protocol", "episodes", "seed", "args.k",
                         "env_args.num_frames", "env_args.preset", "bogus"])
_tables = st.dictionaries(_keys, _values, max_size=4)
_specs = st.dictionaries(st.sampled_from(["fixed", "axes", "other"]), st.one_of(_tables, _values), max_size=3)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=_specs)
def test_any_spec_parses_and_checks_or_is_a_typed_error(data) -> None:
    """Every spec (random tables, keys and values, hostile import paths among them) parses and checks, or
    raises a PlacebenchError; no cell is run and no import-path callable is called."""
    try:
        spec = parse_spec(data, source="h.toml")
        check_cells(spec.cells[:4], source="h.toml")
    except PlacebenchError:
        pass


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.one_of(st.text(max_size=80), st.sampled_from(["[fixed]\nlocalizer = 'os:system'\n",
                                                             "[axes]\nseed = [[[[[[1]]]]]]\n",
                                                             "[fixed]\nlocalizer = 'random'\nseed = 1e400\n"])))
def test_any_spec_file_loads_or_is_a_typed_error(tmp_path: Path, text: str) -> None:
    try:
        load_spec(write(tmp_path, text))
    except PlacebenchError:
        pass
