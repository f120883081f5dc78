"""Routes are samples: ``seed`` (``--env-arg seed=N``, ``env_args.seed``, ``evaluate(..., seed=N)``) chooses the
synthetic route; the reset seed has its own name (``reset_seed``, ``--reset-seed``), and the old spelling
of it still works with a warning."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from placebench.cli.main import main
from placebench.env.core import make_env
from placebench.errors import EnvConfigError
from placebench.evaluation import evaluate
from placebench.report import Report
from placebench.sweep.spec import SweepSpecError, parse_spec

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--env-arg", "num_frames=12", "--env-arg", "image_size=[24, 32]", "--no-progress"]


def _fingerprint(report: Report) -> str:
    return report.metadata["dataset"]["fingerprint"]


def test_env_arg_seed_chooses_the_route(tmp_path, capsys) -> None:
    for seed in (0, 1):
        assert main(["run", "random", *TINY, "--env-arg", f"seed={seed}", "--out", str(tmp_path / f"s{seed}")]) == 0
    assert main(["run", "random", *TINY, "--out", str(tmp_path / "default")]) == 0
    capsys.readouterr()
    s0, s1, default = (Report.load(tmp_path / n) for n in ("s0", "s1", "default"))
    assert _fingerprint(s0) != _fingerprint(s1) and _fingerprint(s0) == _fingerprint(default)
    assert s1.metadata["dataset"]["info"]["seed"] == 1 and s1.metadata["env"]["kwargs"]["seed"] == 1
    assert s1.metadata["protocol"]["reset_seed"] == 0


def test_evaluate_seed_chooses_the_route_and_reset_seed_the_starts() -> None:
    from baselines.sanity import RandomLocalizer
    from placebench.datasets import synthetic

    kwargs = dict(num_frames=12, image_size=(24, 32), progress=False)
    three = evaluate(RandomLocalizer(), "placebench/Synthetic-v0", seed=3, **kwargs)
    assert _fingerprint(three) == synthetic(seed=3, num_frames=12, image_size=(24, 32)).fingerprint()
    assert _fingerprint(three) != _fingerprint(evaluate(RandomLocalizer(), "placebench/Synthetic-v0", **kwargs))
    starts = [evaluate(RandomLocalizer(), "placebench/Synthetic-v0", protocol="random-starts", episodes=3,
                       reset_seed=s, episode_length=3, **kwargs).queries["query"].tolist() for s in (0, 0, 5)]
    assert starts[0] == starts[1] != starts[2]


def test_the_old_spellings_of_the_reset_seed_still_work_with_a_warning(tmp_path, capsys, episode) -> None:
    from baselines.sanity import RandomLocalizer

    args = ["run", "random", *TINY, "--protocol", "random-starts", "--env-arg", "episode_length=3",
            "--episodes", "2"]
    assert main([*args, "--seed", "4", "--out", str(tmp_path / "old")]) == 0
    assert "--seed is deprecated" in capsys.readouterr().err
    assert main([*args, "--reset-seed", "4", "--out", str(tmp_path / "new")]) == 0
    old, new = Report.load(tmp_path / "old"), Report.load(tmp_path / "new")
    assert old.metadata["protocol"]["reset_seed"] == 4 and old.queries["query"].equals(new.queries["query"])
    assert main([*args, "--seed", "4", "--reset-seed", "4", "--out", str(tmp_path / "both")]) == 2
    assert "give --reset-seed alone" in capsys.readouterr().err
    # a made environment has its route: seed= there is the old spelling of reset_seed=
    with pytest.warns(FutureWarning, match="use reset_seed="):
        report = evaluate(RandomLocalizer(), make_env(episode), seed=2, progress=False)
    assert report.metadata["protocol"]["reset_seed"] == 2
    with pytest.raises(EnvConfigError, match="give reset_seed= alone"):
        evaluate(RandomLocalizer(), make_env(episode), seed=2, reset_seed=2, progress=False)


def test_a_dataset_that_takes_no_seed_says_which_seed_is_which(tmp_path) -> None:
    from baselines.sanity import RandomLocalizer

    with pytest.raises(EnvConfigError, match=r"seed= is an environment argument: the synthetic route's seed"):
        evaluate(RandomLocalizer(), "placebench/VPRBench-v0", root=str(tmp_path), seed=1, progress=False)


def _documented_sweep() -> str:
    """The sweep spec example of the README (or of the docs page it moved to)."""
    for page in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for block in re.findall(r"```toml\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S):
            if "[axes]" in block:
                return block
    raise AssertionError("no sweep spec example ([axes] in a ```toml block) in README.md or docs/")


def test_the_documented_sweep_varies_what_changes_the_result(tmp_path) -> None:
    import tomllib

    from placebench.sweep.cells import run_cell

    spec = parse_spec(tomllib.loads(_documented_sweep()), source="README")
    assert len(spec.cells) > 1
    reports = {}
    for cell in spec.cells:
        run_cell(cell, tmp_path / cell.id)
        reports[cell.id] = Report.load(tmp_path / cell.id)
    cols = ["query", "answer", "confidence"]
    tables = [r.queries[cols].to_csv(index=False) for r in reports.values()]
    assert len(set(tables)) == len(tables)  # no two cells are twins
    routes = {(c.localizer, c.env_args.get("preset"), c.env_args.get("seed")): _fingerprint(reports[c.id])
              for c in spec.cells}
    seeds = {c.env_args.get("seed") for c in spec.cells}
    assert len(seeds) > 1, "the documented sweep should vary the route seed"
    for (loc, preset, seed), fp in routes.items():  # the same localizer and preset on two routes: two routes
        assert all(fp != other for (lo, pr, se), other in routes.items() if (lo, pr) == (loc, preset) and se != seed)


def test_a_sweep_spec_names_the_reset_seed_and_warns_on_the_old_key() -> None:
    with pytest.warns(FutureWarning, match="'seed' is deprecated"):
        old = parse_spec({"fixed": {"localizer": "random"}, "axes": {"seed": [0, 1]}}).cells
    new = parse_spec({"fixed": {"localizer": "random"}, "axes": {"reset_seed": [0, 1]}}).cells
    assert old == new and [c.reset_seed for c in new] == [0, 1] and old[0].id == new[0].id
    with pytest.warns(FutureWarning), pytest.raises(SweepSpecError, match="given twice"):
        parse_spec({"fixed": {"localizer": "random", "seed": 0, "reset_seed": 1}})
    routes = parse_spec({"fixed": {"localizer": "random"}, "axes": {"env_args.seed": [0, 1]}}).cells
    assert [c.env_args["seed"] for c in routes] == [0, 1] and routes[0].id != routes[1].id
