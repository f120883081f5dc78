"""``placebench sweep`` on Ray: per-cell overhead against a plain run, and the speed-up of 2 workers.

Run::

    python -m pytest benchmarks/test_sweep_speed.py --benchmark-only -p no:cacheprovider -s

- ``test_per_cell_overhead``: one tiny cell (``pixel-nn``, 20 frames of 32 x 32) through the sweep path
  (``run_cells``: a Ray task, ``sweep.json`` written at start and end) against the same cell run plainly in
  this process (:func:`placebench.sweep.cells.run_cell`: ``evaluate`` + ``Report.save``, what ``placebench
  run`` does). Ray is started and its workers warmed before timing. Target: overhead <= 1 s.
- ``test_parallel_speedup``: 8 CPU-bound cells (:class:`placebench.sweep.testing.BusyLocalizer`, single
  threaded) on a 2-CPU local Ray instance, two in flight, against the same 8 cells one at a time through the
  same engine (Ray runs workers at nice 15; the same cells in a nice-0 loop in this process are recorded as
  ``in_process_s``). Target: sweep wall time <= 0.6 x sequential.

Targets are reported in ``extra_info`` with the 1-minute load average, never asserted: a loaded machine
must not fail the suite. On Linux with ``kernel.sched_autogroup_enabled = 1`` and other sessions saturating
the CPU, this session's processes (driver and Ray workers) share one autogroup's CPU share, so the speed-up
cannot show until the machine is otherwise idle.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from placebench.sweep.cells import Cell, run_cell  # noqa: E402
from placebench.sweep.engine import EngineConfig, run_cells, start_engine  # noqa: E402
from placebench.sweep.state import SweepState  # noqa: E402
from placebench.thread_pools import configure_threads  # noqa: E402

TINY = {"num_frames": 20, "image_size": [32, 32]}
OVERHEAD_TARGET_S, SPEEDUP_TARGET = 1.0, 0.6


@pytest.fixture(scope="module")
def engine():
    if ray.is_initialized():
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             object_store_memory=200 * 1024 * 1024)
    yield start_engine(EngineConfig())
    ray.shutdown()


def sweep_cells(cells: list[Cell], out: Path, engine: dict) -> float:
    """Wall time of running ``cells`` through the sweep path (Ray tasks + sweep.json updates)."""
    state = SweepState.new(out, cells, spec="bench", engine=engine)
    state.save()
    failed: list[str] = []
    t0 = time.perf_counter()
    run_cells(cells, out, engine, on_start=lambda c: state.update(c.id, state="running"),
              on_done=lambda c, info: state.update(c.id, state="done"),
              on_fail=lambda c, e: failed.append(e))
    wall = time.perf_counter() - t0
    assert not failed, failed
    return wall


def test_per_cell_overhead(benchmark, engine, tmp_path: Path, smoke: bool) -> None:
    cell = Cell(localizer="pixel-nn", env_args=dict(TINY))
    configure_threads(1)
    rounds = 1 if smoke else 5
    sweep_cells([cell, Cell(localizer="pixel-nn", env_args=dict(TINY), seed=1)], tmp_path / "warm", engine)
    plain: list[float] = []
    swept: list[float] = []

    def one_pair() -> None:  # a plain run and a one-cell sweep back to back (same load)
        k = len(plain)
        t0 = time.perf_counter()
        run_cell(cell, tmp_path / f"plain{k}")
        plain.append(time.perf_counter() - t0)
        swept.append(sweep_cells([cell], tmp_path / f"sweep{k}", engine))

    benchmark.pedantic(one_pair, rounds=rounds, iterations=1)
    overheads = sorted(s - p for s, p in zip(swept, plain))
    overhead = overheads[len(overheads) // 2]
    benchmark.extra_info.update(plain_s=[round(v, 3) for v in plain], sweep_s=[round(v, 3) for v in swept],
                                overhead_median_s=round(overhead, 3), target_s=OVERHEAD_TARGET_S,
                                goal_met=None if smoke else overhead <= OVERHEAD_TARGET_S,
                                load_avg_1min=round(os.getloadavg()[0], 2), cpus=os.cpu_count())
    print(f"\n{benchmark.extra_info}")


def test_parallel_speedup(benchmark, engine, tmp_path: Path, smoke: bool) -> None:
    work, pairs = (20, 1) if smoke else (1500, 2)
    cells = [Cell(localizer="placebench.sweep.testing:BusyLocalizer", args={"work": work}, env_args=dict(TINY),
                  seed=s) for s in range(8)]
    configure_threads(1)
    load_before = os.getloadavg()[0]
    sweep_cells(cells[:2], tmp_path / "warm", engine)  # warm both workers (imports) before timing
    sequential: list[float] = []
    parallel: list[float] = []

    one_at_a_time = {**engine, "max_parallel": 1}
    in_process: list[float] = []

    def one_pair() -> None:
        # sequential and parallel back to back, so both see the same load from other processes. The sequential
        # run goes through the same engine with one cell in flight: Ray runs its workers at nice 15, so on a
        # machine loaded by others a nice-0 loop in this process is not a like-for-like baseline (it is
        # recorded too, as in_process_s)
        k = len(sequential)
        t0 = time.perf_counter()
        for cell in cells:
            run_cell(cell, tmp_path / f"in_process{k}" / cell.id)
        in_process.append(time.perf_counter() - t0)
        sequential.append(sweep_cells(cells, tmp_path / f"sequential{k}", one_at_a_time))
        parallel.append(sweep_cells(cells, tmp_path / f"sweep{k}", engine))

    benchmark.pedantic(one_pair, rounds=pairs, iterations=1)
    ratios = sorted(p / q for p, q in zip(parallel, sequential))
    ratio = ratios[len(ratios) // 2] if len(ratios) % 2 else sum(ratios[len(ratios) // 2 - 1:][:2]) / 2
    benchmark.extra_info.update(in_process_s=[round(v, 3) for v in in_process],
                                sequential_s=[round(v, 3) for v in sequential],
                                sweep_s=[round(v, 3) for v in parallel], ratios=[round(r, 3) for r in ratios],
                                ratio_median=round(ratio, 3), target_ratio=SPEEDUP_TARGET,
                                goal_met=None if smoke else ratio <= SPEEDUP_TARGET,
                                load_avg_1min_before=round(load_before, 2),
                                load_avg_1min_after=round(os.getloadavg()[0], 2), cpus=os.cpu_count())
    print(f"\n{benchmark.extra_info}")
