"""Regenerate docs/performance.md and its plots: ``python -m benchmarks.make_performance_page``.

Measures, in one process and one run (so the ratios compare like with like on a shared machine):

1. single-query exact search at 10,000 x 2560: faiss ``IndexFlatL2`` (default and one thread), numpy mat-vec,
   numpy mat-vec + argpartition, ``ExactIndex``; and faiss's per-query time in a batch of queries;
2. single-query latency against database size (1k, 10k, 100k) and dimension (320 to 20480, Table 7's grid);
3. compressed first passes + exact re-rank: top-5 agreement with exact search and latency against the number
   of re-ranked candidates, on real-shaped descriptors (``benchmarks.real_descriptors`` when its cache exists,
   otherwise route-shaped synthetic vectors; the page says which);
4. approximate faiss indexes (IVF-Flat, IVF-PQ, HNSW): recall against exact search and latency;
5. the sequence matcher's steps per second at 10,000 database images (K = 5, n_q = 10);
6. the 1,000,000 x 2560 float16 memory-mapped search, if ``benchmarks.large_database`` has written its result.

Options: ``--quick`` (small sizes, for checking the script), ``--descriptors DIR`` (where
``benchmarks.real_descriptors`` cached its vectors), ``--out docs``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from .descriptors import DescriptorSet, random_descriptors, route_descriptors
from .retrieval_study import (
    approximate_sweep,
    compressed_sweep,
    faiss_batch_ms,
    interleaved_median,
    single_query_methods,
    single_query_table,
)

ROOT = Path(__file__).resolve().parents[1]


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
        cfg = np.show_config(mode="dicts")
        blas = f"{cfg['Build Dependencies']['blas']['name']} {cfg['Build Dependencies']['blas'].get('version', '')}"
    except Exception:  # older numpy: no dict mode
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory": mem,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "blas": blas,
        "faiss": faiss.__version__,
        "torch": torch.__version__,
        "faiss_omp_threads": faiss.omp_get_max_threads(),
        "load_start": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }


def sweep_sizes(sizes: list[int], dims: list[int], n_for_dims: int, queries: int, repeat: int) -> list[dict]:
    """Single-query latency of faiss default, numpy mat-vec and ExactIndex for each (n, dim)."""
    keep = ("faiss IndexFlatL2 (default)", "numpy mat-vec", "ExactIndex float32")
    rows = []
    grid = [(n, 2560) for n in sizes] + [(n_for_dims, d) for d in dims if d != 2560]
    for n, dim in grid:
        ds = random_descriptors(n, queries, dim, seed=n + dim)
        methods = {k: v for k, v in single_query_methods(ds.database).items() if k in keep}
        med = interleaved_median(methods, ds.queries, repeat)
        for method, t in med.items():
            rows.append({"n": n, "dim": dim, "method": method, "ms": t * 1e3, "vs_numpy": t / med["numpy mat-vec"]})
        print(f"  n={n} dim={dim}: " + ", ".join(f"{m} {t * 1e3:.3f} ms" for m, t in med.items()), flush=True)
        del ds, methods
    return rows


def sequence_rate(n_db: int = 10_000, steps: int = 3000) -> dict | None:
    """Steps per second of issue 6's incremental ConeMatcher with K = 5 hits per frame and n_q = 10."""
    try:
        from baselines.sequence import ConeMatcher
    except ImportError:
        return None
    rng = np.random.default_rng(0)
    true = np.minimum(np.arange(steps) * n_db // steps, n_db - 1)
    offsets = np.array([rng.choice(np.arange(1, n_db), size=4, replace=False) for _ in range(steps)])
    hits = np.column_stack([true, (true[:, None] + offsets) % n_db])  # distinct per row
    sims = np.sort(rng.uniform(0.5, 2.0, size=(steps, 5)), axis=1)[:, ::-1].copy()
    matcher = ConeMatcher(n_db, n_q=10)
    for i in range(10):
        matcher.step(hits[i], sims[i])
    t0 = time.perf_counter()
    for i in range(10, steps):
        matcher.step(hits[i], sims[i])
    dt = time.perf_counter() - t0
    return {"n_db": n_db, "K": 5, "n_q": 10, "steps": steps - 10, "steps_per_s": (steps - 10) / dt}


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


def _plot_compressed(rows: list[dict], out: Path, kind: str, budget_ms: float) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for cfg in dict.fromkeys(r["config"] for r in rows):
        pts = [r for r in rows if r["config"] == cfg]
        axes[0].plot([r["candidates"] for r in pts], [100 * r["agreement"] for r in pts], marker="o", label=cfg)
        axes[1].plot([r["candidates"] for r in pts], [r["ms"] for r in pts], marker="o", label=cfg)
    axes[0].axhline(99, color="k", ls="--", lw=0.8)
    axes[0].set_ylabel("queries with the exact top-5 (%)")
    axes[1].axhline(budget_ms, color="k", ls="--", lw=0.8)
    axes[1].set_ylabel("ms per single query (median)")
    axes[1].set_yscale("log")
    ticks = sorted({r["candidates"] for r in rows})
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("re-ranked candidates")
        ax.grid(True, which="major", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"compressed first pass + exact re-rank, 10,000 x 2560 ({kind} descriptors)")
    fig.tight_layout()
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


def write_page(results: dict, out: Path) -> Path:
    m = results["machine"]
    single = results["single"]
    by = {r["method"]: r for r in single}
    faiss_ratio = by["faiss IndexFlatL2 (default)"]["ms"] / by["ExactIndex float32"]["ms"]
    comp = results["compressed"]
    best = [r for r in comp if r["agreement"] >= 0.99]
    best_row = min(best, key=lambda r: r["ms"]) if best else None
    lines = [
        "# Performance",
        "",
        "Regenerate this page (tables, plots, numbers) with `python -m benchmarks.make_performance_page`",
        "(about 10-20 minutes on 2 cores); the pytest-benchmark suite is `python -m pytest benchmarks/",
        "--benchmark-only` (add `--bench-large` for 100k rows and 10240/20480 dimensions).",
        "",
        f"**Machine:** {m['cpu']}, {m['cores']} cores, {m['memory']} RAM; Python {m['python']}, numpy "
        f"{m['numpy']} ({m['blas']}), faiss-cpu {m['faiss']} ({m['faiss_omp_threads']} OpenMP threads), torch "
        f"{m['torch']}. Run {m['date']}; load average at start {m['load_start'][0]:.1f}, at end "
        f"{m['load_end'][0]:.1f} (the machine is shared: absolute times are noisy, so every goal is stated as "
        "a ratio measured in the same interleaved loop: each query is answered by every method in turn and the "
        "median per method is reported).",
        "",
        "## Single exact query, 10,000 x 2560 float32",
        "",
        _table(single, [("method", "method", ""), ("ms", "ms / query", ".3f"), ("vs_numpy", "x numpy mat-vec", ".2f")]),
        f"faiss `IndexFlatL2` on a batch of {results['batch_queries']} queries: "
        f"{results['faiss_batch_ms']:.3f} ms per query (a batch average, the regime of the paper's 0.62 ms).",
        "",
        f"**Goal: within 1.1x of one numpy mat-vec, at least 3x faster than faiss's single-query default.** "
        f"ExactIndex: {by['ExactIndex float32']['vs_numpy']:.2f}x the mat-vec, {faiss_ratio:.1f}x faster than "
        "faiss's default.",
        "",
        "Why faiss is slow for one query here: `IndexFlatL2.search` with one query does not call BLAS (its BLAS",
        "path is for many queries; forcing it with `faiss.cvar.distance_compute_blas_threshold = 1` runs a",
        "1-row sgemm that is no faster) and it parallelises over *queries*, so a single query runs a",
        "one-core distance loop (the 1-thread row shows the same time: OpenMP is not the cause, the missing",
        "mat-vec and the second core are). `ExactIndex` runs one OpenBLAS `sgemv` over the contiguous",
        "float32 database (both cores, memory-bandwidth bound) for `||d||^2 - 2 q.d` with `||d||^2`",
        "precomputed, selects with `np.partition`, and re-ranks in float64 only the rows within a proven",
        "rounding-error bound of the k-th (typically k rows), so its answer equals brute force exactly.",
        "",
        "![single query latency](perf_single_query.png)",
        "",
        _table(
            results["sizes"],
            [
                ("n", "n", "d"),
                ("dim", "dim", "d"),
                ("method", "method", ""),
                ("ms", "ms / query", ".3f"),
                ("vs_numpy", "x numpy", ".2f"),
            ],
        ),
        "## Compressed first pass + exact re-rank (beating the paper online)",
        "",
        f"Descriptors: **{results['compressed_kind']}** ({results['compressed_note']}). 10,000 x 2560 database,"
        f" {results['compressed_queries']} queries; agreement = fraction of queries whose top-5 *set* equals exact"
        " search's; the re-ranked distances are exact float64 distances.",
        "",
        "![compressed first pass](perf_compressed.png)",
        "",
        _table(
            comp,
            [
                ("config", "first pass", ""),
                ("candidates", "candidates", "d"),
                ("agreement", "top-5 agreement", ".3f"),
                ("ms", "ms / query", ".3f"),
                ("vs_numpy", "x numpy mat-vec", ".2f"),
                ("build_s", "build s", ".1f"),
            ],
        ),
    ]
    if best_row is not None:
        lines += [
            f"**Goal: <= 0.6 ms per single query with the exact top-5 on >= 99% of queries.** Fastest setting "
            f"reaching 99%: `{best_row['config']}` with {best_row['candidates']} candidates, "
            f"{100 * best_row['agreement']:.1f}% agreement at {best_row['ms']:.3f} ms "
            f"({best_row['vs_numpy']:.2f}x the numpy mat-vec measured in the same loop, i.e. "
            f"{1 / best_row['vs_numpy']:.1f}x faster than the exact bandwidth bound).",
            "",
        ]
    lines += [
        "## Approximate faiss indexes (large databases)",
        "",
        "Same descriptors. `recall@1`: the approximate top-1 is the exact top-1; `recall@5`: mean overlap of",
        "the top-5 sets; `top-5 agreement`: identical sets.",
        "",
        _table(
            results["approximate"],
            [
                ("factory", "factory string", ""),
                ("params", "search params", ""),
                ("recall_at_1", "recall@1", ".3f"),
                ("recall_at_k", "recall@5", ".3f"),
                ("agreement", "top-5 agreement", ".3f"),
                ("ms", "ms / query", ".3f"),
                ("vs_numpy", "x numpy", ".2f"),
                ("build_s", "build s", ".1f"),
            ],
        ),
    ]
    seq = results.get("sequence")
    if seq:
        lines += [
            "## Sequence matcher",
            "",
            f"`baselines.sequence.ConeMatcher.step` at {seq['n_db']:,} database images, K = {seq['K']}, "
            f"n_q = {seq['n_q']}: **{seq['steps_per_s']:,.0f} steps/s** (goal 10,000; the paper: 40 frames/s).",
            "",
        ]
    large = results.get("large")
    if large:
        lines += [
            "## 1,000,000 x 2560 float16 database, memory-mapped",
            "",
            f"`python -m benchmarks.large_database` (run {large['date']}): a {large['file_gib']:.2f} GiB .npy of "
            f"float16 descriptors opened with `mmap_mode='r'`, searched with `ExactIndex` in chunks of "
            f"{large['chunk_rows']:,} rows: {large['single_query_s']:.2f} s per single exact query "
            f"({large['gb_per_s']:.2f} GB/s of file scanned), batch of {large['batch']} queries "
            f"{large['batch_s']:.1f} s; index build (norms) {large['build_s']:.1f} s; **peak RSS "
            f"{large['peak_rss_gib']:.2f} GiB** (limit 8 GiB); results equal to an independent chunked brute "
            f"force on {large['checked']} queries: {large['exact_equal']}. The file was deleted afterwards.",
            "",
        ]
    lines += ["Raw numbers: [performance.json](performance.json).", ""]
    path = out / "performance.md"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines))
    os.replace(tmp, path)
    return path


def run(out: Path, *, quick: bool, descriptors_dir: Path | None, large_sizes: bool) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {"machine": machine_info(), "quick": quick}
    n_main, n_queries = (3_000, 20) if quick else (10_000, 60)
    print("single query, 10k x 2560", flush=True)
    ds = random_descriptors(n_main, max(n_queries, 200), 2560, seed=7)
    results["single"] = single_query_table(ds.database, ds.queries[:n_queries], repeat=2 if quick else 4)
    results["batch_queries"] = 200
    results["faiss_batch_ms"] = faiss_batch_ms(ds.database, ds.queries[:200])
    del ds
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
        results["compressed_note"] = (
            f"PCA-whitened NetVLAD vectors of {meta['config']['frames']:,} synthetic-route database frames and "
            f"{meta['config']['queries']} query frames (preset hard), random-initialised unified network "
            f"(MobileNetV2, BatchNorm and NetVLAD clusters fitted on the database) at {meta['config']['input_size']}"
            f" px input, PCA fitted on {meta['config']['fit_rows']} database descriptors; no trained model exists"
            " here: `python -m benchmarks.real_descriptors`"
        )
    if real is None or quick:
        real = route_descriptors(n_main, 100 if quick else 300, 2560, seed=0)
        results["compressed_note"] = (
            "route-shaped synthetic vectors (`benchmarks.descriptors.route_descriptors`:"
            " smooth low-rank trajectory + noise, sigma^-1/2 PCA-whitened); the"
            " NetVLAD cache was not found"
        )
    if quick:
        real = DescriptorSet(real.database[:n_main], real.queries[:100], real.kind)
    results["compressed_kind"] = real.kind
    results["compressed_queries"] = len(real.queries)
    configs = (
        (("pq 64x4fs", "pq", {"pq_m": 64}), ("prefix 320 float32", "prefix", {"prefix_dim": 320})) if quick else None
    )
    kwargs = {"configs": configs} if configs else {}
    cands = (25, 100, 400) if quick else (25, 50, 100, 150, 200, 400, 800)
    results["compressed"] = compressed_sweep(
        real, candidates=cands, timed_queries=20 if quick else 60, repeat=2, **kwargs
    )
    print("approximate indexes", flush=True)
    approx_cfg = (("IVF16,Flat", {"nprobe": 4}), ("HNSW16,Flat", {"ef_search": 32})) if quick else None
    results["approximate"] = approximate_sweep(
        real, **({"configs": approx_cfg} if approx_cfg else {}), timed_queries=20 if quick else 60
    )
    print("sequence matcher", flush=True)
    results["sequence"] = sequence_rate(2_000 if quick else 10_000, 500 if quick else 5000)
    large_path = out / "performance_large.json"
    if large_path.is_file():
        results["large"] = json.loads(large_path.read_text())
    results["machine"]["load_end"] = os.getloadavg()
    (out / "performance.json").write_text(json.dumps(results, indent=1, default=float))
    _plot_sizes(results["sizes"], results["n_for_dims"], out)
    _plot_compressed(results["compressed"], out, results["compressed_kind"], 0.6)
    write_page(results, out)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Regenerate docs/performance.md and its plots.")
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    parser.add_argument("--quick", action="store_true", help="small sizes: check the script, not the numbers")
    parser.add_argument(
        "--descriptors",
        type=Path,
        default=Path("/tmp/placebench-bench"),
        help="folder of benchmarks.real_descriptors' cache (NetVLAD route descriptors)",
    )
    parser.add_argument("--no-large", action="store_true", help="skip the 100k-row and 10240/20480-d sizes")
    args = parser.parse_args(argv)
    run(args.out, quick=args.quick, descriptors_dir=args.descriptors, large_sizes=not args.no_large)
    print(f"wrote {args.out / 'performance.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
