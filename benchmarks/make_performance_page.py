"""Regenerate docs/performance.md and its plots: ``python -m benchmarks.make_performance_page``.

Measures, in one process and one run (so the ratios compare like with like on a shared machine), with wall
*and* CPU time (``time.process_time``, all threads of the process) per call:

1. single-query exact search at 10,000 x 2560: faiss ``IndexFlatL2`` (default, one OpenMP thread, BLAS
   forced), torch ``mv``, numpy mat-vec (+ argpartition), ``ExactIndex``; faiss's per-query time in a batch;
   faiss's default in child processes with ``OMP_WAIT_POLICY`` unset and ``PASSIVE``;
2. single-query latency against database size (1k, 10k, 100k) and dimension (320 to 20480, Table 7's grid);
3. compressed first passes + exact re-rank: top-5 agreement with exact search and latency against the number
   of re-ranked candidates, on real-shaped descriptors (``benchmarks.real_descriptors`` when its cache exists,
   otherwise route-shaped synthetic vectors; the page says which);
4. approximate faiss indexes (IVF-Flat, IVF-PQ, HNSW): recall against exact search and latency;
5. the sequence matcher's steps per second at 10,000 database images (K = 5, n_q = 10);
6. the 1,000,000 x 2560 float16 memory-mapped search: *not re-run* (it writes a 4.8 GiB file, minutes);
   ``python -m benchmarks.large_database`` writes ``docs/performance_large.json``, which the page shows with its
   own date;
7. end to end (issue 15, :mod:`benchmarks.latency_page`): each torch localizer's ``localize()`` against the
   sum of its parts, idle and beside a busy process; database extraction against the bare forward;
   ``ExactIndex`` against a numpy mat-vec from 100 to 100,000 rows; the quick start's cold and warm runs.
   ``--section latency`` reruns only this section (minutes) and rewrites the page with the other sections'
   last results (``<out>/performance.json``), ``--no-quickstart`` skips the quick start (``--section
   sequence`` does the same for section 5);
8. the pytest-benchmark suite's results, if ``--pytest-json FILE`` (default ``docs/benchmarks.json``) exists.

Options: ``--quick`` (small sizes, for checking the script; writes to /tmp/placebench-performance-quick unless
``--out`` is given, and the page says QUICK), ``--replot`` (redraw the plots and the page from
``<out>/performance.json`` without measuring), ``--descriptors DIR`` (where ``benchmarks.real_descriptors``
cached its vectors), ``--no-large`` (skip 100k rows and 10240/20480 dimensions), ``--out docs``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np

from baselines.retrieval import ExactIndex

from .descriptors import DescriptorSet, random_descriptors, route_descriptors
from .retrieval_study import (
    COMPRESSED_CONFIGS,
    approximate_sweep,
    back_to_back_ms,
    compressed_sweep,
    faiss_batch_ms,
    faiss_wait_policy,
    interleaved_times,
    single_query_methods,
    single_query_table,
)

ROOT = Path(__file__).resolve().parents[1]
#: the end-to-end section's results (issue 15), next to performance.json
LATENCY_JSON = "performance_latency.json"


def machine_info() -> dict:
    """CPU model, core count, load, library versions: stated on the page with every number."""
    import faiss
    import torch

    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = f"{int(line.split()[1]) / 2**20:.0f} GiB"
    except OSError:
        pass
    blas = "unknown"
    try:
        cfg = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
        blas = f"{cfg['name']} {cfg.get('version', '')}".strip()
        arch = [w for w in str(cfg.get("openblas configuration", "")).split() if w.isalpha() and w != "OpenBLAS"]
        if arch:
            blas += f" ({', '.join(arch)})"
    except Exception:  # older numpy: no dict mode
        pass
    try:
        uptime = subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        uptime = ""
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "baselines/retrieval.py", "baselines/index", "benchmarks"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        commit += " (benchmarks or retrieval modified)" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory": mem,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "blas": blas,
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
        "faiss": faiss.__version__,
        "faiss_blas_threshold": int(faiss.cvar.distance_compute_blas_threshold),
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "torch_mkl": bool(torch.backends.mkl.is_available()),
        "faiss_omp_threads": faiss.omp_get_max_threads(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "unset"),
        "load_start": os.getloadavg(),
        "uptime_start": uptime,
        "commit": commit,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }


def sweep_sizes(sizes: list[int], dims: list[int], n_for_dims: int, queries: int, repeat: int) -> list[dict]:
    """Single-query latency of faiss default, numpy mat-vec and ExactIndex for each (n, dim)."""
    keep = ("faiss IndexFlatL2 (default)", "numpy mat-vec", "ExactIndex float32")
    rows = []
    grid = [(n, 2560) for n in sizes] + [(n_for_dims, d) for d in dims if d != 2560]
    for n, dim in grid:
        ds = random_descriptors(n, queries, dim, seed=n + dim)
        methods = single_query_methods(ds.database, diagnostics=False)
        med = interleaved_times({k: methods[k] for k in keep}, ds.queries, repeat)
        wall0, cpu0 = med["numpy mat-vec"]
        for method, (w, c) in med.items():
            rows.append(
                {
                    "n": n,
                    "dim": dim,
                    "method": method,
                    "ms": w * 1e3,
                    "cpu_ms": c * 1e3,
                    "vs_numpy": w / wall0,
                    "cpu_vs_numpy": c / max(cpu0, 1e-9),
                }
            )
        print(f"  n={n} dim={dim}: " + ", ".join(f"{m} {t[0] * 1e3:.3f} ms" for m, t in med.items()), flush=True)
        del ds, methods
    return rows


def sequence_rate(n_db: int = 10_000, steps: int = 3000, hits: tuple[int, ...] = (1, 2, 5),
                  rounds: int = 5) -> dict | None:
    """Steps per second of issue 6's incremental ConeMatcher with K = 5 hits per frame and n_q = 10 (the same
    inputs as benchmarks/test_sequence_speed.py: the true place plus 4 distinct distractors), for each
    ``cone_hits`` in ``hits`` (issue 26: 1 is the default). The variants take turns over ``rounds`` rounds
    and each keeps its best round, so the machine's drift falls on all of them alike."""
    try:
        from baselines.sequence import ConeMatcher
    except ImportError:
        return None
    rng = np.random.default_rng(0)
    true = np.minimum(np.arange(steps) * n_db // steps, n_db - 1)
    offsets = np.array([rng.choice(np.arange(1, n_db), size=4, replace=False) for _ in range(steps)])
    hit_rows = np.column_stack([true, (true[:, None] + offsets) % n_db])  # distinct per row
    sims = np.sort(rng.uniform(0.5, 2.0, size=(steps, 5)), axis=1)[:, ::-1].copy()
    best: dict[int, tuple[float, float]] = {h: (0.0, 0.0) for h in hits}
    for _ in range(rounds):
        for h in hits:
            matcher = ConeMatcher(n_db, n_q=10, cone_hits=h)
            for i in range(10):
                matcher.step(hit_rows[i], sims[i])
            c0 = time.process_time()
            t0 = time.perf_counter()
            for i in range(10, steps):
                matcher.step(hit_rows[i], sims[i])
            wall = (steps - 10) / (time.perf_counter() - t0)
            cpu = (steps - 10) / max(time.process_time() - c0, 1e-9)
            best[h] = (max(best[h][0], wall), max(best[h][1], cpu))
    by_hits = {str(h): {"steps_per_s": w, "cpu_steps_per_s": c} for h, (w, c) in best.items()}
    default = by_hits.get("1", next(iter(by_hits.values())))
    return {
        "n_db": n_db,
        "K": 5,
        "n_q": 10,
        "steps": steps - 10,
        "rounds": rounds,
        "cone_hits": by_hits,
        "steps_per_s": default["steps_per_s"],
        "cpu_steps_per_s": default["cpu_steps_per_s"],
    }


#: Issue 26's goal for the default matcher (one hit per frame); issue 6's was 10,000 with all five.
SEQUENCE_GOAL = 30_000


def _plot_sizes(rows: list[dict], n_dims: int, out: Path) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    panels = (
        (axes[0], "n", lambda r: r["dim"] == 2560, "database rows n", "dim = 2560"),
        (axes[1], "dim", lambda r: r["n"] == n_dims, "descriptor dimension", f"n = {n_dims:,}"),
    )
    for ax, key, keep, xlabel, title in panels:
        for m in methods:
            pts = sorted((r[key], r["ms"]) for r in rows if r["method"] == m and keep(r))
            if pts:
                ax.plot(*zip(*pts), marker="o", label=m)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ticks = sorted({r[key] for r in rows if keep(r)})
        ax.set_xticks(ticks, [f"{t:,}" for t in ticks], rotation=30)
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xlabel(xlabel)
        ax.set_ylabel("ms per single query (median)")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    path = out / "perf_single_query.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _plot_approximate(rows: list[dict], single: list[dict], out: Path, kind: str, n: int) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.8))
    markers = dict(zip(dict.fromkeys(r["factory"] for r in rows), "osD^v<>"))
    for factory, marker in markers.items():
        pts = [r for r in rows if r["factory"] == factory]
        ax.plot([r["ms"] for r in pts], [100 * r["recall_at_k"] for r in pts], marker=marker, ls="-", label=factory)
        for r in pts:
            up = marker in "D^<"  # alternate label sides between index families, so nearby labels do not overlap
            ax.annotate(
                r["params"],
                (r["ms"], 100 * r["recall_at_k"]),
                textcoords="offset points",
                xytext=(-5, 7) if up else (5, -11),
                ha="right" if up else "left",
                fontsize=7,
            )
    by = {r["method"]: r for r in single}
    for method, style in (("ExactIndex float32", "k--"), ("faiss IndexFlatL2 (default)", "r:")):
        if method in by:
            ax.axvline(by[method]["ms"], color=style[0], ls=style[1:], lw=1, label=f"{method} (exact)")
    ax.set_xscale("log")
    ax.set_xlabel("ms per single query (median, log scale)")
    ax.set_ylabel("recall@5 vs exact search (%)")
    ax.set_title(f"approximate faiss indexes, {n:,} x 2560 ({kind} descriptors), wall time")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    path = out / "perf_approximate.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path.name


def _plot_compressed(rows: list[dict], out: Path, kind: str, budget_ms: float, n: int) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
    handles = []
    for cfg in dict.fromkeys(r["config"] for r in rows):
        pts = [r for r in rows if r["config"] == cfg]
        axes[0].plot([r["candidates"] for r in pts], [100 * r["agreement"] for r in pts], marker="o")
        handles += axes[1].plot([r["candidates"] for r in pts], [r["ms"] for r in pts], marker="o", label=cfg)
    axes[0].axhline(99, color="k", ls="--", lw=0.8)
    axes[0].annotate(
        "goal: 99%",
        (0.01, 99),
        xycoords=("axes fraction", "data"),
        xytext=(0, -12),
        textcoords="offset points",
        fontsize=8,
    )
    axes[0].set_ylabel("queries with the exact top-5 (%)")
    refs = [axes[1].axhline(budget_ms, color="k", ls="--", lw=0.8, label=f"goal: {budget_ms} ms")]
    numpy_ms = [r["numpy_ms"] for r in rows if "numpy_ms" in r]
    if numpy_ms:
        refs.append(
            axes[1].axhline(float(np.median(numpy_ms)), color="gray", ls=":", lw=1, label="numpy mat-vec (exact bound)")
        )
    axes[1].legend(handles=refs, fontsize=8, loc="upper left")
    axes[1].set_ylabel("ms per single query (median wall time)")
    axes[1].set_yscale("log")
    ticks = sorted({r["candidates"] for r in rows})
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("re-ranked candidates")
        ax.grid(True, which="major", alpha=0.3)
    fig.legend(handles=handles, loc="lower center", ncol=min(4, len(handles)), fontsize=9, frameon=False)
    fig.suptitle(f"compressed first pass + exact re-rank, {n:,} x 2560 ({kind} descriptors)")
    fig.tight_layout(rect=(0, 0.1 if len(handles) > 4 else 0.06, 1, 1))
    path = out / "perf_compressed.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _table(rows: list[dict], cols: list[tuple[str, str, str]]) -> str:
    head = "| " + " | ".join(c[1] for c in cols) + " |\n|" + "|".join("---" for _ in cols) + "|\n"
    body = "".join(
        "| " + " | ".join(format(r[c[0]], c[2]) if c[2] else str(r[c[0]]) for c in cols) + " |\n" for r in rows
    )
    return head + body


def trim_pytest_json(src: Path, dest: Path) -> Path:
    """Copy of a pytest-benchmark JSON with only what the page shows (the raw one holds every timing)."""
    data = json.loads(src.read_text())
    keep = ("median", "mean", "min", "max", "stddev", "rounds")
    slim = {
        "datetime": data.get("datetime"),
        "machine_info": {
            "cpu": {"brand_raw": data.get("machine_info", {}).get("cpu", {}).get("brand_raw")},
            "processor": data.get("machine_info", {}).get("processor"),
        },
        "commit_info": {k: data.get("commit_info", {}).get(k) for k in ("id", "dirty")},
        "benchmarks": [
            {"group": b.get("group"), "name": b["name"], "stats": {k: b["stats"][k] for k in keep}}
            for b in data.get("benchmarks", [])
        ],
    }
    dest.write_text(json.dumps(slim, indent=1))
    return dest


def _pytest_benchmark_section(path: Path) -> list[str]:
    """A table of a pytest-benchmark JSON (``--benchmark-json``): median and mean per benchmark, by group."""
    data = json.loads(path.read_text())
    info = data.get("machine_info", {})
    rows = []
    for b in data.get("benchmarks", []):
        st = b["stats"]
        rows.append(
            {
                "group": b.get("group") or "",
                "name": b["name"],
                "median": st["median"] * 1e3,
                "mean": st["mean"] * 1e3,
                "rounds": st["rounds"],
            }
        )
    rows.sort(key=lambda r: (r["group"], r["median"]))
    return [
        "## The pytest-benchmark suite",
        "",
        f"`{path.name}`, written by the suite ({data.get('datetime', '?')[:16]} UTC, "
        f"{info.get('cpu', {}).get('brand_raw', info.get('processor', '?'))}); times in ms; compare within a group.",
        "",
        _table(
            rows,
            [
                ("group", "group", ""),
                ("name", "benchmark", ""),
                ("median", "median ms", ".3f"),
                ("mean", "mean ms", ".3f"),
                ("rounds", "rounds", "d"),
            ],
        ),
    ]


def _large_code_status(date: str) -> str:
    """Whether the code the 1M measurement ran has been committed to since (the JSON records its date)."""
    files = ["baselines/retrieval.py", "baselines/index", "benchmarks/large_database.py"]
    try:
        last = subprocess.run(
            ["git", "log", "-1", "--format=%cd", "--date=format-local:%Y-%m-%d %H:%M UTC", "--", *files],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "TZ": "UTC"},
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", *files], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "could not check whether its code changed since"
    if dirty or last > date:
        since = subprocess.run(
            ["git", "log", "--format=%h %s", f"--since={date.replace(' UTC', '')} +0000", "--", *files],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        commits = (
            "; ".join("`{}` {}".format(*line.split(" ", 1)) for line in since.splitlines() if " " in line)
            or f"last commit {last}"
        )
        return f"NOTE: {' / '.join(files)} changed since: {commits}{'; uncommitted edits' if dirty else ''}"
    return f"{' and '.join(f'`{f}`' for f in files)} unchanged since (last commit {last})"


def _holds(ok: bool) -> str:
    return "**yes**" if ok else "**no**"


def fastest_at_99(rows: list[dict]) -> dict | None:
    """The compressed-sweep row of goal (b): the fastest setting with the exact top-5 on >= 99% of queries."""
    ok = [r for r in rows if r["agreement"] >= 0.99]
    return min(ok, key=lambda r: r["ms"]) if ok else None


def write_page(results: dict, out: Path, pytest_json: Path | None = None) -> Path:
    m = results["machine"]
    single = results["single"]
    by = {r["method"]: r for r in single}
    ex, fd = by["ExactIndex float32"], by["faiss IndexFlatL2 (default)"]
    f1, fb = by.get("faiss IndexFlatL2 (1 thread)"), by.get("faiss IndexFlatL2 (BLAS forced)")
    faiss_ratio = fd["ms"] / ex["ms"]
    faiss_cpu_ratio = fd["cpu_ms"] / ex["cpu_ms"]
    comp = results["compressed"]
    best = fastest_at_99(comp)
    seq = results.get("sequence")
    large = results.get("large")
    quick = results.get("quick")

    goals = [
        {
            "goal": f"(a) single exact query, {results.get('single_rows', 10_000):,} x 2560: ExactIndex / numpy",
            "target": "<= 1.1",
            "wall": f"{ex['vs_numpy']:.2f}",
            "cpu": f"{ex['cpu_vs_numpy']:.2f}",
            "holds": f"wall {_holds(ex['vs_numpy'] <= 1.1)}, CPU {_holds(ex['cpu_vs_numpy'] <= 1.1)}",
        },
        {
            "goal": "(a) faiss IndexFlatL2 single-query default / ExactIndex",
            "target": ">= 3",
            "wall": f"{faiss_ratio:.1f}",
            "cpu": f"{faiss_cpu_ratio:.1f}",
            "holds": f"wall {_holds(faiss_ratio >= 3)}, CPU {_holds(faiss_cpu_ratio >= 3)}",
        },
    ]
    if best is not None:
        goals.append(
            {
                "goal": f"(b) compressed + re-rank ({best['config']}, {best['candidates']} candidates): ms per "
                f"query at >= 99% exact top-5 ({100 * best['agreement']:.1f}%)",
                "target": "<= 0.6 ms",
                "wall": f"{best['ms']:.3f} ms ({best['vs_numpy']:.2f}x numpy)",
                "cpu": f"{best['cpu_ms']:.3f} ms",
                "holds": f"wall {_holds(best['ms'] <= 0.6)}, CPU {_holds(best['cpu_ms'] <= 0.6)}",
            }
        )
        b2b = results.get("compressed_back_to_back")
        if b2b is not None:
            goals.append(
                {
                    "goal": f"(b) the same, {b2b['queries']} single queries answered back to back (a stream: warm "
                    "caches, no pause; best of 3 passes)",
                    "target": "<= 0.6 ms",
                    "wall": f"{b2b['ms']:.3f} ms ({b2b['ms'] / b2b['numpy_ms']:.2f}x numpy, "
                    f"{b2b['numpy_ms']:.2f} ms)",
                    "cpu": "",
                    "holds": f"wall {_holds(b2b['ms'] <= 0.6)}",
                }
            )
    else:
        goals.append(
            {
                "goal": "(b) compressed + re-rank at >= 99% exact top-5",
                "target": "<= 0.6 ms",
                "wall": "no setting reached 99%",
                "cpu": "",
                "holds": _holds(False),
            }
        )
    if seq:
        goal = SEQUENCE_GOAL if "cone_hits" in seq else 10_000  # results of before issue 26: all five hits
        what = "cone_hits = 1" if "cone_hits" in seq else "every hit"
        goals.append(
            {
                "goal": f"(c) sequence matcher steps/s at {seq['n_db']:,} db, K = 5, n_q = 10, {what}",
                "target": f">= {goal:,}",
                "wall": f"{seq['steps_per_s']:,.0f} ({seq['steps_per_s'] / goal:.1f}x the goal)",
                "cpu": f"{seq['cpu_steps_per_s']:,.0f}",
                "holds": f"wall {_holds(seq['steps_per_s'] >= goal)}, CPU {_holds(seq['cpu_steps_per_s'] >= goal)}",
            }
        )
    if large:
        goals.append(
            {
                "goal": f"(d) {large['rows']:,} x {large['dim']} {large['dtype']} memory-mapped, exact search "
                f"(measured {large['date']})",
                "target": f"within {large['limit_gib']:.0f} GiB",
                "wall": f"peak RSS {large['peak_rss_gib']:.2f} GiB under RLIMIT_AS {large['limit_gib']:.0f} GiB",
                "cpu": "",
                "holds": _holds(large["peak_rss_gib"] <= large["limit_gib"] and large["exact_equal"]),
            }
        )

    lines = ["# Performance", ""]
    if quick:
        lines += ["**QUICK MODE (`--quick`): small sizes, a check of the script, not the numbers of the goals.**", ""]
    lines += [
        "Regenerate this page (tables, plots, numbers) with one command from the repository root:",
        "",
        "```",
        "nice -n 5 python -m benchmarks.make_performance_page          # 8-13 minutes on 2 cores (load 4-15)",
        "python -m benchmarks.make_performance_page --section latency  # only section 7 (end to end): minutes",
        "python -m benchmarks.make_performance_page --section sequence # only section 5 (sequence matcher): seconds",
        "python -m benchmarks.make_performance_page --quick            # a few minutes: checks the script",
        "python -m benchmarks.make_performance_page --replot           # redraw from docs/performance.json",
        "```",
        "",
        "Its inputs: `python -m benchmarks.real_descriptors` (the NetVLAD descriptors of section 3, cached in",
        "/tmp/placebench-bench; about 15 minutes) and `python -m benchmarks.large_database` (section 6; writes",
        "and deletes a 4.8 GiB file, about 10 minutes). The pytest-benchmark suite is separate:",
        "`python -m pytest benchmarks --benchmark-only -p no:cacheprovider` (add `--bench-large` for 100k",
        "rows and 10240/20480 dimensions; `--benchmark-json=FILE` and then `--pytest-json FILE` here put its",
        "results in the last section); `python -m pytest benchmarks --benchmark-disable -q` runs every",
        "benchmark once on small inputs (a smoke test).",
        "",
        f"**Machine:** {m['cpu']}, {m['cores']} cores, {m['memory']} RAM; Python {m['python']}; numpy {m['numpy']}"
        f" with {m['blas']} (threads: {m['openblas_threads']}); faiss-cpu {m['faiss']} ({m['faiss_omp_threads']}"
        f" OpenMP threads, `OMP_WAIT_POLICY` {m['omp_wait_policy']}, `distance_compute_blas_threshold` "
        f"{m['faiss_blas_threshold']:,}); torch {m['torch']} ({m['torch_threads']} threads, MKL "
        f"{'yes' if m['torch_mkl'] else 'no'}). Code at commit {m['commit']}.",
        "",
        f"**Run:** {m['date']}. Load: `{m.get('uptime_start', '')}` at the start; load average "
        f"{m['load_end'][0]:.1f} / {m['load_end'][1]:.1f} / {m['load_end'][2]:.1f} at the end. The machine is "
        "shared (other jobs ran meanwhile; a load above the core count means every timing includes waiting for "
        "a core), so every goal is a **ratio measured in the same interleaved loop**: each query is answered by "
        "every method in turn, repeated, and the median per method is reported (an untimed 3 ms pause after "
        "every call keeps one method's spinning OpenMP threads, faiss's or torch's, from slowing the next). "
        "Wall time is what a user waits; "
        "CPU time (`time.process_time`, all threads of the process) is less sensitive to the load and shows "
        "threads that spin.",
        "",
        "## Goals",
        "",
        _table(
            goals,
            [
                ("goal", "goal", ""),
                ("target", "target", ""),
                ("wall", "measured (wall)", ""),
                ("cpu", "CPU time", ""),
                ("holds", "holds", ""),
            ],
        ),
        f"## 1. Single exact query, {results.get('single_rows', 10_000):,} x 2560 float32 (random unit vectors)",
        "",
        _table(
            single,
            [
                ("method", "method", ""),
                ("ms", "wall ms / query", ".3f"),
                ("vs_numpy", "x numpy (wall)", ".2f"),
                ("cpu_ms", "CPU ms / query", ".3f"),
                ("cpu_vs_numpy", "x numpy (CPU)", ".2f"),
            ],
        ),
        f"faiss `IndexFlatL2` on a batch of {results['batch_queries']} queries: "
        f"{results['faiss_batch_ms']:.3f} ms per query (a batch average: the regime of the paper's 0.62 ms; "
        "one query cannot be answered faster than one read of the 102 MB database, which is the mat-vec).",
        "",
        "**Why single faiss queries are slow here.** faiss parallelises exhaustive search over *queries*: one",
        "query runs a sequential SIMD distance loop over the 10,000 rows on one core, without BLAS",
        "(`exhaustive_L2sqr_seq`, below `distance_compute_blas_threshold`), while OpenBLAS's `sgemv` (numpy's",
        "mat-vec, `ExactIndex`) streams the database on every core.",
    ]
    if f1 and fb:
        lines += [
            f"Measured in the same loop: faiss's default ({m['faiss_omp_threads']} OpenMP threads) takes "
            f"{fd['ms'] / f1['ms']:.2f}x the wall time and {fd['cpu_ms'] / f1['cpu_ms']:.2f}x the CPU time of the"
            " same search with `faiss.omp_set_num_threads(1)`: "
            + (
                "the OpenMP threading of a single query adds CPU work (idle threads spinning, synchronisation) "
                "instead of speed, and on a loaded machine that extra work also waits for cores."
                if fd["cpu_ms"] > 1.3 * f1["cpu_ms"]
                else (
                    "the second thread speeds it up."
                    if fd["ms"] < 0.8 * f1["ms"]
                    else "threading makes little difference in this run."
                )
            )
            + f" Even single-threaded, faiss takes {f1['ms'] / by['numpy mat-vec']['ms']:.2f}x the mat-vec's wall"
            " time: its per-row distance loop is slower than OpenBLAS's sgemv kernel.",
            f"Forcing the BLAS path (`distance_compute_blas_threshold = 1`: a one-row sgemm) gives "
            f"{fb['ms'] / fd['ms']:.2f}x the default's wall time.",
        ]
    wp = results.get("wait_policy")
    if wp:
        lines += [
            "",
            "faiss's default single query in separate processes (the wait policy must be set before the OpenMP",
            "runtime loads), each with its own numpy mat-vec as the yardstick:",
            "",
            _table(
                wp,
                [
                    ("policy", "OMP_WAIT_POLICY", ""),
                    ("faiss_ms", "faiss wall ms", ".2f"),
                    ("faiss_cpu_ms", "faiss CPU ms", ".2f"),
                    ("numpy_ms", "numpy wall ms", ".2f"),
                    ("numpy_cpu_ms", "numpy CPU ms", ".2f"),
                    ("faiss_vs_numpy", "faiss / numpy (wall)", ".2f"),
                ],
            ),
        ]
    lines += [
        "",
        "`ExactIndex` therefore computes `||d||^2 - 2 q.d` with one OpenBLAS `sgemv` over the contiguous float32",
        "database (`||d||^2` precomputed in float64), selects with `np.partition`, and re-ranks in float64 only the",
        "rows within a proven float32 rounding-error bound of the k-th (typically k rows), so its answer is the",
        "brute-force answer exactly, ties broken by the lowest index (tests/baselines/test_retrieval.py checks",
        "this for every path). faiss is still used where it is good: batches, compressed scans, IVF/HNSW.",
        "On an oversubscribed machine a threaded OpenBLAS sgemv waits for a worker thread that has no core (see",
        "the `numpy mat-vec (1 OpenBLAS thread)` row), so `ExactIndex`'s default `blas_threads='auto'` runs the",
        "single-query scan of a database of at most 32 MiB as single-threaded BLAS row blocks while the",
        "1-minute load average is at least the number of cores (larger scans are bandwidth-bound and gain more",
        "from the second core than they lose waiting); the `blas_threads=all` / `one` rows force either way."
        + (
            f" In this run the load average was {results['single_load'][0]:.1f} on {m['cores']} cores when this"
            f" section started; the {results.get('single_rows', 10_000):,} x 2560 database "
            f"({results.get('single_rows', 10_000) * 2560 * 4 / 1e6:.0f} MB) is "
            + (
                "above the 32 MiB limit of the single-threaded mode, so `auto` ran the threaded scan here (the"
                " small sizes of section 2 ran single-threaded whenever the load was at least the core count)."
                if results.get("single_rows", 10_000) * 2560 * 4 > 1 << 25
                else "within the 32 MiB limit, so `auto` followed the load average."
            )
            if "single_load" in results
            else ""
        ),
        "",
        "## 2. Single-query latency against database size and dimension",
        "",
        f"Random unit vectors; left: dim 2560; right: n = {results['n_for_dims']:,} (the dimensions of Table 7)."
        " Median wall time. Where numpy's line is flat for small databases while faiss's and ExactIndex's fall,"
        " that is the threaded OpenBLAS sgemv waiting for a worker thread on the loaded machine (section 1);"
        " ExactIndex's `blas_threads='auto'` scans databases up to 32 MiB single-threaded under such load.",
        "",
        "![single query latency](perf_single_query.png)",
        "",
        _table(
            results["sizes"],
            [
                ("n", "n", ","),
                ("dim", "dim", "d"),
                ("method", "method", ""),
                ("ms", "wall ms / query", ".3f"),
                ("vs_numpy", "x numpy (wall)", ".2f"),
                ("cpu_ms", "CPU ms", ".3f"),
            ],
        ),
        "## 3. Compressed first pass + exact re-rank (beating the paper online)",
        "",
        f"Descriptors: **{results['compressed_kind']}** ({results['compressed_note']}). "
        f"{results.get('compressed_rows', 10_000):,} x 2560 database,"
        f" {results['compressed_queries']} queries for the agreement, {results.get('compressed_timed', 60)} of them"
        " timed; agreement = fraction of queries whose top-5 *set* equals exact search's; the re-ranked"
        " distances are exact float64 distances. `pq MxYfs`: faiss fast-scan product quantizer, M sub-vectors"
        " of 4 bits (SIMD look-up-table scan); `prefix P float32`: BLAS scan of the first P PCA coordinates"
        " (the leading, highest-variance ones); `binary`: sign bits of the mean-centred vector, Hamming scan;"
        " `int8`/`float16`: faiss scalar quantizers.",
        "",
        "![compressed first pass](perf_compressed.png)",
        "",
        _table(
            comp,
            [
                ("config", "first pass", ""),
                ("candidates", "candidates", "d"),
                ("agreement", "top-5 agreement", ".3f"),
                ("ms", "wall ms / query", ".3f"),
                ("vs_numpy", "x numpy (wall)", ".2f"),
                ("cpu_ms", "CPU ms", ".3f"),
                ("build_s", "build s", ".1f"),
            ],
        ),
    ]
    if best is not None:
        lines += [
            f"**Goal: <= 0.6 ms per single query with the exact top-5 on >= 99% of queries.** Fastest setting "
            f"reaching 99%: `{best['config']}` with {best['candidates']} candidates, "
            f"{100 * best['agreement']:.1f}% agreement at {best['ms']:.3f} ms wall ({best['cpu_ms']:.3f} ms CPU), "
            f"{best['vs_numpy']:.2f}x the numpy mat-vec measured in the same loop, i.e. "
            f"{1 / best['vs_numpy']:.1f}x faster than the exact bandwidth bound"
            + (
                " (the 0.6 ms target holds)."
                if best["ms"] <= 0.6
                else " (the 0.6 ms target does NOT hold in this run; the numpy mat-vec took "
                f"{best['numpy_ms']:.1f} ms in the same loop, against about 2.2 ms measured on this machine when"
                " the issue was filed, so 0.6 ms is about 0.27x the mat-vec there; at that speed this setting's"
                f" {best['vs_numpy']:.2f}x would be about {best['vs_numpy'] * 2.2:.2f} ms: an extrapolation from"
                " the ratio, not a measurement)."
            )
            + " Use it as `ExactIndex(db, storage=..., candidates=...)`.",
            "",
        ]
        b2b = results.get("compressed_back_to_back")
        if b2b is not None:
            lines += [
                f"The same setting answering {b2b['queries']} queries back to back (a stream of single queries, "
                f"as a localizer issues them at full rate; best of 3 passes, the mat-vec measured the same way): "
                f"**{b2b['ms']:.3f} ms per query**, {b2b['ms'] / b2b['numpy_ms']:.2f}x the mat-vec's "
                f"{b2b['numpy_ms']:.2f} ms (the 0.6 ms target "
                + ("holds" if b2b["ms"] <= 0.6 else "does NOT hold")
                + "). The table's loop pauses 3 ms before every call, so each query starts on an idle core with "
                "cold caches; that costs the sub-millisecond compressed query a few tenths of a millisecond, a "
                "fixed cost the mat-vec pays as well. The single-query path is one faiss call (`IndexRefine`: the "
                "fast-scan PQ pass, then the candidates re-ranked against a float16 copy of the database) made "
                "exact by per-row float16 rounding bounds and a float64 re-rank of the few rows they leave.",
                "",
            ]
    lines += [
        "## 4. Approximate faiss indexes (large databases)",
        "",
        "Same descriptors, `baselines.retrieval.ApproximateIndex(db, factory, nprobe=..., ef_search=...)`."
        " `recall@1`: the approximate top-1 is the exact top-1; `recall@5`: mean overlap of the top-5 sets;"
        " `top-5 agreement`: identical sets. Build time includes training (one thread on <= 2 cores).",
        "",
        "![approximate indexes](perf_approximate.png)",
        "",
        _table(
            results["approximate"],
            [
                ("factory", "factory string", ""),
                ("params", "search params", ""),
                ("recall_at_1", "recall@1", ".3f"),
                ("recall_at_k", "recall@5", ".3f"),
                ("agreement", "top-5 agreement", ".3f"),
                ("ms", "wall ms / query", ".3f"),
                ("vs_numpy", "x numpy", ".2f"),
                ("build_s", "build s", ".1f"),
            ],
        ),
    ]
    if seq and "cone_hits" in seq:
        lines += [
            "## 5. Sequence matcher",
            "",
            f"`baselines.sequence.ConeMatcher.step` at {seq['n_db']:,} database images, K = {seq['K']} retrieved "
            f"hits per frame (the true place + 4 distinct distractors), n_q = {seq['n_q']}, {seq['steps']:,} "
            f"steps, the best of {seq['rounds']} interleaved rounds per setting. The cone counts each frame's top "
            "`cone_hits` hits (issue 26; default 1, the authors' counting); with few entries in its window it "
            "runs in plain Python, bit for bit the numpy form, since numpy's per-call cost dominates there. "
            f"Goal: {SEQUENCE_GOAL:,} steps/s with the default; the paper: 40 frames/s.",
            "",
            "| cone_hits | steps/s (wall) | per CPU-second |",
            "|---|---|---|",
            *(f"| {h}{' (default)' if h == '1' else ''} | {r['steps_per_s']:,.0f} | {r['cpu_steps_per_s']:,.0f} |"
              for h, r in seq["cone_hits"].items()),
            "",
        ]
    elif seq:
        lines += [
            "## 5. Sequence matcher",
            "",
            f"`baselines.sequence.ConeMatcher.step` (issue 6) at {seq['n_db']:,} database images, K = {seq['K']} "
            f"hits per frame (the true place + 4 distinct distractors), n_q = {seq['n_q']}, {seq['steps']:,} "
            f"steps: **{seq['steps_per_s']:,.0f} steps/s** wall ({seq['cpu_steps_per_s']:,.0f} per CPU-second);"
            f" goal 10,000 ({seq['steps_per_s'] / 1e4:.1f}x); the paper: 40 frames/s.",
            "",
        ]
    if large:
        lines += [
            "## 6. 1,000,000 x 2560 float16 database, memory-mapped",
            "",
            f"**Measured {large['date']}, not re-run by this command** ({_large_code_status(large['date'])}; rerun"
            " with `nice -n 5 python -m benchmarks.large_database`, which overwrites docs/performance_large.json). "
            f"A {large['file_gib']:.2f} GiB .npy of float16 unit vectors, written in batches by "
            f"`write_descriptors` ({large['write_s']:.0f} s), opened with `load_descriptors` (`mmap_mode='r'`) in "
            f"a child process whose address space is capped at {large['limit_gib']:.0f} GiB ({large['limit']}: "
            "mapping, libraries and buffers included, harder than an RSS limit), and searched with `ExactIndex` "
            f"in chunks of {large['chunk_rows']:,} rows: norms pass {large['build_s']:.0f} s, "
            f"{large['single_query_s']:.1f} s per single exact query ({large['gb_per_s']:.2f} GB/s of file: "
            "disk- and load-bound), batch of "
            f"{large['batch']} queries {large['batch_s']:.0f} s; **peak RSS {large['peak_rss_gib']:.2f} GiB** "
            f"(VmHWM, counting the mapped file pages); answers equal to an independent chunked float64 brute force "
            f"on {large['checked']} queries: {large['exact_equal']}. Load average at the end "
            f"{large['load_end'][0]:.1f} on {large['cores']} cores.",
            "",
            "Cached descriptors are memory-mapped, not loaded whole: the unified localizer writes its database",
            "descriptors with `write_descriptors` (streamed per extraction batch) and reopens them with",
            "`load_descriptors(path, mmap=True)`; `ExactIndex` searches a float32 memmap in place (no copy) and",
            "any other dtype in row chunks.",
            "",
        ]
    latency_path = out / LATENCY_JSON
    if latency_path.is_file():
        from benchmarks.latency_page import section_lines

        lines += section_lines(json.loads(latency_path.read_text()))
    if pytest_json is not None and pytest_json.is_file():
        slim = out / "benchmarks.json"
        if pytest_json.resolve() != slim.resolve() or pytest_json.stat().st_size > 200_000:
            pytest_json = trim_pytest_json(pytest_json, slim)
        lines += _pytest_benchmark_section(pytest_json)
    lines += ["Raw numbers: [performance.json](performance.json).", ""]
    path = out / "performance.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    return path


def _plots(results: dict, out: Path) -> None:
    if (out / LATENCY_JSON).is_file():
        from benchmarks.latency_page import plot

        plot(json.loads((out / LATENCY_JSON).read_text()), out)
    _plot_sizes(results["sizes"], results["n_for_dims"], out)
    n = results.get("compressed_rows", 10_000)
    _plot_compressed(results["compressed"], out, results["compressed_kind"], 0.6, n)
    _plot_approximate(results["approximate"], results["single"], out, results["compressed_kind"], n)


def run_latency(out: Path, *, quick: bool, quickstart: bool, parts: tuple[str, ...] | None = None,
                exact_max_gib: float = 1.0) -> dict:
    """The end-to-end section only (issue 15; :mod:`benchmarks.latency_page`); writes ``<out>/{LATENCY_JSON}``."""
    from benchmarks.latency_page import measure_section
    from placebench.atomic import atomic_write

    out.mkdir(parents=True, exist_ok=True)

    def save(partial: dict) -> None:
        atomic_write(out / LATENCY_JSON, json.dumps(partial, indent=1, default=float).encode())

    previous = json.loads((out / LATENCY_JSON).read_text()) if parts and (out / LATENCY_JSON).is_file() else None
    lat = measure_section(quick=quick, quickstart=quickstart, checkpoint=save, max_gib=exact_max_gib,
                          **({"parts": parts, "previous": previous} if parts else {}))
    save(lat)
    return lat


def run(out: Path, *, quick: bool, descriptors_dir: Path | None, large_sizes: bool, pytest_json: Path | None,
        quickstart: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {"machine": machine_info(), "quick": quick}
    n_main, n_queries = (3_000, 20) if quick else (10_000, 60)
    print("single query, 10k x 2560", flush=True)
    ds = random_descriptors(n_main, max(n_queries, 200), 2560, seed=7)
    results["single_rows"] = n_main
    results["single_load"] = os.getloadavg()
    results["single"] = single_query_table(ds.database, ds.queries[:n_queries], repeat=2 if quick else 4)
    results["batch_queries"] = 200
    results["faiss_batch_ms"] = faiss_batch_ms(ds.database, ds.queries[:200])
    del ds
    print("faiss wait policy (child processes)", flush=True)
    results["wait_policy"] = faiss_wait_policy(n_main, 2560, 10 if quick else 30)
    print("sizes and dimensions", flush=True)
    if quick:
        sizes, dims, n_dims = [500, 2000], [320, 1280], 1000
    else:
        sizes = [1_000, 10_000, 100_000] if large_sizes else [1_000, 10_000]
        dims = [320, 640, 1280, 2560, 5120, 10240, 20480] if large_sizes else [320, 640, 1280, 2560, 5120]
        n_dims = 10_000
    results["sizes"] = sweep_sizes(sizes, dims, n_dims, queries=n_queries // 2, repeat=2)
    results["n_for_dims"] = n_dims
    print("compressed first passes", flush=True)
    real = None
    if descriptors_dir is not None and (descriptors_dir / "netvlad_route_db.npy").is_file():
        real = DescriptorSet(
            np.load(descriptors_dir / "netvlad_route_db.npy"),
            np.load(descriptors_dir / "netvlad_route_q.npy"),
            "netvlad-route",
        )
        meta = json.loads((descriptors_dir / "netvlad_route.json").read_text())
        cfg = meta["config"]
        results["compressed_note"] = (
            f"PCA-whitened NetVLAD vectors of {cfg['frames']:,} synthetic-route database frames and "
            f"{cfg['queries']} query frames (preset hard, {cfg['image_size'][0]}x{cfg['image_size'][1]} px), "
            "random-initialised unified network (MobileNetV2; BatchNorm statistics and the 64 NetVLAD clusters "
            f"fitted on the database by the localizer's own recipe) at {cfg['input_size']} px input, "
            f"{meta['raw_dim']:,}-d NetVLAD -> {meta['pca_dim']:,}-d PCA with the paper's sigma^-1/2 whitening "
            f"fitted on {cfg['fit_rows']:,} database descriptors, L2-normalised; no trained model exists here: "
            "`python -m benchmarks.real_descriptors`"
        )
    if real is None or quick:
        real = route_descriptors(n_main, 100 if quick else 300, 2560, seed=0)
        results["compressed_note"] = (
            "route-shaped synthetic vectors (`benchmarks.descriptors.route_descriptors`:"
            " smooth low-rank trajectory + noise, sigma^-1/2 PCA-whitened)"
            + ("; quick mode" if quick else "; the NetVLAD cache was not found")
        )
    results["compressed_kind"] = real.kind
    results["compressed_rows"] = len(real.database)
    results["compressed_queries"] = len(real.queries)
    configs = (
        (("pq 64x4fs", "pq", {"pq_m": 64}), ("prefix 320 float32", "prefix", {"prefix_dim": 320})) if quick else None
    )
    kwargs = {"configs": configs} if configs else {}
    cands = (25, 100, 400) if quick else (25, 50, 100, 150, 200, 400, 800)
    results["compressed_timed"] = 20 if quick else 60
    results["compressed"] = compressed_sweep(
        real, candidates=cands, timed_queries=results["compressed_timed"], repeat=2, **kwargs
    )
    best = fastest_at_99(results["compressed"])
    if best is not None:  # the goal's setting again, as a stream of single queries (no pause between them)
        storage, kw = {label: (st, kw) for label, st, kw in (configs or COMPRESSED_CONFIGS)}[best["config"]]
        index = ExactIndex(real.database, storage, candidates=best["candidates"], **kw)
        db = real.database
        timed = real.queries[: results["compressed_timed"] * 3]
        ms = back_to_back_ms({"numpy mat-vec": lambda q: db @ q, "compressed": lambda q: index.search(q, 5)}, timed)
        results["compressed_back_to_back"] = {"config": best["config"], "candidates": best["candidates"],
                                              "queries": len(timed), "ms": ms["compressed"],
                                              "numpy_ms": ms["numpy mat-vec"]}
        print(f"  back to back: {best['config']} / {best['candidates']}: {ms['compressed']:.3f} ms, numpy mat-vec "
              f"{ms['numpy mat-vec']:.3f} ms", flush=True)
        del index
    print("approximate indexes", flush=True)
    approx_cfg = (("IVF16,Flat", {"nprobe": 4}), ("HNSW16,Flat", {"ef_search": 32})) if quick else None
    results["approximate"] = approximate_sweep(
        real, **({"configs": approx_cfg} if approx_cfg else {}), timed_queries=20 if quick else 60
    )
    del real
    print("sequence matcher", flush=True)
    results["sequence"] = sequence_rate(2_000 if quick else 10_000, 500 if quick else 5000)
    large_path = ROOT / "docs" / "performance_large.json"
    if large_path.is_file():
        results["large"] = json.loads(large_path.read_text())
    run_latency(out, quick=quick, quickstart=quickstart)
    results["machine"]["load_end"] = os.getloadavg()
    (out / "performance.json").write_text(json.dumps(results, indent=1, default=float))
    _plots(results, out)
    write_page(results, out, pytest_json)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Regenerate docs/performance.md and its plots.")
    parser.add_argument(
        "--out", type=Path, default=None, help="default: docs/ (quick: /tmp/placebench-performance-quick)"
    )
    parser.add_argument("--quick", action="store_true", help="small sizes: check the script, not the numbers")
    parser.add_argument("--replot", action="store_true", help="redraw plots and page from <out>/performance.json")
    parser.add_argument(
        "--descriptors",
        type=Path,
        default=Path("/tmp/placebench-bench"),
        help="folder of benchmarks.real_descriptors' cache (NetVLAD route descriptors)",
    )
    parser.add_argument("--no-large", action="store_true", help="skip the 100k-row and 10240/20480-d sizes")
    parser.add_argument("--section", choices=("all", "latency", "sequence"), default="all",
                        help="'latency': rerun only the end-to-end section (a few minutes), 'sequence': only the "
                             "sequence matcher (seconds); either rewrites the page with the other sections' last "
                             "results from <out>/performance.json")
    parser.add_argument("--latency-parts", default=None, metavar="PART[,PART...]",
                        help="with --section latency: measure only these of steps, extraction, exact, quickstart and "
                             "keep the others (dated) from <out>/performance_latency.json")
    parser.add_argument("--exact-max-gib", type=float, default=1.0, metavar="GIB",
                        help="with --section latency: the largest float32 database of the ExactIndex-vs-mat-vec part "
                             "(default 1; 8 also runs 100,000 x 4096 and 100,000 x 20,480, about 3 more minutes)")
    parser.add_argument("--no-quickstart", action="store_true",
                        help="skip the quick start's cold and warm runs (about 2 minutes on idle cores)")
    parser.add_argument(
        "--pytest-json",
        type=Path,
        default=ROOT / "docs" / "benchmarks.json",
        help="pytest-benchmark JSON (--benchmark-json) to tabulate on the page, if it exists",
    )
    args = parser.parse_args(argv)
    out = args.out or (Path("/tmp/placebench-performance-quick") if args.quick else ROOT / "docs")
    if args.replot or args.section in ("latency", "sequence"):
        previous = out / "performance.json"
        if not previous.is_file():
            source = ROOT / "docs" / "performance.json"
            if args.section == "all" or not source.is_file():
                parser.error(f"{previous} does not exist: run the whole page once first")
            previous = source
        results = json.loads(previous.read_text())
        if args.section == "latency" and not args.replot:
            parts = tuple(p.strip() for p in args.latency_parts.split(",")) if args.latency_parts else None
            from benchmarks.latency_page import SECTION_PARTS

            if parts and not set(parts) <= set(SECTION_PARTS):
                parser.error(f"--latency-parts: unknown part(s) {sorted(set(parts) - set(SECTION_PARTS))}; known: "
                             f"{', '.join(SECTION_PARTS)}")
            run_latency(out, quick=args.quick, quickstart=not args.no_quickstart, parts=parts,
                        exact_max_gib=args.exact_max_gib)
        if previous.parent != out:
            (out / "performance.json").write_text(previous.read_text())
        if args.section == "sequence" and not args.replot:
            results["sequence"] = sequence_rate(2_000 if args.quick else 10_000, 500 if args.quick else 5000)
            (out / "performance.json").write_text(json.dumps(results, indent=1, default=float))
        _plots(results, out)
        write_page(results, out, args.pytest_json)
    else:
        run(
            out,
            quick=args.quick,
            descriptors_dir=args.descriptors,
            large_sizes=not args.no_large,
            pytest_json=args.pytest_json,
            quickstart=not args.no_quickstart,
        )
    print(f"wrote {out / 'performance.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
