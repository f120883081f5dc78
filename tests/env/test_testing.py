"""placebench.testing.check_localizer catches protocol violations and passes good localizers."""

from __future__ import annotations

import numpy as np
import pytest

from placebench import Answer, Localizer, make_env
from placebench.errors import LocalizerError
from placebench.testing import check_answer, check_localizer


class Good(Localizer):
    name = "good"

    def build(self, database):
        self.n = len(database)
        self.t = 0

    def reset(self):
        self.t = 0

    def localize(self, observation):
        self.t += 1
        j = (self.t - 1) % self.n
        return Answer(j, 0.5, ranking=[j, (j + 1) % self.n], scenes=[0, "street"])

    def config(self):
        return {"kind": "test"}


class Broken(Good):
    def __init__(self, **overrides):
        self.overrides = overrides

    def localize(self, observation):
        good = super().localize(observation)
        fields = {"match": good.match, "confidence": good.confidence, "ranking": good.ranking,
                  "scenes": good.scenes, **self.overrides}
        return Answer(**fields)


def test_a_good_localizer_passes(episode):
    facts = check_localizer(Good(), episode, episodes=2, check_determinism=True)
    assert facts["frames"] == 60 and facts["answered_fraction"] == 1.0 and facts["precision"] == 1.0


def test_default_environment_is_a_short_synthetic_route():
    facts = check_localizer(Good(), max_frames=5)
    assert facts["frames"] == 10


@pytest.mark.parametrize(("overrides", "needle"), [
    ({"match": 30}, "out of range"),
    ({"match": -1}, "out of range"),
    ({"match": 2.0}, "must be an int"),
    ({"match": True}, "must be an int"),
    ({"confidence": float("nan")}, "confidence is nan"),
    ({"confidence": -np.inf}, "confidence is -inf"),
    ({"confidence": "sure"}, "real number"),
    ({"ranking": [3, 3]}, "twice"),
    ({"ranking": [40]}, "outside the database"),
    ({"ranking": [[1]]}, "1-D"),
    ({"ranking": list(range(21))}, "at most 20"),
    ({"scenes": ["moon"]}, "not a scene class"),
    ({"scenes": [9]}, "outside the scene classes"),
    ({"scenes": [1, 1]}, "repeats"),
])
def test_broken_answers_are_caught(episode, overrides, needle):
    with pytest.raises(LocalizerError, match=needle):
        check_localizer(Broken(**overrides), episode)


def test_wrong_return_type_is_caught(episode):
    class Tuple(Good):
        def localize(self, observation):
            return (1, 0.5)

    with pytest.raises(LocalizerError, match=r"must return a placebench\.Answer"):
        check_localizer(Tuple(), episode)


def test_database_mutation_in_build_is_caught(episode):
    class Mutates(Good):
        def build(self, database):
            super().build(database)
            database.metadata.loc[0, "east"] = 1e6

    with pytest.raises(LocalizerError, match=r"build\(\) mutated the database"):
        check_localizer(Mutates(), episode)


def test_database_mutation_during_localize_is_caught(episode):
    class MutatesLater(Good):
        def build(self, database):
            super().build(database)
            self.db = database

        def localize(self, observation):
            self.db.metadata["scenes"] = [frozenset()] * len(self.db)
            return super().localize(observation)

    with pytest.raises(LocalizerError, match="database changed while localize"):
        check_localizer(MutatesLater(), episode)


def test_observation_mutation_is_caught(episode):
    class Scribbles(Good):
        def localize(self, observation):
            observation["image"][0, 0] = 255 - observation["image"][0, 0]
            return super().localize(observation)

    with pytest.raises(LocalizerError, match="modified the observation"):
        check_localizer(Scribbles(), episode)


def test_reset_that_keeps_state_fails_the_determinism_check(episode):
    class Leaky(Good):
        def reset(self):
            pass  # forgets to clear the step count

    check_localizer(Leaky(), episode)  # fine without the determinism check
    with pytest.raises(LocalizerError, match="reset"):
        check_localizer(Leaky(), episode, check_determinism=True, max_frames=10)


def test_exceptions_and_missing_methods_are_reported(episode):
    class Raises(Good):
        def localize(self, observation):
            raise RuntimeError("boom")

    with pytest.raises(LocalizerError, match="boom"):
        check_localizer(Raises(), episode)

    class NoBuild:
        name = "nobuild"

        def localize(self, observation):
            return Answer(None)

    with pytest.raises(LocalizerError, match=r"no build\(\)"):
        check_localizer(NoBuild(), episode)

    class BadConfig(Good):
        def config(self):
            return {"array": object()}

    with pytest.raises(LocalizerError, match="JSON"):
        check_localizer(BadConfig(), episode)


def test_accepts_made_envs_and_checks_answers_directly(episode):
    check_localizer(Good(), make_env(episode, episode_length=5), episodes=1)
    check_answer(Answer(None, float("inf")), n_db=3)
    with pytest.raises(LocalizerError, match="out of range"):
        check_answer(Answer(3, 0.0), n_db=3)
