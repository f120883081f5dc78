"""placebench.evaluate: scoring, protocols, vector envs, metadata, and the sanity localizers through it."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest

from placebench import Answer, Localizer, evaluate, make_env
from placebench.errors import (
    EnvConfigError,
    EvaluationCancelled,
    EvaluationInterrupted,
    LocalizerError,
    UnknownNameError,
)


class StepCounter(Localizer):
    """Cheats on frame-aligned data: answers "database index = my step count"."""

    name = "step-counter"

    def build(self, database):
        self.n = len(database)

    def reset(self):
        self.t = 0

    def localize(self, observation):
        self.t += 1
        return Answer(min(self.t - 1, self.n - 1), 1.0)


class Abstainer(Localizer):
    name = "always-abstain"

    def build(self, database):
        pass

    def localize(self, observation):
        return Answer.abstain()


class Oracle(Localizer):
    """Knows the episode data; finds the frame by exact pixels (like baselines.sanity's oracle)."""

    name = "test-oracle"

    def __init__(self, data):
        self.keys = {data.query[i].tobytes(): data.ground_truth.positives(i) for i in range(len(data.query))}

    def build(self, database):
        pass

    def localize(self, observation):
        pos = self.keys[observation["image"].tobytes()]
        return Answer(int(pos[0]), 1.0, ranking=pos) if pos.size else Answer.abstain()


def test_oracle_scores_perfectly_and_report_is_complete(episode_factory):
    data = episode_factory(30, unmatched=4)
    report = evaluate(Oracle(data), make_env(data), progress=False)
    s = report.summary
    assert s["precision"] == 1.0 and s["recall"] == 1.0 and s["recall_paper"] == 1.0 and s["auprc"] == 1.0
    assert (s["tp"], s["fp"], s["fn"], s["tn"]) == (26, 0, 0, 4)
    assert len(report) == 30 and report.queries["query"].tolist() == list(range(30))
    md = report.metadata
    assert md["protocol"]["name"] == "full" and md["protocol"]["episodes"] == 1
    assert md["dataset"]["fingerprint"] == data.fingerprint()
    assert md["localizer"]["name"] == "test-oracle"
    assert md["timings"]["build_s"] >= 0 and md["timings"]["step_latency_ms"]["n"] == 30
    assert md["ground_truth"]["tolerance"] == 1
    assert report.tolerance == 1
    # the centres are recorded: this oracle answers the first positive, centre - 1, except for query 0
    assert report.recompute(tolerance=0).summary["precision"] == pytest.approx(1 / 26)
    assert report.recompute(tolerance=3).summary["precision"] == 1.0


def test_always_abstain_makes_no_prediction_and_no_crash(episode):
    report = evaluate(Abstainer(), make_env(episode), progress=False)
    s = report.summary
    assert s["n_answered"] == 0 and s["tp"] == 0 and s["fp"] == 0 and s["fn"] == 30
    assert s["precision"] == 0.0 and s["recall"] == 0.0 and s["auprc"] == 0.0


def test_step_counter_perfect_under_full_near_chance_under_random_starts(episode_factory):
    data = episode_factory(200, tolerance=2)
    full = evaluate(StepCounter(), make_env(data), protocol="full", progress=False)
    assert full.summary["precision"] == 1.0 and full.summary["recall"] == 1.0
    rs = evaluate(StepCounter(), make_env(data, protocol="random-starts", episode_length=20),
                  protocol="random-starts", episodes=20, reset_seed=0, progress=False)
    assert len(rs) == 400
    assert rs.summary["precision"] < 0.1  # chance: (tolerance + 1) / 181 starts ~ 1.7 %
    assert rs.metadata["protocol"] == {"name": "random-starts", "episodes": 20, "episode_length": 20, "reset_seed": 0,
                                       "num_envs": 1, "frame_aligned": True}


def test_same_seed_same_report(episode_factory):
    data = episode_factory(40)

    def run(seed):
        env = make_env(data, protocol="random-starts", episode_length=5)
        return evaluate(StepCounter(), env, protocol="random-starts", episodes=4, reset_seed=seed, progress=False)

    a, b, c = run(1), run(1), run(2)
    cols = ["episode", "step", "query", "answer", "outcome"]
    assert a.queries[cols].equals(b.queries[cols])
    assert not a.queries["query"].equals(c.queries["query"])


def test_protocol_mismatch_and_bad_arguments(episode):
    env = make_env(episode)
    with pytest.raises(EnvConfigError, match="protocol"):
        evaluate(StepCounter(), env, protocol="random-starts", progress=False)
    with pytest.raises(EnvConfigError, match="unknown protocol"):
        evaluate(StepCounter(), env, protocol="shuffled", progress=False)
    with pytest.raises(EnvConfigError, match="episodes"):
        evaluate(StepCounter(), env, episodes=0, progress=False)
    with pytest.raises(EnvConfigError, match="only be given with an env id"):
        evaluate(StepCounter(), env, image_size=(8, 8), progress=False)


def test_unknown_env_id_lists_the_known_ones():
    with pytest.raises(UnknownNameError) as err:
        evaluate(StepCounter(), "placebench/Nowhere-v0", progress=False)
    msg = str(err.value)
    assert "placebench/Nowhere-v0" in msg and "placebench/Synthetic-v0" in msg and "placebench/GardensPoint-v0" in msg


class BadAnswers(Localizer):
    name = "bad"

    def __init__(self, answer):
        self.answer = answer

    def build(self, database):
        pass

    def localize(self, observation):
        return self.answer


@pytest.mark.parametrize(("answer", "error", "needle"), [
    (Answer(99, 1.0), "InvalidActionError", "out of range"),
    (Answer(1, float("nan")), "InvalidActionError", "finite"),
    (Answer(1, 1.0, scenes=["moon"]), "LocalizerError", "not a scene class"),
    ((1, 1.0), "LocalizerError", "expected a placebench.Answer"),
    (Answer(1, 1.0, ranking=[0.5]), "LocalizerError", "ranking"),
    # issue 21, item 7: range checked before any cast (2**64-1 must not become -1 padding)
    (Answer(1, 1.0, ranking=np.array([0, 2**64 - 1], dtype=np.uint64)), "InvalidActionError",
     r"Answer\.ranking\[1\] = 18446744073709551615 is out of range"),
    (Answer(1, 1.0, ranking=np.array([2**63], dtype=np.uint64)), "InvalidActionError", "out of range"),
    (Answer(1, 1.0, scenes=[np.uint64(2**64 - 1)]), "InvalidActionError", r"Answer\.scenes\[0\] = 1844"),
    (Answer(1, 1.0, scenes=[2**70]), "InvalidActionError", "out of range"),
])
def test_bad_answers_fail_loudly(episode, answer, error, needle):
    with pytest.raises(EvaluationInterrupted, match=needle) as err:
        evaluate(BadAnswers(answer), make_env(episode), progress=False)
    assert type(err.value.cause).__name__ == error and err.value.cause is err.value.__cause__
    assert str(err.value).startswith(f"bad's answer at episode 0, frame 0 was refused ({error}): ")
    assert err.value.phase == "answer" and err.value.partial_report is None  # nothing scored before frame 0


def test_scene_guesses_by_name_are_scored(episode):
    class Scenes(Abstainer):
        def localize(self, observation):
            return Answer(None, 0.0, scenes=["corridor", 1])

    report = evaluate(Scenes(), make_env(episode), progress=False)
    # labels cycle over 4 classes: query i has class i % 4; guesses [0, 1] hit classes 0 and 1
    assert report.summary["scene_precision_at_1"] == pytest.approx(8 / 30)
    assert report.summary["scene_precision_at_3"] == pytest.approx(16 / 30)  # 8 of class 0 + 8 of class 1
    assert report.metadata["scene_classes"] == list(episode.scene_classes)


def _register_tiny(data, env_id="placebench-test/Tiny-v0"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gymnasium.register(env_id, entry_point=lambda **kw: make_env(data, **kw))
    return env_id


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_runner_never_scores_the_autoreset_step(episode_factory, mode):
    data = episode_factory(24)
    env_id = _register_tiny(data)
    try:
        kwargs = dict(protocol="random-starts", episodes=5, reset_seed=3, progress=False, episode_length=6)
        vec = evaluate(Oracle(data), env_id, num_envs=2, vectorization_mode=mode, **kwargs)
        single = evaluate(Oracle(data), env_id, **kwargs)
    finally:
        del gymnasium.registry[env_id]
    assert len(vec) == 5 * 6 and vec.queries["episode"].nunique() == 5
    for _, ep in vec.queries.groupby("episode"):
        q = ep.sort_values("step")["query"].to_numpy()
        assert ep["step"].tolist() == sorted(ep["step"]) == list(range(6))
        assert np.array_equal(np.diff(q), np.ones(5))  # one contiguous sub-sequence per episode
    assert vec.summary["precision"] == 1.0 and vec.summary["tp"] == 30  # no ignored autoreset action scored
    assert single.summary["tp"] == 30
    assert vec.metadata["protocol"]["num_envs"] == 2


def test_vector_sub_envs_keep_their_own_localizer_state(episode_factory):
    data = episode_factory(30)
    env_id = _register_tiny(data)
    try:
        report = evaluate(StepCounter(), env_id, num_envs=3, episodes=3, progress=False)
    finally:
        del gymnasium.registry[env_id]
    assert report.summary["precision"] == 1.0 and len(report) == 90  # each stream counts its own steps


def test_localizer_sees_only_observations_never_the_env(episode):
    seen = []

    class Spy(Abstainer):
        def build(self, database):
            seen.append(("build", type(database).__name__, len(database)))

        def localize(self, observation):
            seen.append(("obs", tuple(sorted(observation))))
            return super().localize(observation)

    evaluate(Spy(), make_env(episode), progress=False)
    assert seen[0] == ("build", "Traverse", 30)
    assert {s for s in seen[1:]} == {("obs", ("image",))} and len(seen) == 31


def test_evaluate_default_env_is_the_synthetic_route():
    report = evaluate(Abstainer(), num_frames=12, image_size=(24, 32), progress=False)
    assert report.metadata["env"]["id"] == "placebench/Synthetic-v0" and len(report) > 0


def test_bad_localizer_objects(episode):
    class NoLocalize:
        name = "x"

        def build(self, database):
            pass

    with pytest.raises(LocalizerError, match="no localize"):
        evaluate(NoLocalize(), make_env(episode), progress=False)
    with pytest.raises(LocalizerError, match="Answer"):
        evaluate(BadAnswers("nowhere"), make_env(episode), progress=False)


# --- issue 14: a run that stops early keeps its frames; bad input fails in plain words ----------------------
class FailsAt(StepCounter):
    """A step counter that raises ``error`` at frame ``at`` of episode ``episode``."""

    name = "fails-at"

    def __init__(self, episode, at, error):
        self.episode, self.at, self.error, self.k = episode, at, error, -1

    def reset(self):
        super().reset()
        self.k += 1

    def localize(self, observation):
        if (self.k, self.t) == (self.episode, self.at):
            raise self.error
        return super().localize(observation)


@pytest.mark.parametrize(("num_envs", "stopped", "scored"), [
    (1, 1, {0: 4, 1: 2}),  # the localizer's second episode is episode 1
    (2, 2, {0: 4, 1: 4, 2: 2}),  # stream 0 runs episodes 0 and 2 (its second), stream 1 episode 1
])
def test_a_localizer_error_keeps_the_frames_scored(episode_factory, num_envs, stopped, scored):
    data = episode_factory(24)
    env_id = _register_tiny(data)
    try:
        with pytest.raises(EvaluationInterrupted) as err:
            evaluate(FailsAt(1, 2, ValueError("boom")), env_id, protocol="random-starts", episode_length=4,
                     episodes=3, num_envs=num_envs, progress=False)
    finally:
        del gymnasium.registry[env_id]
    exc = err.value
    assert str(exc) == f"fails-at raised ValueError at episode {stopped}, frame 2: boom"
    assert isinstance(exc.cause, ValueError) and exc.__cause__ is exc.cause
    assert (exc.phase, exc.episode, exc.frame, exc.localizer) == ("localize", stopped, 2, "fails-at")
    partial = exc.partial_report
    assert not partial.complete and partial.metadata["complete"] is False
    assert partial.metadata["incomplete"]["frame"] == 2 and partial.metadata["incomplete"]["episode"] == stopped
    assert partial.queries.groupby("episode").size().to_dict() == scored


def test_sys_exit_and_ctrl_c_inside_localize(episode):
    with pytest.raises(EvaluationInterrupted, match=r"raised SystemExit at episode 0, frame 3: sys.exit\(2\)"):
        evaluate(FailsAt(0, 3, SystemExit(2)), make_env(episode), progress=False)
    with pytest.raises(EvaluationCancelled) as err:
        evaluate(FailsAt(0, 3, KeyboardInterrupt()), make_env(episode), progress=False)
    assert isinstance(err.value, KeyboardInterrupt) and not isinstance(err.value, Exception)
    assert str(err.value) == "interrupted (Ctrl-C) at episode 0, frame 3" and len(err.value.partial_report) == 3


def test_a_complete_report_says_so(episode):
    report = evaluate(StepCounter(), make_env(episode), progress=False)
    assert report.complete and report.metadata["complete"] is True and "incomplete" not in report.metadata


def test_bad_seed_and_num_envs_are_config_errors(episode):
    with pytest.raises(EnvConfigError, match="reset_seed must be an integer >= 0, got -1"):
        evaluate(StepCounter(), make_env(episode), reset_seed=-1, progress=False)
    with pytest.raises(EnvConfigError, match="num_envs must be an integer >= 1, got 0"):
        evaluate(StepCounter(), "placebench/Synthetic-v0", num_envs=0, progress=False)


def test_environment_constructor_errors_name_the_env_and_kwargs():
    with pytest.raises(EnvConfigError, match=r"image_size must be \(H, W\), two integers, got int 16"):
        evaluate(StepCounter(), "placebench/Synthetic-v0", image_size=16, progress=False)
    with pytest.raises(EnvConfigError, match=r"environment 'CartPole-v1' could not be made with kwargs .*TypeError: "
                                             r".*is it a placebench environment"):
        evaluate(StepCounter(), "CartPole-v1", progress=False)


def test_bad_reset_options_and_seed_are_config_errors(episode):
    env = make_env(episode)
    with pytest.raises(EnvConfigError, match="reset options must be a dict"):
        env.reset(options=[1, 2])
    with pytest.raises(EnvConfigError, match="reset seed must be None or an integer >= 0"):
        env.reset(seed=-1)


def test_tqdm_disable_silences_the_progress_bar(episode, capsys, monkeypatch):
    """Issue 14 (10): tqdm ignores TQDM_DISABLE when disable= is passed explicitly (and before 4.66)."""
    evaluate(StepCounter(), make_env(episode), progress=True)
    assert "frame" in capsys.readouterr().err  # the bar is drawn on stderr
    monkeypatch.setenv("TQDM_DISABLE", "1")
    evaluate(StepCounter(), make_env(episode), progress=True)
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("TQDM_DISABLE", "0")
    evaluate(StepCounter(), make_env(episode), progress=True)
    assert "frame" in capsys.readouterr().err


class TimedParts(Localizer):
    """Reports made-up part timings (seconds) and thread settings through the optional protocol."""

    name = "timed-parts"

    def build(self, database):
        self.t = 0

    def localize(self, observation):
        self.t += 1
        return Answer(0, 1.0)

    def last_timings(self):
        return {"network": 0.001 * self.t, "search": 0.002}

    def thread_settings(self):
        return {"policy": "test", "network": 1}


def test_reports_record_the_localizers_part_timings_and_the_thread_pools(episode):
    report = evaluate(TimedParts(), make_env(episode), progress=False)
    md = report.metadata
    steps = md["timings"]["steps_ms"]
    n = len(report)
    assert set(steps) == {"network", "search"}
    assert steps["network"]["p50"] == pytest.approx(np.percentile(np.arange(1, n + 1), 50))
    assert steps["network"]["p90"] == pytest.approx(np.percentile(np.arange(1, n + 1), 90))
    assert steps["search"]["p50"] == pytest.approx(2.0) and steps["search"]["n"] == n
    assert md["threads"]["localizer"] == {"policy": "test", "network": 1}
    assert md["threads"]["cores"] >= 1 and isinstance(md["threads"]["pools"], list)
    plain = evaluate(StepCounter(), make_env(episode), progress=False).metadata
    assert "steps_ms" not in plain["timings"] and "localizer" not in plain["threads"]


def test_bad_part_timings_are_a_localizer_error(episode):
    class Bad(TimedParts):
        def last_timings(self):
            return {"network": "fast"}

    with pytest.raises(LocalizerError, match="last_timings"):
        evaluate(Bad(), make_env(episode), progress=False)
