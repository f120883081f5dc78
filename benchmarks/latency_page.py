"""The end-to-end section of docs/performance.md (issue 15): measured here, written by make_performance_page.

:func:`measure_section` runs, in this order and in this process (quick start runs in child processes):

1. :func:`benchmarks.latency.run_all`: each localizer's ``localize()`` against the sum of its own parts,
   synthetic route at 224 and a 120x160 image tree, idle and beside one busy process (goals a, b);
2. :func:`benchmarks.latency.measure_extraction`: database extraction against the bare batched forward (c);
3. :func:`benchmarks.exact_vs_matvec.sweep`: ``ExactIndex`` single query against a numpy mat-vec (e);
4. :func:`benchmarks.quickstart_timing.quickstart_times`: the quick start's cold and warm wall times (c).

:func:`section_lines` and :func:`plot` turn the results into the page's markdown and ``perf_latency.png``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

from benchmarks import exact_vs_matvec

__all__ = ["measure_section", "plot", "section_lines"]

GOAL_A, GOAL_B, GOAL_C = 1.15, 1.3, 0.9
#: goal e as issue 23 states it: ExactIndex within GOAL_E x the numpy side plus GOAL_E_SLACK_MS
GOAL_E, GOAL_E_SLACK_MS = exact_vs_matvec.GOAL_RATIO, exact_vs_matvec.GOAL_SLACK_MS
PARTS = ("preprocess", "network", "search", "matching")


#: the parts of the section, in the order they run
SECTION_PARTS: tuple[str, ...] = ("steps", "extraction", "exact", "quickstart")


def measure_section(*, quick: bool = False, quickstart: bool = True, max_gib: float = 1.0,
                    checkpoint: Callable[[dict[str, Any]], None] | None = None,
                    parts: tuple[str, ...] = SECTION_PARTS, previous: dict[str, Any] | None = None) -> dict[str, Any]:
    """Every measurement of the section (module docstring), with the load average around each;
    ``checkpoint(results so far)`` after each part (so an interrupted run still leaves its finished parts).
    ``parts`` limits what is measured; the other parts are kept from ``previous`` (an earlier run's results),
    each with the date and load average of its own run (``part_runs``)."""
    save = checkpoint or (lambda _: None)
    previous = previous or {}
    from benchmarks import latency

    now = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    out: dict[str, Any] = {"date": now, "quick": quick, "load_start": os.getloadavg(), "part_runs": {}}
    for part in SECTION_PARTS:  # what is not measured now comes from the previous run, dated
        if part not in parts and part in previous:
            out[part] = previous[part]
            out["part_runs"][part] = (previous.get("part_runs") or {}).get(part) or {
                "date": previous.get("date"), "load": list(previous.get("load_start") or [])}
    out.setdefault("steps", [])
    out.setdefault("extraction", [])
    out.setdefault("exact", [])

    def done(part: str) -> None:
        out["part_runs"][part] = {"date": now, "load": list(os.getloadavg())}
        out["load_end"] = os.getloadavg()
        save(out)

    if "steps" in parts:
        print("end-to-end step latency (goals a, b)", flush=True)
        out["steps"] = [asdict(r) for r in latency.run_all(quick=quick)]
        done("steps")
    if "extraction" in parts:
        print("database extraction vs bare forward (goal c)", flush=True)
        database, _ = latency.synthetic_episode(32 if quick else 64, 1)
        out["extraction"] = []
        for name in latency.LOCALIZERS:
            row = latency.measure_extraction(latency.make_localizer(name), database, rounds=2 if quick else 3)
            print(f"  {name}: {row['extraction_images_per_s']:.1f} img/s vs {row['forward_images_per_s']:.1f} "
                  f"img/s = {row['ratio']:.3f}", flush=True)
            out["extraction"].append(row)
        done("extraction")
    if "exact" in parts:
        print("ExactIndex single query vs numpy mat-vec (goal e)", flush=True)
        sizes = (100, 1_000) if quick else exact_vs_matvec.SIZES
        out["exact"] = exact_vs_matvec.sweep(sizes, max_gib=max_gib, rounds=3 if quick else 5)
        done("exact")
    if "quickstart" in parts and quickstart and not quick:
        print("quick start, cold and warm (goal c)", flush=True)
        from benchmarks.quickstart_timing import quickstart_times

        out["quickstart"] = quickstart_times()
        done("quickstart")
    out["load_end"] = os.getloadavg()
    return out


def _fmt_ratio(value: float, goal: float, below: bool = True) -> str:
    ok = value <= goal if below else value >= goal
    return f"{value:.2f} ({'**yes**' if ok else '**no**'})"


def section_lines(lat: dict[str, Any], number: int = 7) -> list[str]:
    """Markdown of the section from :func:`measure_section`'s results."""
    lines = [f"## {number}. End to end: one online step against the sum of its parts (issue 15)", ""]
    if lat.get("quick"):
        lines += ["**QUICK MODE: small databases, a check of the script, not the goals' numbers.**", ""]
    ls, le = lat["load_start"], lat["load_end"]
    runs = lat.get("part_runs") or {}
    when = "; ".join(f"{part} {r['date']} (load {r['load'][0]:.1f})" for part, r in runs.items() if r.get("load"))
    lines += [
        f"Measured by `python -m benchmarks.make_performance_page --section latency` (this section only, a few "
        f"minutes; the full page command runs it too; `--latency-parts exact` and so on re-measure one part and "
        f"keep the others). When each part was measured (UTC) and the 1-minute load average then: "
        f"{when or lat['date']}; load {ls[0]:.1f} at the start of the last run, {le[0]:.1f} at its end, on "
        f"{os.cpu_count()} cores: with a load above the core count every timing includes waiting for a core, "
        "and only the ratios measured in the same interleaved loop mean much.",
        "",
        "Each localizer (`unified` with random weights, `unified-imagenet`, `gem-lite0`, `alexnet-fc6` with "
        "random weights; `gem-lite0` and `alexnet-fc6` with cone sequence matching) is built on the database, "
        "then every round times `localize()` on the next 6 of 24 query frames, then each of its parts **alone, "
        "back to back** over the same frames (all the preprocessing, then every forward, every search, every "
        "matching step); 24 short rounds interleave the two sides finely, since this shared machine's speed "
        "drifts by about 15% over tens of seconds. Each part runs with the thread sizes `localize()` gives it "
        "(`baselines.threads.OnlineThreads`: torch at 1 "
        "thread for preprocessing and matching; the forward on every core the other processes leave free; the "
        "search on 1 BLAS thread and 1 faiss thread, and `unified`'s exact scan on torch's pool at the forward's "
        "count, `ExactIndex(scan=\"torch\")`). Every torch localizer runs with glibc's allocator keeping large "
        "freed blocks (`baselines.allocator`: without it a batched forward maps and faults in every large "
        "activation anew). The parts alone run with warm caches; inside a step the network's forward has just "
        "evicted the database and the matcher's state, which is most of what the step costs above its parts. "
        "*Parts* is the sum of the four parts' own p50 (p90). "
        "Beside a busy process (a Python `while True` loop in a child process), the parts alone are timed at "
        "1 thread and at every core and the faster is kept (goal b's \"best of its parts\").",
        "",
        "![step latency against its parts](perf_latency.png)",
        "",
        "| dataset | localizer | load | step p50 ms | parts p50 ms | x (a/b) | step p90 ms | parts p90 ms | x p90 |"
        " network threads | preprocess / network / search / matching p50 ms, alone | the same inside the step |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in lat["steps"]:
        goal = GOAL_B if r["busy"] else GOAL_A
        parts = " / ".join(f"{r['parts_p50'].get(p, float('nan')):.2f}" for p in PARTS)
        inside = " / ".join(f"{(r.get('step_parts_p50') or {}).get(p, float('nan')):.2f}" for p in PARTS)
        lines.append(
            f"| {r['dataset']} | {r['localizer']} | {'busy' if r['busy'] else 'idle'} ({r['load_before']:.1f}) | "
            f"{r['localize_p50']:.2f} | {r['sum_p50']:.2f} | {_fmt_ratio(r['ratio_p50'], goal)} | "
            f"{r['localize_p90']:.2f} | {r['sum_p90']:.2f} | "
            f"{_fmt_ratio(r['ratio_p90'], goal) if not r['busy'] else format(r['ratio_p90'], '.2f')} | "
            f"{r['part_threads'].get('network', '')} | {parts} | {inside} |")
    lines += [
        "",
        "*x (a/b)*: step p50 / parts p50, against 1.15 idle (goal a: p50 and p90) and 1.3 beside the busy process "
        "(goal b: p50). *load*: the 1-minute load average when that row started (the busy process adds about 1; "
        "the benchmark's own two threads add up to 2). *Inside the step*: each part's p50 as `localize()` itself "
        "timed it (`last_timings()`); in the plot the step's bar is stacked from them, its top grey part the time "
        "outside the four parts.",
        "",
        "**Database extraction (goal c: >= 0.9x).** The localizer's own batched extraction from decoded uint8 "
        "frames in memory (preprocessing, forward, normalisation; `unified` crops each frame as uint8 and "
        "normalises the batch in one pass, and preprocesses the next batch in a background thread only when the "
        "forward leaves a core free) against the bare batched forward of the same network on batches "
        "preprocessed beforehand, interleaved, best of the rounds:",
        "",
        "| localizer | images | batch | extraction img/s | bare forward img/s | ratio | load |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in lat["extraction"]:
        lines.append(f"| {e['localizer']} | {e['images']} | {e['batch_size']} | {e['extraction_images_per_s']:.1f} | "
                     f"{e['forward_images_per_s']:.1f} | {_fmt_ratio(e['ratio'], GOAL_C, below=False)} | "
                     f"{e['load_before']:.1f} |")
    qs = lat.get("quickstart")
    lines += [""]
    if qs:
        c, w = qs["cold"], qs["warm"]
        lines += [
            "**The quick start** (`placebench run unified-imagenet --out DIR` in a fresh process with an empty "
            "`PLACEBENCH_CACHE`, then again; 500 database + 626 query frames at 224; goal: cold <= 60 s and warm "
            "<= 30 s on 2 idle cores):",
            "",
            "| run | wall s | build s | step p50 ms | step p90 ms | network p50 ms | search p50 ms | "
            "load before / after |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for kind, q in (("cold (cluster fit + every descriptor)", c), ("warm (fit and descriptors cached)", w)):
            st, sp = q.get("step_latency_ms") or {}, q.get("steps_ms") or {}
            lines.append(f"| {kind} | {q['wall_s']:.1f} | {q['build_s']:.1f} | {st.get('p50', float('nan')):.1f} | "
                         f"{st.get('p90', float('nan')):.1f} | {sp.get('network', {}).get('p50', float('nan')):.1f} | "
                         f"{sp.get('search', {}).get('p50', float('nan')):.1f} | {q['load_before']:.1f} / "
                         f"{q['load_after']:.1f} |")
        lines.append("")
    else:
        lines += ["The quick start's cold and warm runs were not measured in this run (`--quick` or "
                  "`--no-quickstart`).", ""]
    lines += [
        f"**ExactIndex single query against a numpy mat-vec + `argpartition` (goal e: within {GOAL_E}x + "
        f"{GOAL_E_SLACK_MS} ms).** The same float32 unit vectors, queries near database rows, interleaved rounds "
        "back to back (no pause), best round of each; numpy's answer is an unsorted, inexact top-5, ExactIndex's "
        "the exact sorted one (its exact float64 distances of the rows within the float32 error bound, at least "
        "5, are what remains above the mat-vec at small n):",
        "",
        f"| n | d | numpy ms | ExactIndex ms | ratio | ms over {GOAL_E}x (goal <= {GOAL_E_SLACK_MS}) | "
        "median round ratio | load |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for e in lat["exact"]:
        if "skipped" in e:
            lines.append(f"| {e['n']:,} | {e['d']} | | | not run: {e['skipped']} | | | |")
        else:
            over = e["exact_ms"] - GOAL_E * e["numpy_ms"]
            lines.append(f"| {e['n']:,} | {e['d']} | {e['numpy_ms']:.3f} | {e['exact_ms']:.3f} | {e['ratio']:.2f} | "
                         f"{over:+.3f} (**{'yes' if over <= GOAL_E_SLACK_MS else 'no'}**) | "
                         f"{e['median_round_ratio']:.2f} | {e['load']:.1f} |")
    lines.append("")
    return lines


def plot(lat: dict[str, Any], out: Path) -> str:
    """``perf_latency.png``: per dataset, per localizer, the step p50 beside its stacked parts, idle and busy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    datasets = list(dict.fromkeys(r["dataset"] for r in lat["steps"]))
    names = list(dict.fromkeys(r["localizer"] for r in lat["steps"]))
    colours = {"preprocess": "#9ecae1", "network": "#3182bd", "search": "#fd8d3c", "matching": "#74c476"}
    fig, axes = plt.subplots(1, len(datasets), figsize=(6.5 * len(datasets), 5.2), squeeze=False)
    for ax, ds in zip(axes[0], datasets):
        x = 0.0
        ticks, labels = [], []
        for name in names:
            for busy in (False, True):
                r = next((r for r in lat["steps"] if r["dataset"] == ds and r["localizer"] == name
                          and r["busy"] == busy), None)
                if r is None:
                    continue
                inside = r.get("step_parts_p50") or {}
                ax.bar(x, r["localize_p50"], width=0.38, color="#444444",
                       label="localize() p50 (above its parts: outside them)" if x == 0 else None,
                       hatch="//" if busy else None, edgecolor="white")
                low = 0.0
                for p in PARTS if inside else ():  # the step's own parts, as it timed them
                    v = min(inside.get(p, 0.0), max(r["localize_p50"] - low, 0.0))
                    ax.bar(x, v, bottom=low, width=0.38, color=colours[p], alpha=0.75,
                           hatch="//" if busy else None, edgecolor="white")
                    low += v
                bottom = 0.0
                for p in PARTS:
                    v = r["parts_p50"].get(p, 0.0)
                    ax.bar(x + 0.4, v, bottom=bottom, width=0.38, color=colours[p],
                           label=f"{p} p50 (left: inside the step; right: alone)" if x == 0 else None,
                           hatch="//" if busy else None,
                           edgecolor="white")
                    bottom += v
                ax.text(x + 0.2, max(r["localize_p50"], bottom) * 1.02, f"{r['ratio_p50']:.2f}x", ha="center",
                        fontsize=8)
                ticks.append(x + 0.2)
                labels.append(f"{name} {'busy' if busy else 'idle'}")
                x += 1.1
            x += 0.4
        ax.set_xticks(ticks, labels, fontsize=7, rotation=35, ha="right")
        ax.set_ylabel("ms per frame (p50)")
        ax.set_title(f"{ds}: step vs sum of its parts (hatched: beside a busy process)", fontsize=9)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    path = out / "perf_latency.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
