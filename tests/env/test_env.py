"""PlaceRecognitionEnv: spaces, Gymnasium API conformance, actions, protocols, determinism, causality."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import placebench
from placebench import EpisodeData, GroundTruth, make_env
from placebench.errors import EnvConfigError, EnvStateError, InvalidActionError

pytestmark = pytest.mark.filterwarnings("ignore:.*Box action space.*:UserWarning",
                                        "ignore:.*symmetric and normalized.*:UserWarning",
                                        "ignore:.*Not able to test alternative render modes.*:UserWarning")


def test_spaces_are_exactly_the_documented_ones(episode):
    env = make_env(episode, ranking_k=7)
    assert env.observation_space == spaces.Dict({"image": spaces.Box(0, 255, (12, 16, 3), np.uint8)})
    n_db = len(episode.database)
    a = env.action_space
    assert set(a.spaces) == {"match", "confidence", "ranking", "scenes", "candidate"}
    assert a["match"] == spaces.Discrete(n_db + 1, start=-1)
    assert a["candidate"] == spaces.Discrete(n_db + 1, start=-1)
    assert a["confidence"] == spaces.Box(-np.inf, np.inf, (), np.float64)
    assert a["ranking"] == spaces.Box(-1, n_db - 1, (7,), np.int64)
    assert a["scenes"] == spaces.Box(-1, len(episode.scene_classes) - 1, (5,), np.int64)
    obs, _info = env.reset(seed=0)
    assert set(obs) == {"image"} and obs["image"].dtype == np.uint8 and obs["image"].shape == (12, 16, 3)
    assert env.observation_space.contains(obs)


def test_check_env_passes(episode_factory):
    for kwargs in ({}, {"protocol": "random-starts", "episode_length": 5}, {"render_mode": "rgb_array"}):
        check_env(make_env(episode_factory(20, unmatched=2), **kwargs), skip_render_check=False)


def test_image_size_resizes_query_and_database(episode):
    env = make_env(episode, image_size=(20, 24))
    obs, info = env.reset(seed=0)
    assert obs["image"].shape == (20, 24, 3)
    assert info["database"][3].shape == (20, 24, 3)
    assert info["database"] is env.unwrapped.database
    assert episode.database.image_size is None  # the episode data is not touched


def test_plain_int_and_match_only_dict_are_accepted(episode):
    env = make_env(episode)
    env.reset(seed=0)
    _, r0, _, _, i0 = env.step(0)
    _, r1, _, _, i1 = env.step({"match": np.int64(1)})
    _, r2, _, _, i2 = env.step({"match": -1})
    _, r3, _, _, i3 = env.step(np.array(10))
    assert (r0, r1, r2, r3) == (1.0, 1.0, 0.0, -1.0)
    assert [i["outcome"] for i in (i0, i1, i2, i3)] == ["TP", "TP", "FN", "FP"]
    assert i0["confidence"] == 0.0 and i2["error_frames"] == -1 and i3["error_frames"] == 7


def test_reward_uses_false_positive_penalty(episode):
    env = make_env(episode, false_positive_penalty=2.5)
    env.reset(seed=0)
    assert env.step(20)[1] == -2.5


@pytest.mark.parametrize(("action", "needle"), [
    (30, "out of range"),
    (-2, "out of range"),
    ({"match": 30}, "out of range"),
    (1.0, "must be an integer"),
    (True, "must be an integer"),
    ("3", "must be an integer"),
    (None, "must be an integer"),
    ({"match": 1, "where": 3}, "unknown action key"),
    ({"confidence": 1.0}, "no 'match' key"),
    ({"match": 1, "confidence": float("nan")}, "finite or +inf"),
    ({"match": 1, "confidence": -np.inf}, "finite or +inf"),
    ({"match": 1, "confidence": "high"}, "one real number"),
    ({"match": 1, "ranking": [1, 30]}, "out of range"),
    ({"match": 1, "ranking": [[1, 2]]}, "1-D sequence"),
    ({"match": 1, "ranking": list(range(21))}, "at most 20"),
    ({"match": 1, "ranking": [1.5]}, "1-D sequence of integers"),
    ({"match": 1, "scenes": [4]}, "out of range"),
    ({"match": 1, "scenes": "park"}, "sequence of integer indices"),
])
def test_bad_actions_raise_clear_errors(episode, action, needle):
    env = make_env(episode)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError, match=needle.replace("+", r"\+")):
        env.step(action)
    env.step(0)  # a rejected action does not advance or break the episode
    assert env.unwrapped._t == 1


def test_step_before_reset_and_after_termination_raise(episode_factory):
    env = make_env(episode_factory(5))
    with pytest.raises(EnvStateError, match="before reset"):
        env.step(0)
    env.reset(seed=0)
    for t in range(5):
        _, _, terminated, truncated, _info = env.step(t)
    assert terminated and not truncated
    with pytest.raises(EnvStateError, match="after the episode terminated"):
        env.step(0)
    env.reset()
    env.step(0)  # a reset revives it


def test_final_info_holds_the_episode_summary(episode_factory):
    env = make_env(episode_factory(10, unmatched=2))
    env.reset(seed=0)
    infos = [env.step({"match": t if t < 8 else -1, "confidence": 1.0, "ranking": [t, 0]})[4] for t in range(10)]
    assert all("episode" not in i for i in infos[:-1])
    s = infos[-1]["episode"]
    assert (s["tp"], s["fp"], s["fn"], s["tn"]) == (8, 0, 0, 2)
    assert s["precision"] == 1.0 and s["recall"] == 1.0 and s["start"] == 0 and s["length"] == 10
    assert s["recall_at_1_with_positive"] == 1.0
    assert [i["outcome"] for i in infos[-2:]] == ["TN", "TN"] and infos[-1]["positives"] == ()


def test_step_info_reveals_ground_truth_only_after_the_answer(episode):
    env = make_env(episode)
    _obs, info = env.reset(seed=0)
    assert set(info) == {"database", "n_db", "episode_length", "protocol", "scene_classes", "sequential",
                         "frame_aligned"}
    _, _, _, _, step = env.step(3)
    assert step["query_index"] == 0 and step["positives"] == (0, 1) and step["centre"] == 0
    assert step["outcome"] == "FP" and step["error_frames"] == 3
    assert step["error_m"] == pytest.approx(np.hypot(3 * 5.0 - 1.0, 1.0))
    assert step["scene_labels"] == (0,)


def test_same_seed_same_episode(episode_factory):
    data = episode_factory(40)

    def run(seed):
        env = make_env(data, protocol="random-starts", episode_length=6)
        frames, queries = [], []
        for k in range(3):
            obs, _ = env.reset(seed=seed if k == 0 else None)
            for t in range(6):
                frames.append(obs["image"])
                obs, _, _, _, info = env.step(t)
                queries.append(info["query_index"])
        return np.stack(frames), queries

    a, qa = run(7)
    b, qb = run(7)
    _c, qc = run(8)
    assert np.array_equal(a, b) and qa == qb
    assert qa != qc
    starts = {qa[0], qa[6], qa[12]}
    assert len(starts) > 1  # the start is drawn per reset, not fixed


def test_reset_options_start_and_length(episode_factory):
    env = make_env(episode_factory(20))
    env.reset(options={"start": 5, "length": 3})
    q = [env.step(0)[4]["query_index"] for _ in range(3)]
    assert q == [5, 6, 7] and env.unwrapped._t == 3
    _, info = env.reset(options={"start": 18})
    assert info["episode_length"] == 2
    _, info = env.reset(seed=1, options={"length": 4})
    assert info["episode_length"] == 4
    for bad, needle in (({"start": 20}, "out of range"), ({"start": 15, "length": 10}, "past the end"),
                        ({"length": 0}, "out of range"), ({"offset": 2}, "unknown reset option"),
                        ({"start": 1.5}, "must be an integer")):
        with pytest.raises(EnvConfigError, match=needle):
            env.reset(options=bad)


def test_bad_constructor_arguments(episode):
    for kwargs, needle in (({"protocol": "shuffle"}, "unknown protocol"), ({"render_mode": "human"}, "render_mode"),
                           ({"false_positive_penalty": -1}, "false_positive_penalty"),
                           ({"ranking_k": 0}, "ranking_k"), ({"episode_length": 31}, "episode_length"),
                           ({"image_size": (0, 3)}, "image_size")):
        with pytest.raises(EnvConfigError, match=needle):
            make_env(episode, **kwargs)
    with pytest.raises(EnvConfigError, match="EpisodeData"):
        make_env("not data")


class _SpyGroundTruth(GroundTruth):
    """Ground truth that logs every query whose positives are read."""

    log: list[tuple[str, int]]

    def positives(self, i, *, soft=False):
        self.log.append(("gt", int(i)))
        return super().positives(i, soft=soft)


def test_causality_no_future_frame_and_no_ground_truth_before_the_answer(episode_factory):
    """A localizer answering frame i must not be able to see frame i + 1 or query i's ground truth."""
    base = episode_factory(12)
    log: list[tuple[str, int]] = []
    gt = _SpyGroundTruth(base.ground_truth.all_positives(), base.ground_truth.n_db)
    gt.log = log
    query_fn = base.query._frame_function

    def frame(i):
        log.append(("frame", int(i)))
        return query_fn(i)

    query = placebench.Traverse.from_function(len(base.query), frame, fingerprint_source="spy", name="q")
    data = EpisodeData(query, base.database, gt, scene_classes=base.scene_classes)
    for protocol in ("full", "random-starts"):
        env = make_env(data, protocol=protocol, episode_length=6 if protocol == "random-starts" else None)
        log.clear()
        env.reset(seed=3)
        assert [e for e in log if e[0] == "gt"] == []
        start = max(i for kind, i in log if kind == "frame")
        for t in range(env.unwrapped.episode_length):
            current = start + t
            # what exists while the localizer thinks about frame `current`:
            assert max(i for kind, i in log if kind == "frame") == current
            assert all(i < current for kind, i in log if kind == "gt")
            log.append(("answer", current))
            _obs, _, terminated, _, info = env.step(current)
            assert info["query_index"] == current
            gt_reads = [k for k, e in enumerate(log) if e == ("gt", current)]
            assert gt_reads and gt_reads[0] > log.index(("answer", current))
        assert terminated


def test_step_counter_is_perfect_under_full_and_near_chance_under_random_starts(episode_factory):
    """Benchmark integrity: counting steps solves a frame-aligned dataset only under `full`."""
    data = episode_factory(200, tolerance=2)
    assert data.frame_aligned
    full = make_env(data)
    full.reset(seed=0)
    tp = sum(full.step(t)[4]["correct"] for t in range(200))
    assert tp == 200

    rs = make_env(data, protocol="random-starts", episode_length=20)
    correct = total = 0
    for e in range(20):
        rs.reset(seed=e if e == 0 else None)
        for t in range(20):
            correct += rs.step(t)[4]["correct"]
            total += 1
    # step t is correct only when the hidden start is <= tolerance: P = 3 / 181 starts ~ 1.7 %
    assert correct / total < 0.1, (correct, total)


def test_render_rgb_array_shows_query_answer_and_true_match(episode):
    env = make_env(episode, render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.shape == (12 + 4, 3 * (16 + 4), 3)  # 2-pixel borders
    env.step(0)
    good = env.render()
    env.step(20)
    bad = env.render()
    _h, w3 = good.shape[:2]
    w = w3 // 3
    assert good.shape == bad.shape == first.shape
    assert tuple(good[0, w + 1]) == (40, 200, 60)  # green border around a correct answer
    assert tuple(bad[0, w + 1]) == (220, 40, 40)  # red border around a wrong answer
    assert tuple(bad[0, 2 * w + 1]) == (40, 200, 60)  # the true match is always green
    env.step(-1)
    abstained = env.render()
    assert tuple(abstained[0, w + 1]) == (160, 160, 160)
    assert make_env(episode).render() is None


def test_dataset_info_is_public_and_json_safe(episode):
    import json

    facts = make_env(episode).dataset_info
    json.dumps(facts)
    assert facts["fingerprint"] == episode.fingerprint() and facts["tolerance"] == 1
    assert facts["frame_aligned"] is True


def test_vector_envs_sync_and_async(episode_factory):
    data = episode_factory(12)
    for cls in (gymnasium.vector.SyncVectorEnv, gymnasium.vector.AsyncVectorEnv):
        venv = cls([lambda: make_env(data, protocol="random-starts", episode_length=4)] * 2)
        try:
            obs, infos = venv.reset(seed=0)
            assert obs["image"].shape == (2, 12, 16, 3)
            assert len(infos["database"][0]) == 12
            actions = {"match": np.array([0, -1]), "confidence": np.zeros(2), "ranking": np.full((2, 12), -1),
                       "scenes": np.full((2, 5), -1), "candidate": np.array([-1, 3])}
            for _ in range(4):
                obs, _rew, term, _trunc, infos = venv.step(actions)
            assert term.all() and infos["outcome"][1] == "FN"
            assert infos["episode"]["length"].tolist() == [4, 4]
        finally:
            venv.close()


def test_gymnasium_make_works_after_import_placebench(episode):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gymnasium.register("placebench-test/Tiny-v0", entry_point=lambda **kw: make_env(episode, **kw))
    try:
        env = gymnasium.make("placebench-test/Tiny-v0", episode_length=3)
        env.reset(seed=0)
        assert isinstance(env.unwrapped, placebench.PlaceRecognitionEnv)
    finally:
        del gymnasium.registry["placebench-test/Tiny-v0"]


def test_step_outcome_agrees_with_metrics_outcomes():
    from placebench import metrics
    from placebench.env.core import step_outcome

    rng = np.random.default_rng(0)
    answers, positives = [], []
    for _ in range(500):
        answers.append(int(rng.integers(-1, 10)))
        positives.append(np.unique(rng.integers(0, 10, rng.integers(0, 4))).astype(np.int64))
    expected = metrics.outcomes(answers=answers, positives=positives, n_db=10)
    assert [step_outcome(a, p) for a, p in zip(answers, positives)] == list(expected)
    assert set(expected) == {"TP", "FP", "FN", "TN"}
