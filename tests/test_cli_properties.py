"""Property tests (hypothesis) over the command line: ``placebench.cli.main.main(argv)`` with generated argv.

Every input either succeeds or fails as a PlacebenchError (issue 14, item 12). ``main`` turns any exception
into one ``placebench CMD: error: ...`` line, so "no other exception type escapes" is checked on what it
reports (:func:`outcome`): the command's own status (0, or 1 where ``data verify`` finds problems) with
nothing reported; argparse's usage errors (``SystemExit(2)``); status 2 for a
:class:`PlacebenchError`; status 1 only for :class:`EvaluationInterrupted` (a run that stopped) whose cause is
itself a PlacebenchError. A built-in localizer or environment that stops a run with a bare ``TypeError``
(status 1, "unexpected TypeError", or "oracle raised TypeError in build()") fails the test. The runs use a
six-image VPR-Bench tree, so an example costs a fifth of a second.

``PLACEBENCH_CLI_EXAMPLES=K`` multiplies every test's ``max_examples`` by K (a longer search, run by hand:
``PLACEBENCH_CLI_EXAMPLES=20 python -m pytest tests/test_cli_properties.py``).
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
import shutil
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

import placebench.cli.main as cli_main
from placebench import Answer, evaluate
from placebench.cli.main import main
from placebench.errors import EvaluationInterrupted, PlacebenchError

VPR_ID = "placebench/VPRBench-v0"
COUNTER = itertools.count()
SCALE = int(os.environ.get("PLACEBENCH_CLI_EXAMPLES", "1"))
UNWRITABLE = "/proc/placebench-x"


def examples(n: int) -> settings:
    return settings(max_examples=n * SCALE, deadline=None)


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
    """``main(argv)``'s exit status (argparse's ``SystemExit`` included), asserting that whatever error
    ``main`` reported is placebench's own (see the module docstring)."""
    reported: list[BaseException] = []
    real_report = cli_main.report_error

    def record(command: str, exc: BaseException, **kwargs: object) -> None:
        reported.append(exc)
        real_report(command, exc, **kwargs)  # type: ignore[arg-type]

    stderr = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(stderr), \
            mock.patch.object(cli_main, "report_error", record):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse: usage error (2) or --help/--version (0)
            assert exc.code in (0, 2), (argv, exc.code)
            return int(exc.code)
    assert isinstance(rc, int), (argv, rc)
    if not reported:  # the command's own status: 0, or 1 for "problems found" (data verify)
        assert rc in (0, 1), (argv, rc)
        return rc
    assert len(reported) == 1, (argv, rc, reported)
    exc = reported[0]
    assert isinstance(exc, PlacebenchError), (argv, stderr.getvalue())
    if isinstance(exc, EvaluationInterrupted):
        assert rc == 1 and isinstance(exc.cause, PlacebenchError), (argv, stderr.getvalue())
    else:
        assert rc == 2, (argv, rc, stderr.getvalue())
    return rc


class _StopsAtFrame:
    name = "stops"

    def __init__(self, frame: int) -> None:
        self.frame, self.seen = frame, 0

    def build(self, database: object) -> None:
        pass

    def localize(self, observation: object) -> Answer:
        self.seen += 1
        if self.seen > self.frame:
            raise RuntimeError("stopped on purpose")
        return Answer(0, 1.0)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path | str]:
    base = tmp_path_factory.mktemp("cli-properties")
    vpr = _vprbench_tree(base / "vpr")
    root_arg = f"root={json.dumps(str(vpr))}"
    good = base / "runs" / "good"
    assert outcome(["run", "pixel-nn", "--env", VPR_ID, "--env-arg", root_arg, "--out", str(good),
                    "--no-progress"]) == 0
    with pytest.raises(EvaluationInterrupted) as stopped:  # a partial report: a run stopped at its third frame
        evaluate(_StopsAtFrame(2), VPR_ID, root=str(vpr), progress=False)
    stopped.value.partial_report.save(base / "partial")
    shutil.copytree(good, base / "corrupt")
    (base / "corrupt" / "queries.csv").write_text("not, the, file\n")
    (base / "afile").write_text("x")
    (base / "empty").mkdir()
    return {"base": base, "vpr": vpr, "root_arg": root_arg}


def fresh(world: dict) -> str:
    return str(world["base"] / "out" / str(next(COUNTER)))


# --- run ---------------------------------------------------------------------------------------------------
# values are mostly well-formed JSON of the right kind (so that runs get past parsing, into the constructors,
# the environment and the evaluation), some malformed, now and then any text
json_texts = st.sampled_from(["1", "2", "8", "16", "0", "-1", "2.5", "true", "null", "[12, 16]", "[8, 8]", "[16, 16]",
                              "[0, 0]", "[1.0, 2.0]", "[32, 64", '{"a": 1}', '"s"', "abc", "", "1e400", "[]", "NaN",
                              '"placebench/VPRBench-v0"', "placebench/No-such-v0", "CartPole-v1",
                              '{"image_size": [12, 16]}', '"rgb_array"'])
values = st.one_of(json_texts, json_texts, json_texts, st.text(max_size=4))
env_keys = st.sampled_from(["image_size", "ranking_k", "false_positive_penalty", "episode_length", "render_mode",
                            "root", "bogus", "1x", ""])
LOCALIZER_KEYS = {  # each localizer's constructor arguments (plus one it does not take)
    "pixel-nn": ["size", "patch", "ranking_k"],
    "random": ["seed", "abstain_rate", "ranking_k"],
    "oracle": ["env", "env_kwargs", "episode_data", "ranking_k"],
    "seqslam": ["width", "height", "patch", "sequence_length", "velocities", "contrast_window",
                "uniqueness_window", "min_uniqueness", "num_candidates"],
}


@st.composite
def run_argv(draw: st.DrawFn, world: dict) -> list[str]:
    localizer = draw(st.sampled_from([*LOCALIZER_KEYS, *LOCALIZER_KEYS, "no-such-localizer", ""]))
    argv = ["run", localizer]
    env = draw(st.sampled_from([VPR_ID] * 5 + ["placebench/No-such-v0", "placebench/GardensPoint-v0",
                                               "CartPole-v1"]))
    argv += ["--env", env]
    if env == VPR_ID and draw(st.integers(0, 5)):  # VPR-Bench without its root now and then
        argv += ["--env-arg", world["root_arg"]]
    for key, value in draw(st.lists(st.tuples(env_keys, values), max_size=2)):
        argv += ["--env-arg", f"{key}={value}"]
    keys = st.sampled_from([*LOCALIZER_KEYS.get(localizer, []), "bogus"])
    for key, value in draw(st.lists(st.tuples(keys, values), max_size=2)):
        argv += ["--arg", f"{key}={value}"]
    base = world["base"]
    argv += ["--out", draw(st.sampled_from([fresh(world)] * 4 + [str(base / "empty"), str(base / "afile"),
                                                                str(base / "afile" / "sub"), UNWRITABLE, ""]))]
    if draw(st.booleans()):
        argv += ["--protocol", draw(st.sampled_from(["full", "random-starts", "random-starts", "bogus"]))]
    if draw(st.booleans()):
        argv += ["--episodes", draw(st.sampled_from(["1", "2", "3", "0", "x"]))]
    if draw(st.booleans()):
        argv += ["--seed", str(draw(st.integers(min_value=-3, max_value=2**64)))]
    if draw(st.booleans()):
        argv += ["--num-envs", draw(st.sampled_from(["1", "2", "2", "0", "x"]))]
    if draw(st.booleans()):
        argv += ["--vectorization-mode", draw(st.sampled_from(["sync", "bogus"]))]
    if draw(st.integers(0, 5)) == 0:
        argv.append("--sealed")
    return [*argv, "--no-progress"]


@st.composite
def deep_run_argv(draw: st.DrawFn, world: dict) -> list[str]:
    """A run that gets past the command line: a known localizer given arguments it takes, VPR-Bench with its
    root, a fresh --out, valid options; only the argument values and environment keywords are drawn."""
    localizer = draw(st.sampled_from(sorted(LOCALIZER_KEYS)))
    argv = ["run", localizer, "--env", VPR_ID, "--env-arg", world["root_arg"], "--out", fresh(world)]
    for key, value in draw(st.lists(st.tuples(st.sampled_from(LOCALIZER_KEYS[localizer]), json_texts),
                                    max_size=2, unique_by=lambda kv: kv[0])):
        argv += ["--arg", f"{key}={value}"]
    env_keys = st.sampled_from(["image_size", "ranking_k", "false_positive_penalty", "episode_length"])
    for key, value in draw(st.lists(st.tuples(env_keys, json_texts), max_size=1)):
        argv += ["--env-arg", f"{key}={value}"]
    argv += ["--protocol", draw(st.sampled_from(["full", "random-starts"])),
             "--episodes", draw(st.sampled_from(["1", "2"])), "--num-envs", draw(st.sampled_from(["1", "1", "2"])),
             "--seed", str(draw(st.integers(0, 2**32)))]
    return [*argv, "--no-progress"]


@examples(40)
@given(data=st.data())
def test_run_arguments_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(run_argv(world)))


@examples(30)
@given(data=st.data())
def test_runs_past_the_command_line_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(deep_run_argv(world)))


# --- leaderboard -------------------------------------------------------------------------------------------
columns = st.sampled_from(["max_f1", "precision", "auprc", "recall_at_1_with_positive", "n_queries", "localizer",
                           "bogus", ""])


@st.composite
def leaderboard_argv(draw: st.DrawFn, world: dict, plot: bool = False) -> list[str]:
    base = world["base"]
    runs = draw(st.lists(st.sampled_from(["runs", "runs/good", "partial", "corrupt", "afile", "empty", "missing"]),
                         max_size=3))
    argv = ["leaderboard", *(str(base / r) for r in runs)]
    if draw(st.booleans()):
        argv += ["--format", draw(st.sampled_from(["markdown", "csv", "x"]))]
    if draw(st.booleans()):
        argv += ["--sort", draw(columns | st.text(max_size=3))]
    if draw(st.booleans()):
        argv += ["--metrics", ",".join(draw(st.lists(columns, max_size=3)))]
    if plot:  # a plot costs about a second: a test of its own with few examples
        argv += ["--plot", draw(st.sampled_from([str(base / "plots" / f"{next(COUNTER)}.png"),
                                                 str(base / "afile" / "pr.png"), UNWRITABLE + ".png"]))]
    if draw(st.booleans()):
        argv += ["--plot-metric", draw(columns)]
    if draw(st.booleans()):
        argv += ["--recall", draw(st.sampled_from(["standard", "paper", "x"]))]
    if draw(st.booleans()):
        argv += ["--output", draw(st.sampled_from([str(base / "tables" / f"{next(COUNTER)}.md"),
                                                   str(base / "afile" / "t.md"), UNWRITABLE + ".md",
                                                   str(base / "empty")]))]
    if draw(st.booleans()):
        argv.append(draw(st.sampled_from(["--skip-invalid", "--include-incomplete"])))
    return argv


@examples(30)
@given(data=st.data())
def test_leaderboard_arguments_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(leaderboard_argv(world)))


@examples(5)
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


@examples(40)
@given(data=st.data())
def test_data_arguments_succeed_or_fail_in_plain_words(world: dict, data: st.DataObject) -> None:
    outcome(data.draw(data_argv(world)))


@examples(10)
@given(rest=st.lists(st.sampled_from(["list", "x", "--bogus", "-h"]), max_size=3))
def test_localizers_arguments_succeed_or_fail_in_plain_words(rest: list[str]) -> None:
    # (--describe imports every localizer, torch and timm included: seconds, and tested in baselines/test_plugins)
    outcome(["localizers", *rest])


# --- inputs that once escaped (issue 14 items 1, 6, 7, 9, 12), kept as examples -----------------------------
def _vpr(world: dict, *extra: str) -> list[str]:
    return ["--env", VPR_ID, "--env-arg", world["root_arg"], "--no-progress", *extra]


BAD_INPUTS = {
    # name: (what escaped before, argv builder); each is bad input: exit status 2
    "vprbench-without-root": ("TypeError from gymnasium's env creator",
                              lambda w: ["run", "pixel-nn", "--env", VPR_ID, "--out", fresh(w)]),
    "dataset-root-not-a-path": ("TypeError (root=1 reaches os.fspath)",
                                lambda w: ["run", "pixel-nn", "--env", "placebench/GardensPoint-v0", "--env-arg",
                                           "root=1", "--out", fresh(w)]),
    "vprbench-unknown-option": ("TypeError: from_vprbench() got an unexpected keyword argument",
                                lambda w: ["run", "pixel-nn", *_vpr(w, "--env-arg", "bogus=1", "--out", fresh(w))]),
    "arg-size-minus-1": ("TypeError in baselines/sanity.py",
                         lambda w: ["run", "pixel-nn", *_vpr(w, "--arg", "size=-1", "--out", fresh(w))]),
    "arg-not-json": ("ValueError: the non-JSON value became a string",
                     lambda w: ["run", "pixel-nn", *_vpr(w, "--arg", "size=[32, 64", "--out", fresh(w))]),
    "env-cartpole": ("TypeError: CartPoleEnv got an unexpected keyword argument 'protocol'",
                     lambda w: ["run", "random", "--env", "CartPole-v1", "--out", fresh(w)]),
    "oracle-env-not-an-id": ("TypeError in build() (exit status 1)",
                             lambda w: ["run", "oracle", *_vpr(w, "--arg", "env=[16, 16]", "--out", fresh(w))]),
    "oracle-env-unknown-id": ("gymnasium NameNotFound in build() (exit status 1)",
                              lambda w: ["run", "oracle", *_vpr(w, "--arg", "env=placebench/No-such-v0",
                                                                "--out", fresh(w))]),
    "random-ranking-k-0": ("IndexError at episode 0, frame 0 (exit status 1)",
                           lambda w: ["run", "random", *_vpr(w, "--arg", "ranking_k=0", "--out", fresh(w))]),
    "arg-overflows-to-inf": ("read as infinity; after the whole run, 'ValueError: Out of range float values are "
                             "not JSON compliant' saving the report (exit status 1, nothing kept)",
                             lambda w: ["run", "seqslam", *_vpr(w, "--arg", "min_uniqueness=1e400",
                                                                "--out", fresh(w))]),
    "num-envs-0": ("exit status 0",
                   lambda w: ["run", "random", *_vpr(w, "--num-envs", "0", "--out", fresh(w))]),
    "out-is-a-file": ("FileExistsError after the evaluation",
                      lambda w: ["run", "random", *_vpr(w, "--out", str(w["base"] / "afile"))]),
    "out-unwritable": ("FileNotFoundError after the evaluation",
                       lambda w: ["run", "random", *_vpr(w, "--out", UNWRITABLE)]),
    "leaderboard-output-unwritable": ("FileNotFoundError in placebench/atomic.py",
                                      lambda w: ["leaderboard", str(w["base"] / "runs"), "--output",
                                                 UNWRITABLE + ".md"]),
    "leaderboard-plot-under-a-file": ("FileExistsError in placebench/atomic.py",
                                      lambda w: ["leaderboard", str(w["base"] / "runs"), "--plot",
                                                 str(w["base"] / "afile" / "pr.png")]),
    "leaderboard-plot-duplicate-metrics": ("ValueError in placebench/plots.py (a duplicated column)",
                                           lambda w: ["leaderboard", str(w["base"] / "runs"), "--metrics",
                                                      "max_f1,max_f1", "--plot", fresh(w) + ".png"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_inputs_fail_in_plain_words(world: dict, case: str) -> None:
    assert outcome(BAD_INPUTS[case][1](world)) == 2


def test_oracle_on_a_foreign_environment_stops_the_run_in_plain_words(world: dict) -> None:
    # known only once the environment is made (at build): a stopped run (1) with a typed cause, not an
    # AttributeError ("'CartPoleEnv' object has no attribute 'episode_data'") as before
    assert outcome(["run", "oracle", *_vpr(world, "--arg", "env=CartPole-v1", "--out", fresh(world))]) == 1


def test_oracle_without_env_arg_runs_on_the_run_environment(world: dict) -> None:
    # issue 14 item 7: it used to fail with "oracle: pass exactly one of env=... or episode_data=..."
    assert outcome(["run", "oracle", *_vpr(world, "--out", fresh(world))]) == 0


def test_empty_out_is_refused(world: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # it used to write the report into the working folder
    assert outcome(["run", "random", *_vpr(world, "--out", "")]) == 2
    assert not list(tmp_path.iterdir())
