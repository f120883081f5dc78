"""The pytest plugin, as an author's suite sees it (pytester): the fixtures appear on install, the helpers
pass a good localizer and fail a bad one with the promised messages, and a suite that never uses the
fixtures runs with the plugin loaded and nothing heavy imported."""

from __future__ import annotations

from importlib.metadata import entry_points

import pytest

pytest_plugins = ["pytester"]

LOCALIZERS = '''
import numpy as np
from placebench import Answer, Localizer


class Thumbnail(Localizer):
    name = "thumbnail"

    def describe(self, image):
        g = np.asarray(image, dtype=np.float64).mean(axis=2)
        v = g.reshape(8, g.shape[0] // 8, 8, g.shape[1] // 8).mean(axis=(1, 3)).ravel()
        v -= v.mean()
        return v / max(np.linalg.norm(v), 1e-12)

    def build(self, database):
        self.db = np.stack([self.describe(database[i]) for i in range(len(database))])

    def localize(self, observation):
        s = self.db @ self.describe(observation["image"])
        ranking = np.argsort(-s, kind="stable")[:5]
        return Answer(int(ranking[0]), float(s[ranking[0]]), ranking=ranking)


class Bad(Localizer):
    name = "bad"

    def build(self, database):
        self.n = len(database)

    def localize(self, observation):
        return Answer(0, 1.0, ranking=[0])


class OutOfRange(Bad):
    name = "out-of-range"

    def localize(self, observation):
        return Answer(self.n, 1.0)
'''

GOOD_SUITE = '''
import gymnasium
import pytest
from localizers import Thumbnail

from placebench import evaluate
from placebench.testing import assert_not_worse, assert_scores, assert_valid_localizer, route_fingerprint

SEEN = []


def test_route_factory(placebench_route):
    route = placebench_route()
    SEEN.append(route)
    assert route.name == "synthetic-easy" and len(route.database) == 40
    assert route_fingerprint(route) == "417c58a9e407c3ea70d9c11a95b8626c5a9d1605c714bca9b0ce6948554ea83c"
    assert placebench_route(seed=1) is not route


def test_route_is_cached_for_the_session(placebench_route):
    assert placebench_route(preset="easy", num_frames=40, image_size=(32, 32), seed=0) is SEEN[0]


def test_env_is_a_gymnasium_env(placebench_env):
    assert isinstance(placebench_env, gymnasium.Env)
    obs, info = placebench_env.reset(seed=0)
    assert obs["image"].shape == (32, 32, 3) and len(info["database"]) == 40


@pytest.mark.parametrize("placebench_env", [{"preset": "hard", "ranking_k": 3}], indirect=True)
def test_env_takes_route_and_env_options(placebench_env):
    core = placebench_env.unwrapped
    assert core.episode_data.name == "synthetic-hard" and core.ranking_k == 3


def test_helpers_pass_a_good_localizer(placebench_route, placebench_env):
    assert_valid_localizer(Thumbnail(), placebench_route(), check_determinism=True)
    assert_scores(Thumbnail(), placebench_route(), at_least={"max_f1": 0.8})
    assert_not_worse(Thumbnail(), baseline="pixel-nn", route=placebench_route())
    assert len(evaluate(Thumbnail(), placebench_env, progress=False)) == placebench_env.unwrapped.n_queries
'''

BAD_SUITE = '''
from localizers import Bad, OutOfRange

from placebench.testing import assert_not_worse, assert_scores, assert_valid_localizer


def test_scores(placebench_route):
    assert_scores(Bad(), placebench_route(), at_least={"max_f1": 0.8})


def test_not_worse(placebench_route):
    assert_not_worse(Bad(), baseline="pixel-nn", route=placebench_route())


def test_protocol(placebench_route):
    assert_valid_localizer(OutOfRange(), placebench_route())
'''


@pytest.fixture(autouse=True, scope="module")
def _warm() -> None:
    """Import (by using) what the suites below use, in this process: an in-process pytester run forgets the
    modules it imported, and some extension modules (numpy's) cannot be loaded twice per process."""
    from placebench.registry import create_localizer
    from placebench.testing import assert_not_worse, assert_valid_localizer

    assert_valid_localizer(create_localizer("pixel-nn"))
    assert_not_worse(create_localizer("pixel-nn"))


def test_the_plugin_is_registered_on_install(pytestconfig: pytest.Config) -> None:
    eps = {ep.name: ep.value for ep in entry_points(group="pytest11")}
    assert eps.get("placebench") == "placebench.pytest_plugin"
    assert pytestconfig.pluginmanager.has_plugin("placebench")


def test_a_suite_using_the_fixtures_and_helpers_passes(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(localizers=LOCALIZERS, test_good=GOOD_SUITE)
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=5)


def test_a_bad_localizer_fails_each_helper_with_its_message(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(localizers=LOCALIZERS, test_bad=BAD_SUITE)
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=3)
    result.stdout.fnmatch_lines([
        # assert_scores: the broken threshold, the metrics table, the worst frames
        "E * assert_scores: bad on synthetic-easy (route 417c58a9e407, 44 queries, 40 database images) missed 1 "
        "threshold:",
        "E *   max_f1 = *, needs >= 0.8",
        "E * metrics:",
        "E *   metric * value * threshold",
        "E *   max_f1 * >= 0.8 * FAIL",
        "E * worst frames (wrong answers by confidence, then misses):",
        "E *   episode  step  query  answer  confidence  outcome  positives",
        "E *   0 * FP *",
    ])
    result.stdout.fnmatch_lines([
        "E * assert_not_worse: bad is worse than pixel-nn on max_f1 with 95% confidence on synthetic-easy*",
        "E *   max_f1: bad *, pixel-nn 1",
        # ("[[]" is fnmatch for a literal "[")
        "E *   difference (bad - pixel-nn): -0.*, 95% interval [[]-0.*, -0.*] (paired bootstrap over 44 queries, "
        "1000 resamples, seed 0; higher is better)",
    ])
    result.stdout.fnmatch_lines([
        "E * assert_valid_localizer: out-of-range breaks the localizer protocol (check_localizer on synthetic-easy*",
        "E *   out-of-range: episode 0, frame 0: Answer.match = 40 is out of range: the database has 40 images*",
    ])
    # the tracebacks point at the test's line, not into placebench.testing (__tracebackhide__)
    assert "placebench/testing.py" not in result.stdout.str()


def test_a_suite_that_never_touches_the_fixtures_stays_light(pytester: pytest.Pytester) -> None:
    pytester.makepyfile(test_light='''
import sys


def test_nothing_heavy_was_imported(pytestconfig):
    assert pytestconfig.pluginmanager.has_plugin("placebench")
    heavy = ("torch", "torchvision", "faiss", "pandas", "scipy", "matplotlib", "placebench.env.core",
             "placebench.synthetic")
    assert [m for m in heavy if m in sys.modules] == []
''')
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider")  # a fresh interpreter: nothing preloaded
    result.assert_outcomes(passed=1)
