"""Property tests (hypothesis) over the command line: ``placebench.cli.main.main(argv)`` with generated argv.

Every input either succeeds or fails as a PlacebenchError, which ``main`` turns into one
``placebench CMD: error: ...`` line and exit status 2; argparse's own usage errors (``SystemExit(2)``) are
fine too. No other exception type may escape (issue 14, item 12). The runs use a six-image VPR-Bench tree,
so an example costs a fifth of a second.

Inputs that fail today and are fixed by other items of issue 14 are kept out of the property generators and
listed one by one in :data:`KNOWN_FAILURES` (``xfail(strict=False)`` naming the item), so they can be
un-xfailed, and the generators widened (see ``WIDEN_WHEN_FIXED``), once those fixes are merged.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from PIL import Image

from placebench.cli.main import main

VPR_ID = "placebench/VPRBench-v0"
COUNTER = itertools.count()
# What the generators leave out until the named item is merged (then add them to the strategies below):
WIDEN_WHEN_FIXED = {
    "run --arg KEY=VALUE (any value)": "item 6 (test_run_localizer_arguments_are_errors_not_crashes, xfail)",
    "run oracle without --arg env=...": "item 7",
    "run --env <a non-placebench id> / VPRBench-v0 without root / an unknown --env-arg key / root=1": "item 6",
    "run --out <existing file> / <unwritable> / ''": "items 1 and 6",
    "leaderboard --output / --plot <unwritable>": "item 9",
    "leaderboard --plot with a metric named twice in --metrics": "item 9",
}


def _vprbench_tree(root: Path, n: int = 6) -> Path:
    rng = np.random.default_rng(0)
    for name in ("ref", "query"):
        (root / name).mkdir(parents=True)
    for i in range(n):
        place = rng.integers(0, 256, size=(12, 16, 3)).astype(np.uint8)
        Image.fromarray(place).save(root / "ref" / f"{i}.png")
        Image.fromarray(place).save(root / "query" / f"{i}.png")
    gt = np.empty((n, 2), dtype=object)
    for i in range(n):
        gt[i, 0], gt[i, 1] = i, [i]
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)
    return root


def outcome(argv: list[str]) -> int:
    """``main(argv)``'s exit status (argparse's ``SystemExit`` included); any other exception propagates."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse: usage error (2) or --help/--version (0)
            assert exc.code in (0, 2), (argv, exc.code)
            return int(exc.code)
    assert isinstance(rc, int), (argv, rc)
    return rc


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path | str]:
    base = tmp_path_factory.mktemp("cli-properties")
    vpr = _vprbench_tree(base / "vpr")
    root_arg = f"root={json.dumps(str(vpr))}"
    good = base / "runs" / "good"
    assert outcome(["run", "pixel-nn", "--env", VPR_ID, "--env-arg", root_arg, "--out", str(good),
                    "--no-progress"]) == 0
    shutil.copytree(good, base / "corrupt")
    (base / "corrupt" / "queries.csv").write_text("not, the, file\n")
    (base / "afile").write_text("x")
    (base / "empty").mkdir()
    return {"base": base, "vpr": vpr, "root_arg": root_arg}


def fresh(world: dict) -> str:
    return str(world["base"] / "out" / str(next(COUNTER)))


# --- run ---------------------------------------------------------------------------------------------------
json_texts = st.sampled_from(["1", "0", "-1", "2.5", "true", "null", "[16, 16]", "[0, 0]", "[32, 64", '{"a": 1}',
                              '"s"', "abc", "", "1e400", "[]", "NaN"])
values = st.one_of(json_texts, st.text(max_size=4))
env_keys = st.sampled_from(["image_size", "ranking_k", "false_positive_penalty", "episode_length", "render_mode",
                            "1x", ""])  # an unknown key, root=<not a path>: KNOWN_FAILURES


@st.composite
def run_argv(draw: st.DrawFn, world: dict) -> list[str]:
    argv = ["run", draw(st.sampled_from(["pixel-nn", "seqslam", "random", "no-such-localizer", ""]))]
    env = draw(st.sampled_from([VPR_ID, VPR_ID, VPR_ID, "placebench/No-such-v0", "placebench/GardensPoint-v0"]))
    argv += ["--env", env]
    if env == VPR_ID:
        argv += ["--env-arg", world["root_arg"]]
    for key, value in draw(st.lists(st.tuples(env_keys, values), max_size=2)):
        argv += ["--env-arg", f"{key}={value}"]
    argv += ["--out", draw(st.sampled_from([fresh(world), str(world["base"] / "empty")]))]
    if draw(st.booleans()):
        argv += ["--protocol", draw(st.sampled_from(["full", "random-starts", "bogus"]))]
    if draw(st.booleans()):
        argv += ["--episodes", draw(st.sampled_from(["1", "2", "0", "-1", "x"]))]
    if draw(st.booleans()):
        argv += ["--seed", str(draw(st.integers(min_value=-3, max_value=2**64)))]
    if draw(st.booleans()):
        argv += ["--num-envs", draw(st.sampled_from(["1", "2", "0", "-1", "x"]))]
    if draw(st.booleans()):
        argv += ["--vectorization-mode", draw(st.sampled_from(["sync", "bogus"]))]
    return [*argv, "--no-progress"]


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_run_arguments_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(run_argv(world)))


@pytest.mark.xfail(strict=False, reason="issue 14 item 6 (run): --arg values that are not JSON become strings and "
                                        "localizer constructors raise TypeError/ValueError (--arg size=-1)")
@settings(max_examples=15, deadline=None, database=None, phases=[Phase.generate])  # xfail: no shrinking
@given(data=st.data())
def test_run_localizer_arguments_are_errors_not_crashes(world: dict, data: st.DataObject) -> None:
    argv = data.draw(run_argv(world))
    keys = st.sampled_from(["size", "sequence", "ds", "vmin", "seed", "bogus"])
    for key, value in data.draw(st.lists(st.tuples(keys, values), min_size=1, max_size=2)):
        argv[2:2] = ["--arg", f"{key}={value}"]
    outcome(argv)


# --- leaderboard -------------------------------------------------------------------------------------------
columns = st.sampled_from(["max_f1", "precision", "auprc", "recall_at_1_with_positive", "localizer", "bogus", ""])


@st.composite
def leaderboard_argv(draw: st.DrawFn, world: dict, plot: bool = False) -> list[str]:
    base = world["base"]
    runs = draw(st.lists(st.sampled_from(["runs", "runs/good", "corrupt", "afile", "empty", "missing"]), max_size=3))
    argv = ["leaderboard", *(str(base / r) for r in runs)]
    if draw(st.booleans()):
        argv += ["--format", draw(st.sampled_from(["markdown", "csv", "x"]))]
    if draw(st.booleans()):
        argv += ["--sort", draw(columns | st.text(max_size=3))]
    if draw(st.booleans()):
        argv += ["--metrics", ",".join(draw(st.lists(columns, max_size=3, unique=plot)))]  # see KNOWN_FAILURES
    if plot:  # a plot costs about a second: a test of its own with few examples
        argv += ["--plot", str(base / "plots" / f"{next(COUNTER)}.png")]
    if draw(st.booleans()):
        argv += ["--plot-metric", draw(columns)]
    if draw(st.booleans()):
        argv += ["--recall", draw(st.sampled_from(["standard", "paper", "x"]))]
    if draw(st.booleans()):
        argv += ["--output", str(base / "tables" / f"{next(COUNTER)}.md")]
    return argv


@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_leaderboard_arguments_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(leaderboard_argv(world)))


@settings(max_examples=4, deadline=None)
@given(data=st.data())
def test_leaderboard_plot_arguments_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(leaderboard_argv(world, plot=True)))


# --- data and localizers -----------------------------------------------------------------------------------
names = st.sampled_from(["synthetic", "gardens_point", "west_lake", "pittsburgh30k", "nope", ""]) | st.text(max_size=4)


@st.composite
def data_argv(draw: st.DrawFn, world: dict) -> list[str]:
    sub = draw(st.sampled_from(["list", "describe", "verify", "bogus"]))
    argv = ["data", sub]
    if sub == "list" and draw(st.booleans()):
        argv.append("--json")
    if sub in ("describe", "verify"):
        argv.append(draw(names))
    if sub == "verify":
        base = world["base"]
        if draw(st.integers(0, 4)):
            argv += ["--root", draw(st.sampled_from([str(base / "empty"), str(base / "afile"), str(base / "missing"),
                                                     str(world["vpr"]), ""]))]
        if draw(st.booleans()):
            argv += ["--part", draw(st.sampled_from(["day_left", "red", "test", "bogus", ""]) | st.text(max_size=3))]
        if draw(st.booleans()):
            argv.append("--no-decode")
        if draw(st.booleans()):
            argv.append("--all")
    return argv


@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_data_arguments_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(data_argv(world)))


@settings(max_examples=10, deadline=None)
@given(rest=st.lists(st.sampled_from(["list", "x", "--bogus", "-h"]), max_size=3))
def test_localizers_arguments_succeed_or_fail_in_plain_words(rest: list[str]) -> None:
    # (--describe imports every localizer, torch and timm included: seconds, and tested in baselines/test_plugins)
    outcome(["localizers", *rest])


# --- the inputs found failing today, each owned by another item of issue 14 --------------------------------
def _vpr(world: dict, *extra: str) -> list[str]:
    return ["--env", VPR_ID, "--env-arg", world["root_arg"], "--no-progress", *extra]


KNOWN_FAILURES = {
    # name: (issue item, what happens today, argv builder); each is bad input, so exit status 2 is expected
    "vprbench-without-root": ("item 6", "TypeError from gymnasium's env creator",
                              lambda w: ["run", "pixel-nn", "--env", VPR_ID, "--out", fresh(w)]),
    "dataset-root-not-a-path": ("item 6", "TypeError (root=1 reaches os.fspath)",
                                lambda w: ["run", "pixel-nn", "--env", "placebench/GardensPoint-v0", "--env-arg",
                                           "root=1", "--out", fresh(w)]),
    "vprbench-unknown-option": ("item 6", "TypeError: from_vprbench() got an unexpected keyword argument",
                                lambda w: ["run", "pixel-nn", *_vpr(w, "--env-arg", "bogus=1", "--out", fresh(w))]),
    "arg-size-minus-1": ("item 6", "TypeError in baselines/sanity.py",
                         lambda w: ["run", "pixel-nn", *_vpr(w, "--arg", "size=-1", "--out", fresh(w))]),
    "arg-not-json": ("item 6", "ValueError: the non-JSON value became a string",
                     lambda w: ["run", "pixel-nn", *_vpr(w, "--arg", "size=[32, 64", "--out", fresh(w))]),
    "env-cartpole": ("item 6", "TypeError: CartPoleEnv got an unexpected keyword argument 'protocol'",
                     lambda w: ["run", "random", "--env", "CartPole-v1", "--out", fresh(w)]),
    "oracle-env-not-an-id": ("item 6", "TypeError in baselines/sanity.py",
                             lambda w: ["run", "oracle", *_vpr(w, "--arg", "env=[16, 16]", "--out", fresh(w))]),
    "num-envs-0": ("item 6", "exit status 0",
                   lambda w: ["run", "random", *_vpr(w, "--num-envs", "0", "--out", fresh(w))]),
    "oracle-without-env-arg": ("item 7", "ValueError: oracle: pass exactly one of env=... or episode_data=...",
                               lambda w: ["run", "oracle", *_vpr(w, "--out", fresh(w))]),
    "out-is-a-file": ("item 1", "FileExistsError after the evaluation",
                      lambda w: ["run", "random", *_vpr(w, "--out", str(w["base"] / "afile"))]),
    "out-unwritable": ("item 1", "FileNotFoundError after the evaluation",
                       lambda w: ["run", "random", *_vpr(w, "--out", "/proc/placebench-x")]),
    "leaderboard-output-unwritable": ("item 9", "FileNotFoundError in placebench/atomic.py",
                                      lambda w: ["leaderboard", str(w["base"] / "runs"), "--output",
                                                 "/proc/placebench-x.md"]),
    "leaderboard-plot-under-a-file": ("item 9", "FileExistsError in placebench/atomic.py",
                                      lambda w: ["leaderboard", str(w["base"] / "runs"), "--plot",
                                                 str(w["base"] / "afile" / "pr.png")]),
    "leaderboard-plot-duplicate-metrics": ("item 9", "ValueError in placebench/plots.py (a duplicated column)",
                                           lambda w: ["leaderboard", str(w["base"] / "runs"), "--metrics",
                                                      "max_f1,max_f1", "--plot", fresh(w) + ".png"]),
}


@pytest.mark.parametrize("case", [
    pytest.param(name, marks=pytest.mark.xfail(strict=False, reason=f"issue 14 {item} (another branch): {today}"))
    for name, (item, today, _) in KNOWN_FAILURES.items()])
def test_known_bad_inputs_fail_in_plain_words(world: dict, case: str) -> None:
    assert outcome(KNOWN_FAILURES[case][2](world)) == 2


@pytest.mark.xfail(strict=False, reason="issue 14 item 6 (run): --out '' writes the report into the working folder")
def test_empty_out_is_refused(world: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert outcome(["run", "random", *_vpr(world, "--out", "")]) == 2
    assert not list(tmp_path.iterdir())
