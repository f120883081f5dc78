"""Bookkeeping of a large sweep plan: what ``sweep.json`` costs per cell state change (issue 21, item 9).

Run::

    python -m pytest benchmarks/test_sweep_bookkeeping.py --benchmark-only -p no:cacheprovider -s

``test_ten_thousand_cell_plan``: a 10,000-cell plan through the whole bookkeeping of a sweep, without
running any cell: :meth:`SweepState.new` and the first :meth:`~SweepState.save`, ``running`` then ``done``
(with timings and metrics) for every cell (20,000 changes, each one appended log line), a
:meth:`SweepState.load` (what ``--status`` does mid-sweep: replays the log) and the final save. Target:
seconds (it was O(cells^2): every change rewrote and fsynced the whole file, ~90 GB written for this plan).

``test_per_change_cost_against_a_full_rewrite``: the same change sequence on a 300-cell plan, recorded
against the former scheme (the whole ``sweep.json`` written atomically on every change) in the same run,
as a ratio. Nothing is asserted on time (a loaded machine must not fail the suite); the figures are in
``extra_info``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from placebench.atomic import atomic_write
from placebench.sweep.cells import Cell
from placebench.sweep.state import SweepState

TIMINGS = {"construct_s": 0.01, "evaluate_s": 0.5, "save_s": 0.02, "total_s": 0.53, "wall_s": 0.6}
METRICS = {"precision": 0.5, "recall": 0.25, "max_f1": 0.4, "auprc": 0.3}


def _plan(n: int) -> list[Cell]:
    return [Cell(localizer="pixel-nn", args={"k": i % 7}, env_args={"num_frames": 40}, reset_seed=i)
            for i in range(n)]


def _bookkeeping(out: Path, cells: list[Cell]) -> SweepState:
    state = SweepState.new(out, cells, spec="grid.toml", engine={"name": "ray"})
    state.save()
    for c in state.data["cells"]:
        state.update(c["id"], state="running", error=None)
        state.update(c["id"], state="done", resumed=False, timings=TIMINGS, metrics=METRICS)
    assert SweepState.load(out).counts()["done"] == len(cells)
    state.save(finished=True)
    return state


def _full_rewrite(out: Path, cells: list[Cell]) -> None:
    """The former scheme: every change rewrites the whole file (atomic_write: temp file, fsync, rename)."""
    state = SweepState.new(out, cells, spec="grid.toml", engine={"name": "ray"})
    path = out / "sweep-full.json"
    for c in state.data["cells"]:
        for fields in ({"state": "running"}, {"state": "done", "timings": TIMINGS, "metrics": METRICS}):
            state.cell(c["id"]).update(fields)
            atomic_write(path, json.dumps(state.data, indent=1) + "\n")


def test_ten_thousand_cell_plan(benchmark, tmp_path: Path) -> None:
    n = 500 if benchmark.disabled else 10_000  # smoke mode (--benchmark-disable): the body once, small
    cells = _plan(n)
    counter = iter(range(1000))
    state = benchmark.pedantic(lambda: _bookkeeping(tmp_path / f"r{next(counter)}", cells), rounds=3,
                               iterations=1)
    assert state.counts()["done"] == n
    log_bytes = state.log_path.stat().st_size
    benchmark.extra_info.update(cells=n, changes=2 * n, sweep_json_bytes=state.path.stat().st_size,
                                log_bytes_after_final_save=log_bytes)


def test_per_change_cost_against_a_full_rewrite(benchmark, tmp_path: Path) -> None:
    n = 30 if benchmark.disabled else 300
    cells = _plan(n)
    rounds = []
    for r in range(2):  # interleaved, so both schemes see the same machine load
        t0 = time.perf_counter()
        _bookkeeping(tmp_path / f"log{r}", cells)
        t1 = time.perf_counter()
        _full_rewrite(tmp_path / f"full{r}", cells)
        rounds.append((t1 - t0, time.perf_counter() - t1))
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)
    log_s, full_s = min(a for a, _ in rounds), min(b for _, b in rounds)
    benchmark.extra_info.update(cells=n, log_s=round(log_s, 3), full_rewrite_s=round(full_s, 3),
                                ratio_full_over_log=round(full_s / log_s, 1))
    print(f"\n{n} cells, {2 * n} changes: appended log {log_s:.2f} s, full rewrite per change {full_s:.2f} s "
          f"({full_s / log_s:.0f}x)")
