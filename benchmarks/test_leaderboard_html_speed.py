"""The leaderboard web page for 100 runs: how long it takes to open from disk, and to build.

Run::

    python -m pytest benchmarks/test_leaderboard_html_speed.py --benchmark-only -p no:cacheprovider -s

100 generated reports (4 comparable groups of 25 runs, 200 queries each, latency parts recorded) go through
``placebench leaderboard --html``; headless Chromium (as in tests/site/test_leaderboard_browser.py) then
opens ``index.html`` from ``file://`` in a fresh page each round, until the ``load`` event (HTML, style,
script run: sort buttons and row toggles added; the figures load lazily, as a reader scrolls to them).
Reported in ``extra_info``: the navigation timing's ``loadEventEnd`` (ms from the start of navigation),
``domContentLoadedEventEnd``, the page's size and the build time, and, interleaved with it, the load of a
one-line page (what the browser itself costs on this machine right now) and the ratio of the two: on a
shared, loaded machine the absolute times grow with the load, the ratio much less; and the CPU time of the
renderer's main thread during each load (DevTools' ``ThreadTime``), which other processes do not inflate.
Target: load under 1 s, never asserted.
Skips without Playwright or a Chromium. In smoke mode (``--benchmark-disable``) 12 runs.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

playwright_api = pytest.importorskip("playwright.sync_api")

from placebench import leaderboard_table as LB  # noqa: E402
from placebench.report import Report  # noqa: E402
from placebench.site import write_site  # noqa: E402

RUNS, GROUPS, QUERIES, TARGET_MS = 100, 4, 200, 1000.0
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--no-first-run", "--disable-sync"]


def _chromium() -> str:
    for c in (os.environ.get("PLACEBENCH_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium")):
        if c and Path(c).is_file():
            return c
    pytest.skip("no Chromium: apt-get install -y chromium, or set PLACEBENCH_CHROMIUM")


def _save_runs(root: Path, n: int) -> None:
    rng = np.random.default_rng(0)
    for k in range(n):
        tolerance = 1 + k % GROUPS  # one comparable group per tolerance
        error = rng.uniform(0.05, 0.7)
        recs = []
        for i in range(QUERIES):
            right = rng.random() > error
            answer = i if right else (i + QUERIES // 2) % QUERIES
            recs.append({"episode": 0, "query": i, "answer": answer,
                         "confidence": float(rng.random() + right), "centre": i,
                         "ranking": [answer, *((answer + j) % QUERIES for j in range(7, 26))],
                         "positives": list(range(max(0, i - tolerance), min(QUERIES, i + tolerance + 1)))})
        ms = float(rng.uniform(0.5, 40.0))
        md = {"localizer": {"name": f"localizer-{k:03d}", "config": {"k": k, "dim": 256}, "version": "1"},
              "env": {"id": "placebench/Synthetic-v0", "kwargs": {"num_frames": QUERIES}},
              "dataset": {"name": "synthetic", "fingerprint": "f" * 16}, "protocol": {"name": "full"},
              "placebench_version": "0.1.0", "machine": {"cpu": "x86_64", "python": "3.11"},
              "timings": {"step_latency_ms": {"p50": ms, "p90": ms * 1.4},
                          "steps_ms": {part: {"p50": ms / 4, "p90": ms / 3}
                                       for part in ("preprocess", "network", "search", "matching")}}}
        Report.from_records(recs, n_db=QUERIES, metadata=md, tolerance=tolerance).save(root / f"run-{k:03d}")


def _cpu(cdp) -> float:
    """CPU time (ms) the page's renderer main thread has used: DevTools' ``ThreadTime`` metric, which other
    processes competing for the CPU do not inflate (wall-clock times they do)."""
    metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    return 1000.0 * metrics["ThreadTime"]


def test_page_of_100_runs_loads_from_disk(benchmark, smoke: bool, tmp_path: Path) -> None:
    n = 12 if smoke else RUNS
    _save_runs(tmp_path / "runs", n)
    t0 = time.perf_counter()
    runs = LB.load_runs([tmp_path / "runs"])
    table = LB.build_table(runs)
    index = write_site(runs, table, tmp_path / "site")
    build_s = time.perf_counter() - t0
    url = index.as_uri()
    tiny_page = tmp_path / "one-line.html"
    tiny_page.write_text("<!DOCTYPE html><title>x</title><p>x</p>\n")
    tiny = tiny_page.as_uri()
    timings: list[dict] = []
    baseline: list[dict] = []
    with playwright_api.sync_playwright() as pw:
        executable = _chromium()
        ctx = pw.chromium.launch_persistent_context(str(tmp_path / "profile"), executable_path=executable,
                                                    headless=True, args=ARGS)
        try:
            def open_page(address: str) -> dict:
                page = ctx.new_page()
                cdp = ctx.new_cdp_session(page)
                cdp.send("Performance.enable")
                before = _cpu(cdp)
                page.goto(address, wait_until="load")
                timing = page.evaluate("""() => { const n = performance.getEntriesByType('navigation')[0];
                    return {load: n.loadEventEnd, dom: n.domContentLoadedEventEnd,
                            rows: document.querySelectorAll('tbody.run').length}; }""")
                timing["cpu"] = _cpu(cdp) - before
                page.close()
                return timing

            def load() -> None:
                timings.append(open_page(url))
                baseline.append(open_page(tiny))  # interleaved: the machine's load affects both alike

            load()  # warm the browser's process and disk cache once
            timings.clear()
            baseline.clear()
            benchmark.pedantic(load, rounds=3 if smoke else 10, iterations=1)
        finally:
            ctx.close()
    assert {t["rows"] for t in timings} == {n}
    loads = sorted(t["load"] for t in timings)
    tiny_loads = sorted(t["load"] for t in baseline)
    median, tiny_median = loads[len(loads) // 2], tiny_loads[len(tiny_loads) // 2]
    benchmark.extra_info.update(
        runs=n, html_bytes=index.stat().st_size, build_s=round(build_s, 2),
        load_event_ms_median=round(median, 1), load_event_ms_max=round(loads[-1], 1),
        dom_content_loaded_ms_median=round(sorted(t["dom"] for t in timings)[len(timings) // 2], 1),
        one_line_page_load_ms_median=round(tiny_median, 1), ratio_to_one_line_page=round(median / tiny_median, 1),
        main_thread_cpu_ms_median=round(sorted(t["cpu"] for t in timings)[len(timings) // 2], 1),
        one_line_page_cpu_ms_median=round(sorted(t["cpu"] for t in baseline)[len(baseline) // 2], 1),
        target_ms=TARGET_MS, loadavg_1min=round(os.getloadavg()[0], 2))
    print(f"\n{benchmark.extra_info}")
