"""Online step latency of the torch localizers (issue 15): goals (a), (b) and (c), ratios within one run.

* (a) ``test_step_vs_sum_of_parts``: ``localize()`` p50 and p90 against the sum of its own parts timed alone
  back to back (:mod:`benchmarks.latency`), interleaved round by round, on the synthetic route at 224 and on a
  120x160 image tree. Goal: <= 1.15.
* (b) ``test_step_beside_a_busy_process``: the same beside one CPU-bound process, against the best of its
  parts alone at 1 thread or at every core under that load. Goal: p50 <= 1.3.
* (c) ``test_extraction_vs_bare_forward``: database extraction (the localizer's own batched path from uint8
  frames: preprocessing, forward, normalisation) against the bare batched forward of the same network on
  preprocessed batches, interleaved. Goal: images/s >= 0.9x.

Each test stores its ratios in ``extra_info`` (``--benchmark-json``) and prints a ``GOAL`` line; the targets
are reported, not asserted (a loaded machine must not fail the suite). With ``--benchmark-disable`` (the
smoke run) the bodies run once on a few small frames.

Run::

    python -m pytest benchmarks/test_online_latency.py --benchmark-only -p no:cacheprovider -s
"""

from __future__ import annotations

import os
import time

import pytest

latency = pytest.importorskip("benchmarks.latency")

DATASETS = ("synthetic 224x224", "image tree 120x160")
GOAL_A, GOAL_B, GOAL_C = 1.15, 1.3, 0.9


@pytest.fixture(scope="module")
def episodes(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    smoke = bool(request.config.getoption("benchmark_disable", default=False))
    n_db, n_q = (8, 3) if smoke else (111, 40)
    size = (48, 64) if smoke else (224, 224)
    tree = (48, 64) if smoke else (120, 160)
    return smoke, {DATASETS[0]: latency.synthetic_episode(n_db, n_q, size),
                   DATASETS[1]: latency.image_tree(tmp_path_factory.mktemp("tree"), n_db, n_q, tree)}


def _localizer(name: str, smoke: bool):
    if not smoke:
        return latency.make_localizer(name)
    small = {"input_size": 48, "num_clusters": 8, "cluster_iterations": 3} if name.startswith("unified") else \
        {"resize": 64, "crop": 64}
    return latency.make_localizer(name, **small)


def _record(benchmark, result, goal: float, what: str) -> None:
    benchmark.extra_info.update(
        localizer=result.localizer, dataset=result.dataset, busy=result.busy, frames=result.frames,
        localize_p50_ms=result.localize_p50, localize_p90_ms=result.localize_p90, sum_p50_ms=result.sum_p50,
        sum_p90_ms=result.sum_p90, parts_p50_ms=result.parts_p50, ratio_p50=result.ratio_p50,
        ratio_p90=result.ratio_p90, round_ratios_p50=result.round_ratios_p50, goal=goal,
        goal_met=bool(result.ratio_p50 <= goal), load_before=result.load_before, load_after=result.load_after,
        part_threads=result.part_threads)
    print(f"\nGOAL ({what}) {result.localizer} on {result.dataset}{' beside a busy process' if result.busy else ''}:"
          f" p50 {result.localize_p50:.2f} ms vs parts {result.sum_p50:.2f} ms = {result.ratio_p50:.3f}x, p90 "
          f"{result.ratio_p90:.3f}x (target <= {goal}); load {result.load_before:.2f}")


@pytest.mark.parametrize("dataset", DATASETS)
@pytest.mark.parametrize("name", list(latency.LOCALIZERS))
def test_step_vs_sum_of_parts(benchmark, episodes, name: str, dataset: str) -> None:
    smoke, data = episodes
    database, frames = data[dataset]
    loc = _localizer(name, smoke)
    benchmark.group = f"online step vs its parts: {dataset}"
    result = benchmark.pedantic(latency.measure, args=(name, database, frames),
                                kwargs={"dataset": dataset, "rounds": 1 if smoke else 3, "localizer": loc},
                                rounds=1, iterations=1)
    _record(benchmark, result, GOAL_A, "a")
    assert set(result.parts_p50) == {"preprocess", "network", "search", "matching"}


@pytest.mark.parametrize("name", list(latency.LOCALIZERS))
def test_step_beside_a_busy_process(benchmark, episodes, name: str) -> None:
    smoke, data = episodes
    database, frames = data[DATASETS[0]]
    loc = _localizer(name, smoke)
    benchmark.group = "online step beside one busy process"
    result = benchmark.pedantic(latency.measure, args=(name, database, frames),
                                kwargs={"dataset": DATASETS[0], "rounds": 1 if smoke else 3, "busy": True,
                                        "best_threads": True, "localizer": loc},
                                rounds=1, iterations=1)
    _record(benchmark, result, GOAL_B, "b")


@pytest.mark.parametrize("name", list(latency.LOCALIZERS))
def test_extraction_vs_bare_forward(benchmark, episodes, name: str) -> None:
    smoke, data = episodes
    database, _ = data[DATASETS[0]]
    loc = _localizer(name, smoke)
    benchmark.group = "database extraction vs the bare batched forward"
    result = benchmark.pedantic(latency.measure_extraction, args=(loc, database),
                                kwargs={"rounds": 1 if smoke else 3}, rounds=1, iterations=1)
    benchmark.extra_info.update(result)
    benchmark.extra_info["goal"] = GOAL_C
    benchmark.extra_info["goal_met"] = bool(result["ratio"] >= GOAL_C)
    print(f"\nGOAL (c) {name}: extraction {result['extraction_images_per_s']:.1f} img/s vs bare forward "
          f"{result['forward_images_per_s']:.1f} img/s = {result['ratio']:.3f}x (target >= {GOAL_C}); "
          f"load {os.getloadavg()[0]:.2f}")
    assert result["images"] == len(database)


def test_quick_start_cold_and_warm(benchmark, request: pytest.FixtureRequest) -> None:
    """The README quick start's run twice (cold: cluster fit + every descriptor; warm: from the cache);
    only with ``--bench-large`` (a few minutes)."""
    if not request.config.getoption("--bench-large"):
        pytest.skip("the quick start takes minutes: pass --bench-large")
    quick = pytest.importorskip("benchmarks.quickstart_timing")
    t0 = time.perf_counter()
    result = benchmark.pedantic(quick.quickstart_times, rounds=1, iterations=1)
    benchmark.extra_info.update(result)
    benchmark.extra_info["goal_met"] = bool(result["cold"]["wall_s"] <= 60 and result["warm"]["wall_s"] <= 30)
    cold, warm = result["cold"]["wall_s"], result["warm"]["wall_s"]
    print(f"\nGOAL (c) quick start: cold {cold:.1f} s (<= 60), warm {warm:.1f} s (<= 30); "
          f"{time.perf_counter() - t0:.0f} s in all")
    assert result["cold"]["n_queries"] == result["warm"]["n_queries"] > 0
