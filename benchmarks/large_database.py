"""The 1,000,000 x 2560 float16 memory-mapped database: searchable within 8 GiB of RAM.

``python -m benchmarks.large_database [--rows 1000000] [--dir /tmp]`` writes a float16 .npy of unit-norm random
descriptors (5.1 GB at the default size) with ``write_descriptors`` (streamed, never whole in memory), then in
a child process whose *address space* is capped at 8 GiB (``RLIMIT_AS``: the mapping, the libraries and every
buffer must fit, so the limit is strictly harder than 8 GiB of RSS) opens it with ``load_descriptors``
(``mmap_mode="r"``), builds an :class:`~baselines.retrieval.ExactIndex` (one chunked pass for the norms) and
times a single exact query and a batch, checks the answers against an independent chunked float64 brute force,
and reports the peak resident set (``VmHWM``, which also counts the file pages mapped in). The file is deleted
afterwards (also on failure). The result goes to ``docs/performance_large.json``, which
``benchmarks.make_performance_page`` puts on the page. Disk: check ``df -h`` first (rows x dim x 2 bytes).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GIB = 2**30


def _write(path: Path, rows: int, dim: int, seed: int) -> None:
    from tqdm.auto import tqdm

    from baselines.retrieval import write_descriptors

    step = 20_000

    def batches():
        rng = np.random.default_rng(seed)
        for start in tqdm(range(0, rows, step), desc="writing float16 descriptors", unit="chunk"):
            x = rng.standard_normal((min(step, rows - start), dim), dtype=np.float32)
            x /= np.linalg.norm(x, axis=1, keepdims=True)
            yield x.astype(np.float16)

    write_descriptors(path, rows, dim, batches(), dtype="float16")


def _brute_force(mm: np.ndarray, q: np.ndarray, k: int, chunk: int = 20_000) -> np.ndarray:
    """Independent reference: float64 distances chunk by chunk, lexsort by (distance, index)."""
    best_d = np.empty(0)
    best_i = np.empty(0, dtype=np.int64)
    for start in range(0, len(mm), chunk):
        diff = np.asarray(mm[start : start + chunk], dtype=np.float64) - q
        d = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        idx = np.arange(start, start + len(d))
        d_all, i_all = np.concatenate([best_d, d]), np.concatenate([best_i, idx])
        order = np.lexsort((i_all, d_all))[:k]
        best_d, best_i = d_all[order], i_all[order]
    return best_i


def _child(path: str, batch: int, checked: int, out: str) -> None:
    """Runs under RLIMIT_AS: open, build, search, verify; writes a JSON of the measurements."""
    from baselines.retrieval import ExactIndex, load_descriptors

    mm = load_descriptors(path)
    rng = np.random.default_rng(1)
    queries = rng.standard_normal((max(batch, checked, 1), mm.shape[1]))
    queries /= np.linalg.norm(queries, axis=1, keepdims=True)
    t0 = time.perf_counter()
    index = ExactIndex(mm)
    build_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    idx1, _ = index.search(queries[0], 5)
    single_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    idx_b, _ = index.search(queries[:batch], 5)
    batch_s = time.perf_counter() - t0
    equal = all(np.array_equal(_brute_force(mm, queries[r], 5), idx_b[r]) for r in range(checked))
    equal = equal and np.array_equal(idx1, idx_b[0])
    status = Path("/proc/self/status").read_text().split("\n")
    hwm = next((int(line.split()[1]) * 1024 for line in status if line.startswith("VmHWM")), -1)
    file_bytes = os.path.getsize(path)
    Path(out).write_text(
        json.dumps(
            {
                "rows": int(mm.shape[0]),
                "dim": int(mm.shape[1]),
                "dtype": str(mm.dtype),
                "file_gib": file_bytes / GIB,
                "chunk_rows": index._chunk_rows,
                "build_s": build_s,
                "single_query_s": single_s,
                "gb_per_s": file_bytes / single_s / 1e9,
                "batch": batch,
                "batch_s": batch_s,
                "checked": checked,
                "exact_equal": bool(equal),
                "peak_rss_gib": hwm / GIB,
            }
        )
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--dim", type=int, default=2560)
    parser.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()))
    parser.add_argument("--limit-gib", type=float, default=8.0)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--checked", type=int, default=2, help="queries verified against brute force")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "performance_large.json")
    parser.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        limit = int(args.limit_gib * GIB)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        _child(args.child[0], args.batch, args.checked, args.child[2])
        return 0

    need = args.rows * args.dim * 2
    free = shutil.disk_usage(args.dir).free
    if free < need * 1.2:
        print(f"not enough disk in {args.dir}: {free / GIB:.1f} GiB free, {need / GIB:.1f} GiB needed")
        return 2
    workdir = Path(tempfile.mkdtemp(prefix="placebench-large-", dir=args.dir))
    path = workdir / "descriptors_f16.npy"
    result_path = workdir / "result.json"
    try:
        t0 = time.perf_counter()
        _write(path, args.rows, args.dim, seed=0)
        write_s = time.perf_counter() - t0
        cmd = [
            sys.executable,
            "-m",
            "benchmarks.large_database",
            "--limit-gib",
            str(args.limit_gib),
            "--batch",
            str(args.batch),
            "--checked",
            str(args.checked),
            "--child",
            str(path),
            "-",
            str(result_path),
        ]
        proc = subprocess.run(cmd, cwd=ROOT, check=False)
        if proc.returncode != 0:
            print(f"the search under a {args.limit_gib} GiB address-space limit failed (exit {proc.returncode})")
            return 1
        result = json.loads(result_path.read_text())
        result.update(
            {
                "write_s": write_s,
                "limit_gib": args.limit_gib,
                "limit": "RLIMIT_AS (address space)",
                "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                "cores": os.cpu_count(),
                "load_end": os.getloadavg(),
            }
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
        print(json.dumps(result, indent=1))
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
