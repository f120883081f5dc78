"""placebench.testing's assertions for authors' suites: assert_scores, assert_not_worse, assert_valid_localizer,
and the route the plugin hands out (cached per process, pinned by a machine-independent fingerprint)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from placebench import Answer, Localizer, make_env
from placebench.errors import SyntheticConfigError, ThresholdError, UnknownNameError
from placebench.route_cache import DEFAULT_ROUTE, cached_route, route_fingerprint
from placebench.score_table import format_positives
from placebench.testing import assert_not_worse, assert_scores, assert_valid_localizer

#: route_fingerprint(placebench_route()): generator version, seed and parameters only, so the same on every
#: machine; it changes when placebench's synthetic generator or the easy preset changes (then re-pin it here
#: and in docs/authors.md).
DEFAULT_FINGERPRINT = "417c58a9e407c3ea70d9c11a95b8626c5a9d1605c714bca9b0ce6948554ea83c"


class Thumbnail(Localizer):
    """Cosine nearest neighbour on 8 x 8 grey thumbnails (block means): good on the easy route."""

    name = "thumbnail"

    def describe(self, image):
        g = np.asarray(image, dtype=np.float64).mean(axis=2)
        h, w = g.shape
        v = g[: h // 8 * 8, : w // 8 * 8].reshape(8, h // 8, 8, w // 8).mean(axis=(1, 3)).ravel()
        v -= v.mean()
        return v / max(np.linalg.norm(v), 1e-12)

    def build(self, database):
        self.db = np.stack([self.describe(database[i]) for i in range(len(database))])

    def localize(self, observation):
        s = self.db @ self.describe(observation["image"])
        ranking = np.argsort(-s, kind="stable")[:5]
        return Answer(int(ranking[0]), float(s[ranking[0]]), ranking=ranking)


class AlwaysZero(Localizer):
    """Answers database image 0 for every frame, fully confident: wrong almost everywhere."""

    name = "always-zero"

    def build(self, database):
        pass

    def localize(self, observation):
        return Answer(0, 1.0, ranking=[0])


class OneSlip(Thumbnail):
    """Thumbnail, but frame 5 of each episode gets a wrong answer: worse by one query, not significantly."""

    name = "one-slip"

    def reset(self):
        self.t = 0

    def localize(self, observation):
        answer = super().localize(observation)
        self.t += 1
        return Answer(len(self.db) - 1, 0.0, ranking=[len(self.db) - 1]) if self.t == 6 else answer


def test_the_default_route_is_pinned_by_a_machine_independent_fingerprint():
    route = cached_route()
    assert route_fingerprint(route) == DEFAULT_FINGERPRINT
    # it is the recipe the traverses' own fingerprints are made from
    assert route.database._fingerprint_source == f"{DEFAULT_FINGERPRINT}|database"
    assert (route.name, len(route.database), route.database[0].shape) == ("synthetic-easy", 40, (32, 32, 3))


def test_the_authors_page_pins_the_current_default_route():
    page = (Path(__file__).resolve().parents[2] / "docs" / "authors.md").read_text(encoding="utf-8")
    pinned = set(re.findall(r"\b[0-9a-f]{64}\b", page))
    assert pinned == {route_fingerprint(cached_route())}
    generator = cached_route().info["generator"]
    assert f"for generator `{generator}`" in page


def test_routes_are_cached_by_their_arguments():
    assert cached_route() is cached_route(**DEFAULT_ROUTE) is cached_route(image_size=[32, 32])
    other = cached_route(seed=1)
    assert other is not cached_route() and route_fingerprint(other) != DEFAULT_FINGERPRINT
    assert cached_route(alias_prob=0.5) is cached_route(alias_prob=0.5)


def test_bad_route_arguments_and_non_synthetic_data_are_refused(episode):
    with pytest.raises(UnknownNameError, match="preset"):
        cached_route(preset="medium")
    with pytest.raises(SyntheticConfigError):
        cached_route(num_frames=-3)
    with pytest.raises(SyntheticConfigError, match="needs a synthetic route"):
        route_fingerprint(episode)


def test_assert_scores_passes_and_returns_the_report():
    report = assert_scores(Thumbnail(), at_least={"max_f1": 0.8, "recall_at_1_with_positive": 0.8},
                           at_most={"fp": 10})
    assert report.localizer == "thumbnail" and len(report) == len(cached_route().query)


def test_assert_scores_failure_shows_the_thresholds_the_metrics_and_the_worst_frames():
    route = cached_route()
    with pytest.raises(AssertionError) as info:
        assert_scores(AlwaysZero(), route, at_least={"max_f1": 0.8}, at_most={"fp": 3}, worst=3)
    text = str(info.value)
    head, rest = text.split("\nmetrics:\n")
    table, frames = rest.split("\nworst frames (wrong answers by confidence, then misses):\n")
    assert head.startswith("assert_scores: always-zero on synthetic-easy (route 417c58a9e407, ")
    assert "missed 2 thresholds" in head and "max_f1 = " in head and "needs >= 0.8" in head
    assert "fp = " in head and "needs <= 3" in head
    rows = [line.split() for line in table.splitlines()]
    assert rows[0] == ["metric", "value", "threshold"]
    assert rows[1][0] == "max_f1" and rows[1][2:] == [">=", "0.8", "FAIL"]
    assert rows[2][0] == "fp" and rows[2][2:] == ["<=", "3", "FAIL"]
    assert {"auprc", "precision", "n_queries"} <= {r[0] for r in rows}
    # the worst frames: the confident wrong answers, in query order (all equally confident)
    wrong = [i for i in range(len(route.query)) if 0 not in route.ground_truth.positives(i)][:3]
    lines = frames.splitlines()
    assert lines[0].split() == ["episode", "step", "query", "answer", "confidence", "outcome", "positives"]
    for line, i in zip(lines[1:], wrong):
        assert line.split(None, 6) == ["0", str(i), str(i), "0", "1.000", "FP",
                                       format_positives(route.ground_truth.positives(i))]
    assert len(lines) == 4


def test_a_metric_not_measured_or_undefined_fails_and_says_why():
    with pytest.raises(AssertionError, match=r"scene_precision_at_1: not measured \(it needs Answer.scenes") as info:
        assert_scores(Thumbnail(), at_least={"scene_precision_at_1": 0.1})
    row = next(line.split() for line in str(info.value).splitlines() if line.startswith("  scene_precision_at_1 "))
    assert row == ["scene_precision_at_1", "not", "measured", ">=", "0.1", "FAIL"]
    # a one-entry ranking cannot decide Recall@5 where its entry misses
    with pytest.raises(AssertionError, match=r"recall_at_5_with_positive: undefined \("):
        assert_scores(AlwaysZero(), at_least={"recall_at_5_with_positive": 0.1})


@pytest.mark.parametrize(("kwargs", "error", "needle"), [
    ({}, ThresholdError, "at least one threshold"),
    ({"at_least": {"max_f1": "high"}}, ThresholdError, r"at_least\['max_f1'\] must be a finite number"),
    ({"at_most": {"fp": float("nan")}}, ThresholdError, "finite number"),
    ({"at_least": [("max_f1", 0.5)]}, ThresholdError, "must map metric names"),
    ({"at_least": {"max_f2": 0.5}}, UnknownNameError, "max_f2"),
])
def test_assert_scores_refuses_bad_thresholds_before_running(kwargs, error, needle):
    class Untouchable(AlwaysZero):
        def build(self, database):
            raise AssertionError("ran although the thresholds were bad")

    with pytest.raises(error, match=needle):
        assert_scores(Untouchable(), **kwargs)


def test_assert_scores_takes_a_made_environment():
    env = make_env(cached_route(), ranking_k=5)
    try:
        assert_scores(Thumbnail(), env, at_least={"recall_at_5_with_positive": 0.9})
    finally:
        env.close()


def test_assert_not_worse_passes_an_equal_or_slightly_worse_localizer():
    same = assert_not_worse(Thumbnail(), baseline=Thumbnail())
    assert (same.difference, same.ci95) == (0.0, (0.0, 0.0))
    # one wrong frame in 44: worse on this route, but not with 95% confidence, so no (flaky) failure
    slip = assert_not_worse(OneSlip(), baseline=Thumbnail(), metric="recall_at_1_with_positive")
    assert slip.difference < 0 and slip.ci95[0] < 0 <= slip.ci95[1]


def test_assert_not_worse_fails_a_clearly_worse_localizer_with_the_difference_and_interval():
    with pytest.raises(AssertionError) as info:
        assert_not_worse(AlwaysZero(), baseline="pixel-nn", metric="max_f1", route=cached_route())
    text = str(info.value)
    assert text.startswith("assert_not_worse: always-zero is worse than pixel-nn on max_f1 with 95% confidence on "
                           "synthetic-easy")
    assert "difference (always-zero - pixel-nn): -0." in text and "95% interval [-" in text
    assert "paired bootstrap over 44 queries, 1000 resamples, seed 0; higher is better" in text


def test_assert_not_worse_knows_lower_is_better_for_counts():
    with pytest.raises(AssertionError, match=r"on fp with 95% confidence.*\n.*\n.*95% interval \[\+"):
        assert_not_worse(AlwaysZero(), baseline=Thumbnail(), metric="fp")
    assert_not_worse(Thumbnail(), baseline=AlwaysZero(), metric="fp")  # fewer false positives: fine


def test_assert_valid_localizer_turns_the_finding_into_one_assertion():
    facts = assert_valid_localizer(Thumbnail(), check_determinism=True)
    assert facts["frames"] == 2 * len(cached_route().query) and facts["precision"] > 0.8

    class OutOfRange(AlwaysZero):
        name = "out-of-range"

        def localize(self, observation):
            return Answer(40, 1.0)

    with pytest.raises(AssertionError) as info:
        assert_valid_localizer(OutOfRange())
    lines = str(info.value).splitlines()
    assert lines[0].startswith("assert_valid_localizer: out-of-range breaks the localizer protocol (check_localizer "
                               "on synthetic-easy (route 417c58a9e407")
    assert lines[1] == ("  out-of-range: episode 0, frame 0: Answer.match = 40 is out of range: the database has 40 "
                        "images (valid: 0..39, or None to abstain)")


def test_a_metric_may_have_both_bounds():
    with pytest.raises(AssertionError) as info:
        assert_scores(AlwaysZero(), at_least={"fp": 1}, at_most={"fp": 3})
    text = str(info.value)
    assert "missed 1 threshold:\n  fp = " in text and ", needs <= 3\n" in text
    row = next(line.split() for line in text.split("\nmetrics:\n")[1].splitlines() if line.startswith("  fp "))
    assert row[2:] == [">=", "1,", "<=", "3", "FAIL"]
