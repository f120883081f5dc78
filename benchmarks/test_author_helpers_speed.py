"""Speed of what a localizer author's test suite runs (issue 25): the plugin's default route and assert_scores.

Targets: ``placebench_route()`` (the easy preset, 40 database frames at 32 x 32, seed 0) builds in <= 1 s,
and ``assert_scores`` with pixel-nn on it (building pixel-nn's database, localizing every query, scoring)
runs in <= 2 s. The targets are *reported*, not asserted (a loaded machine must not fail the suite): each
test prints a ``GOAL`` line with the median wall time and the CPU time per round, and stores ``goal_met``
in ``extra_info``. ``test_default_route`` builds the route afresh each round (its cache cleared; frames are
rendered lazily, as the fixture hands it out); ``test_assert_scores_pixel_nn`` runs on a route built once,
as every test after a session's first sees it; ``test_cold_start`` is that first test (a fresh route, its
textures made and frames rendered inside ``assert_scores``), against the two targets together (3 s).
``test_evaluate_alone`` runs the bare :func:`placebench.evaluate` on the same route, so the helper's own
overhead is the ratio of the two medians within one run.

Run::

    python -m pytest benchmarks/test_author_helpers_speed.py --benchmark-only -p no:cacheprovider -s
"""

from __future__ import annotations

import time

import pytest

from placebench.route_cache import cached_route, clear_route_cache

ROUTE_TARGET_S = 1.0
ASSERT_TARGET_S = 2.0


class _CPU:
    """Wraps a function and sums the CPU time (``time.process_time``) of its calls."""

    def __init__(self, fn):
        self.fn, self.seconds, self.calls = fn, 0.0, 0

    def __call__(self, *args, **kwargs):
        t0 = time.process_time()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.process_time() - t0
            self.calls += 1


def _goal(benchmark, what: str, target: float, cpu: _CPU, smoke: bool) -> None:
    stats = getattr(benchmark, "stats", None)
    cpu_s = cpu.seconds / max(cpu.calls, 1)
    if stats is None:  # --benchmark-disable: the body ran once, nothing was timed
        benchmark.extra_info.update(target_s=target, goal_met=None)
        print(f"\nGOAL {what}: not measured (benchmarks disabled; {cpu_s:.3f} s CPU in the one unjudged call)")
        return
    median = stats.stats.median
    met = median <= target
    benchmark.extra_info.update(target_s=target, median_s=round(median, 4), cpu_s=round(cpu_s, 4),
                                goal_met=None if smoke else met)
    verdict = "smoke run, not judged" if smoke else ("met" if met else "MISSED")
    print(f"\nGOAL {what}: median {median:.3f} s wall, {cpu_s:.3f} s CPU per round (target <= {target:g} s: "
          f"{verdict})")


def _fresh_route():
    clear_route_cache()
    return cached_route()


def test_default_route(benchmark, smoke):
    build = _CPU(_fresh_route)
    route = benchmark.pedantic(build, rounds=3 if smoke else 10, iterations=1, warmup_rounds=1)
    assert len(route.database) == 40
    _goal(benchmark, "placebench_route() build", ROUTE_TARGET_S, build, smoke)


@pytest.fixture
def route():
    clear_route_cache()
    return cached_route()


def test_assert_scores_pixel_nn(benchmark, smoke, route):
    from placebench.registry import create_localizer
    from placebench.testing import assert_scores

    run = _CPU(lambda: assert_scores(create_localizer("pixel-nn"), route, at_least={"max_f1": 0.5}))
    report = benchmark.pedantic(run, rounds=3 if smoke else 10, iterations=1, warmup_rounds=1)
    assert len(report) == len(route.query)
    _goal(benchmark, "assert_scores(pixel-nn, placebench_route())", ASSERT_TARGET_S, run, smoke)


def test_cold_start(benchmark, smoke):
    """What a CI run's first test pays: a fresh route, then assert_scores on it (textures made, frames rendered)."""
    from placebench.registry import create_localizer
    from placebench.testing import assert_scores

    run = _CPU(lambda: assert_scores(create_localizer("pixel-nn"), _fresh_route(), at_least={"max_f1": 0.5}))
    benchmark.pedantic(run, rounds=3 if smoke else 10, iterations=1, warmup_rounds=1)
    _goal(benchmark, "fresh placebench_route() + first assert_scores(pixel-nn)", ROUTE_TARGET_S + ASSERT_TARGET_S,
          run, smoke)


def test_evaluate_alone(benchmark, smoke, route):
    from placebench import evaluate, make_env
    from placebench.registry import create_localizer

    def run():
        env = make_env(route)
        try:
            return evaluate(create_localizer("pixel-nn"), env, progress=False)
        finally:
            env.close()

    timed = _CPU(run)
    report = benchmark.pedantic(timed, rounds=3 if smoke else 10, iterations=1, warmup_rounds=1)
    assert len(report) == len(route.query)
    _goal(benchmark, "evaluate(pixel-nn) alone (the floor under assert_scores)", ASSERT_TARGET_S, timed, smoke)
