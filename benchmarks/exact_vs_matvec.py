"""``ExactIndex.search`` of one query against a numpy mat-vec + ``argpartition`` over the same database
(issues 15 and 23: within 1.1x + 0.05 ms), answered back to back and interleaved, for n from 100 to 100,000 rows
and d in {2560, 4096, 20480}.

Per size, a fixed set of queries near database rows (``0.05`` Gaussian noise, unit length) is answered
round by round: each round runs all queries through numpy (``db @ q`` then ``np.argpartition(-s, k)[:k]``,
which returns an *unsorted*, inexact top-k), then all through ``ExactIndex(db).search(q, k)`` (sorted, exact,
ties by index); the per-query time of each round is kept and the best round of each is compared (the
least disturbed by other processes), beside the median of the per-round ratios.

Run::

    python -m benchmarks.exact_vs_matvec                 # n up to 100,000 where the database is <= 1 GiB
    python -m benchmarks.exact_vs_matvec --max-gib 8     # also 100,000 x 4096 and 100,000 x 20,480
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import numpy as np

__all__ = ["DIMS", "GOAL_RATIO", "GOAL_SLACK_MS", "SIZES", "ratio", "sweep"]

SIZES: tuple[int, ...] = (100, 1_000, 10_000, 100_000)
DIMS: tuple[int, ...] = (2560, 4096, 20480)
K = 5
#: the goal (issues 15 and 23): ExactIndex within GOAL_RATIO x the numpy side plus GOAL_SLACK_MS (the exact,
#: sorted answer's fixed work, at least k exact distances, does not shrink with a small database's mat-vec)
GOAL_RATIO = 1.1
GOAL_SLACK_MS = 0.05


def _database(n: int, d: int, queries: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    db = rng.standard_normal((n, d), dtype=np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    q = db[rng.integers(0, n, queries)] + 0.05 * rng.standard_normal((queries, d), dtype=np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return db, q


def ratio(db: np.ndarray, queries: np.ndarray, *, rounds: int = 5, k: int = K) -> dict[str, Any]:
    """Interleaved rounds (module docstring): best-round ms per query of each side and their ratio."""
    from baselines.retrieval import ExactIndex

    index = ExactIndex(db)

    def numpy_top_k(q: np.ndarray) -> np.ndarray:
        s = db @ q
        return np.argpartition(-s, k - 1)[:k]

    sides = {"numpy": numpy_top_k, "exact": lambda q: index.search(q, k)}
    for fn in sides.values():  # warm-up
        fn(queries[0])
    times: dict[str, list[float]] = {name: [] for name in sides}
    for _ in range(rounds):
        for name, fn in sides.items():
            t0 = time.perf_counter()
            for q in queries:
                fn(q)
            times[name].append((time.perf_counter() - t0) / len(queries))
    best = {name: min(ts) for name, ts in times.items()}
    over = (best["exact"] - GOAL_RATIO * best["numpy"]) * 1e3
    return {"n": int(db.shape[0]), "d": int(db.shape[1]), "numpy_ms": best["numpy"] * 1e3,
            "exact_ms": best["exact"] * 1e3, "ratio": best["exact"] / best["numpy"],
            "over_goal_ratio_ms": over, "goal_met": bool(over <= GOAL_SLACK_MS),
            "median_round_ratio": float(np.median(np.divide(times["exact"], times["numpy"]))),
            "queries": len(queries), "rounds": rounds, "load": os.getloadavg()[0]}


def sweep(sizes: tuple[int, ...] = SIZES, dims: tuple[int, ...] = DIMS, *, max_gib: float = 1.0,
          rounds: int = 5, progress: bool = True) -> list[dict[str, Any]]:
    """:func:`ratio` for every (n, d) whose float32 database fits ``max_gib`` (larger ones are listed as skipped)."""
    rows = []
    for d in dims:
        for n in sizes:
            gib = n * d * 4 / 2 ** 30
            if gib > max_gib:
                rows.append({"n": n, "d": d, "skipped": f"{gib:.1f} GiB > --max-gib {max_gib:g}"})
                continue
            queries = max(8, min(200, int(2e8 // (n * d))))  # about 0.2 G multiply-adds per side and round
            db, q = _database(n, d, queries)
            row = ratio(db, q, rounds=rounds)
            del db
            rows.append(row)
            if progress:
                print(f"n {n:>7,} d {d:>5}: numpy {row['numpy_ms']:8.3f} ms  ExactIndex {row['exact_ms']:8.3f} ms  "
                      f"ratio {row['ratio']:.3f} (median round {row['median_round_ratio']:.3f})  over "
                      f"{GOAL_RATIO}x {row['over_goal_ratio_ms']:+.3f} ms  load {row['load']:.2f}", flush=True)
    return rows


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--max-gib", type=float, default=1.0)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    sweep(max_gib=args.max_gib, rounds=args.rounds)


if __name__ == "__main__":
    main()
