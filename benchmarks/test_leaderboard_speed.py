"""The leaderboard with bootstrap intervals: 100 reports of 1,000 queries, 1,000 resamples.

Run::

    python -m pytest benchmarks/test_leaderboard_speed.py --benchmark-only -p no:cacheprovider

The reports are generated in a temporary folder (a localizer answering every query, a random share of them
right, rankings of 10, a positive window of 5 frames) and loaded once; what is timed is
:func:`placebench.leaderboard.build_table` with the default metrics and ``bootstrap=1000``:

- ``test_every_row_one_run``: 100 localizer configurations on one dataset, one run each, so every row's
  interval is a bootstrap over its 1,000 queries (the expensive case: 100 query bootstraps);
- ``test_rows_of_ten_routes``: 10 configurations x 10 route seeds of a generated route, so every row is a
  mean over 10 runs with a bootstrap over the routes;
- ``test_no_intervals``: the first case with ``bootstrap=0`` (the table without intervals), for the ratio.

Target: <= 5 s for the first. It is reported in ``extra_info`` with the process CPU time of the fastest
round and the 1-minute load average, never asserted (a loaded machine must not fail the suite). With
``--benchmark-disable`` (smoke) the bodies run once on 5 reports of 200 queries.
"""

from __future__ import annotations

import os
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from placebench import leaderboard as LB
from placebench.report import Report

TARGET_S = 5.0


def _records(n: int, accuracy: float, rng: np.random.Generator) -> list[dict]:
    right = rng.random(n) < accuracy
    conf = rng.random(n) + 0.5 * right
    out = []
    for i in range(n):
        answer = i if right[i] else (i + n // 2) % n
        out.append({"episode": 0, "query": i, "answer": answer, "confidence": float(conf[i]),
                    "ranking": [answer, *((answer + j) % n for j in range(3, 12))],
                    "positives": list(range(max(0, i - 2), min(n, i + 3))), "latency_s": 0.002 + 0.001 * rng.random()})
    return out


def _metadata(config: int, route: int | None) -> dict:
    dataset: dict = {"name": "bench", "fingerprint": f"{route if route is not None else 'fixed'}-fingerprint"}
    if route is not None:
        dataset["info"] = {"generator": "bench/1", "preset": "bench", "seed": route, "sealed": False, "params": {}}
    return {"localizer": {"name": f"loc-{config:03d}", "config": {"k": config}, "version": "1"}, "dataset": dataset,
            "protocol": {"name": "full"}, "ground_truth": {"rule": "tolerance=2"}}


def _runs(root: Path, configs: int, routes: int | None, n: int) -> list[tuple[Path, Report]]:
    for c in range(configs):
        for r in range(routes or 1):
            rng = np.random.default_rng(1000 * c + r)
            report = Report.from_records(_records(n, 0.4 + 0.5 * c / max(configs, 1), rng), n_db=n,
                                         metadata=_metadata(c, r if routes else None))
            report.save(root / f"c{c:03d}-r{r:02d}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return LB.load_runs([root])


@pytest.fixture(scope="module")
def sizes(request: pytest.FixtureRequest) -> dict:
    smoke = bool(request.config.getoption("benchmark_disable", default=False))
    return {"reports": 5, "queries": 200} if smoke else {"reports": 100, "queries": 1000}


@pytest.fixture(scope="module")
def single_runs(tmp_path_factory: pytest.TempPathFactory, sizes: dict) -> list[tuple[Path, Report]]:
    return _runs(tmp_path_factory.mktemp("single"), sizes["reports"], None, sizes["queries"])


@pytest.fixture(scope="module")
def route_runs(tmp_path_factory: pytest.TempPathFactory, sizes: dict) -> list[tuple[Path, Report]]:
    configs = max(1, sizes["reports"] // 10)
    return _runs(tmp_path_factory.mktemp("routes"), configs, sizes["reports"] // configs, sizes["queries"])


def _measure(benchmark, runs, bootstrap: int):
    """``build_table(runs, bootstrap=...)`` timed by pytest-benchmark (wall) and, in ``extra_info``, the
    process CPU time of the fastest round (what a loaded machine inflates least)."""
    cpu: list[float] = []

    def build():
        start = time.process_time()
        table = LB.build_table(runs, bootstrap=bootstrap)
        cpu.append(time.process_time() - start)
        return table

    table = benchmark.pedantic(build, rounds=3, iterations=1, warmup_rounds=0)
    benchmark.extra_info.update({"reports": len(runs), "queries_per_report": len(runs[0][1]), "rows": len(table),
                                 "resamples": bootstrap, "target_s": TARGET_S, "cpu_s_min": min(cpu),
                                 "load_1min": os.getloadavg()[0]})
    return table


def test_every_row_one_run(benchmark, single_runs):
    table = _measure(benchmark, single_runs, 1000)
    assert len(table) == len(single_runs) and table["max_f1_ci95_low"].notna().all()


def test_rows_of_ten_routes(benchmark, route_runs):
    table = _measure(benchmark, route_runs, 1000)
    assert (table["runs"] == len(route_runs) // len(table)).all() and table["max_f1_ci95_low"].notna().all()


def test_no_intervals(benchmark, single_runs):
    table = _measure(benchmark, single_runs, 0)
    assert table["max_f1_ci95_low"].isna().all()
