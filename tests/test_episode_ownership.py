"""Issue 21, item 5: the runner owns the episode; a localizer that resets or steps the environment itself is
refused, blamed, and its run is never reported as complete."""

from __future__ import annotations

import gymnasium
import pytest

import placebench  # noqa: F401  (registers the environments)
from placebench import Answer, evaluate
from placebench.errors import EnvStateError, EvaluationInterrupted

ENV = {"num_frames": 12, "image_size": (16, 16)}


class Meddler:
    """Answers frame ``i`` with ``i``; at frame ``at`` of the episode, in ``where``, calls ``env.<method>``
    (and, with ``swallow``, catches whatever that raises and carries on)."""

    name = "meddler"

    def __init__(self, env, method: str, where: str = "localize", at: int = 3, swallow: bool = False) -> None:
        self.env, self.method, self.where, self.at, self.swallow = env, method, where, at, swallow
        self.t = 0

    def _meddle(self) -> None:
        call = {"reset": lambda: self.env.reset(), "step": lambda: self.env.step({"match": 0})}[self.method]
        if not self.swallow:
            call()
            return
        try:
            call()
        except EnvStateError:
            pass

    def build(self, database) -> None:
        self.n = len(database)
        if self.where == "build":
            self._meddle()

    def reset(self) -> None:
        self.t = 0

    def localize(self, observation) -> Answer:
        if self.where == "localize" and self.t == self.at:
            self._meddle()
        self.t += 1
        return Answer((self.t - 1) % self.n, 1.0)


@pytest.mark.parametrize("method", ["reset", "step"])
@pytest.mark.parametrize("swallow", [False, True], ids=["raises", "swallows-the-refusal"])
def test_a_localizer_driving_the_env_is_refused_and_blamed(method, swallow):
    env = gymnasium.make("placebench/Synthetic-v0", **ENV)
    with pytest.raises(EvaluationInterrupted) as info:
        evaluate(Meddler(env, method, swallow=swallow), env, progress=False)
    err = info.value
    assert err.phase == "localize" and (err.episode, err.frame) == (0, 3)
    assert f"meddler called env.{method}() from inside its localize()" in str(err)
    assert "the runner owns the episode" in str(err)
    partial = err.partial_report
    assert partial is not None and not partial.complete and len(partial) == 3
    assert partial.metadata["incomplete"]["phase"] == "localize"
    rows = partial.queries
    assert list(rows["query"]) == [0, 1, 2] and list(rows["answer"]) == [0, 1, 2]


def test_the_env_works_again_after_the_run_and_unguarded_calls_pass():
    """The refusal lasts only while a localizer method runs: the same env steps normally afterwards."""
    env = gymnasium.make("placebench/Synthetic-v0", **ENV)
    with pytest.raises(EvaluationInterrupted):
        evaluate(Meddler(env, "reset", where="build"), env, progress=False)
    env.reset(seed=0)
    _, _, _, _, info = env.step({"match": 0})
    assert info["query_index"] == 0  # stepped without EnvStateError
    report = evaluate(Meddler(env, "step", at=10 ** 6), env, progress=False)
    assert report.complete and len(report) == env.unwrapped.episode_length


def test_a_vector_run_refuses_the_same():
    venv = gymnasium.make_vec("placebench/Synthetic-v0", num_envs=2, vectorization_mode="sync", **ENV)
    try:
        with pytest.raises(EvaluationInterrupted, match=r"called env\.step\(\) from inside its localize"):
            evaluate(Meddler(venv.envs[1], "step"), venv, progress=False)
    finally:
        venv.close()
