"""Goal (e) of issue 15, as issue 23 states it: ``ExactIndex.search`` single query within 1.1x + 0.05 ms of a numpy
mat-vec + ``argpartition`` over the same float32 database, back to back and interleaved
(:mod:`benchmarks.exact_vs_matvec`). The figures are stored in ``extra_info`` and printed as a ``GOAL`` line, not
asserted. Sizes above 1 GiB need ``--bench-large``."""

from __future__ import annotations

import pytest

ev = pytest.importorskip("benchmarks.exact_vs_matvec")


@pytest.mark.parametrize("d", ev.DIMS)
@pytest.mark.parametrize("n", ev.SIZES)
def test_exact_single_query_vs_matvec(benchmark, request: pytest.FixtureRequest, n: int, d: int) -> None:
    smoke = bool(request.config.getoption("benchmark_disable", default=False))
    if n * d * 4 > 2 ** 30 and not request.config.getoption("--bench-large"):
        pytest.skip(f"{n} x {d} float32 is {n * d * 4 / 2 ** 30:.1f} GiB: pass --bench-large")
    if smoke:
        n, d = min(n, 200), min(d, 256)
    db, q = ev._database(n, d, 4 if smoke else max(8, min(200, int(2e8 // (n * d)))))
    benchmark.group = f"ExactIndex single query vs numpy mat-vec + argpartition, d={d}"
    row = benchmark.pedantic(ev.ratio, args=(db, q), kwargs={"rounds": 1 if smoke else 5}, rounds=1, iterations=1)
    benchmark.extra_info.update(row)
    benchmark.extra_info.update(goal=f"<= {ev.GOAL_RATIO}x + {ev.GOAL_SLACK_MS} ms")
    print(f"\nGOAL (e) n {n:,} d {d}: ExactIndex {row['exact_ms']:.3f} ms vs numpy {row['numpy_ms']:.3f} ms = "
          f"{row['ratio']:.3f}x, {row['over_goal_ratio_ms']:+.3f} ms over {ev.GOAL_RATIO}x (target <= "
          f"{ev.GOAL_SLACK_MS} ms: {'met' if row['goal_met'] else 'not met'}); load {row['load']:.2f}")
    assert row["exact_ms"] > 0 and row["numpy_ms"] > 0
