"""Single-query latency of the compressed first pass + exact re-rank against one numpy mat-vec, same run.

    python -m benchmarks.pq_single_query [--descriptors DIR] [--candidates 200] [--pq-m 1280]

Reads the PCA-whitened NetVLAD descriptors of the synthetic route written by ``python -m
benchmarks.real_descriptors`` (default ``/tmp/placebench-bench``), and prints the best-of-3 mean per query,
queries answered back to back, of ``db @ q`` (the memory-bandwidth bound of an exact query), ``ExactIndex(db)``
and ``ExactIndex(db, "pq")``, and how often the compressed path returns the exact top-5.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from baselines.retrieval import ExactIndex

from .retrieval_study import back_to_back_ms


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--descriptors", type=Path, default=Path("/tmp/placebench-bench"))
    ap.add_argument("--candidates", type=int, default=200)
    ap.add_argument("--pq-m", type=int, default=1280)
    ap.add_argument("--timed", type=int, default=200, help="queries timed per method")
    args = ap.parse_args(argv)
    db_path, q_path = args.descriptors / "netvlad_route_db.npy", args.descriptors / "netvlad_route_q.npy"
    if not db_path.is_file() or not q_path.is_file():
        raise SystemExit(f"missing {db_path} / {q_path}: run `python -m benchmarks.real_descriptors --out "
                         f"{args.descriptors}` first")
    db = np.ascontiguousarray(np.load(db_path), dtype=np.float32)
    queries = np.load(q_path)
    exact = ExactIndex(db)
    pq = ExactIndex(db, "pq", pq_m=args.pq_m, candidates=args.candidates)
    timed = queries[: args.timed]
    ms = back_to_back_ms({"mv": lambda q: db @ q.astype(np.float32), "exact": lambda q: exact.search(q, 5),
                          "pq": lambda q: pq.search(q, 5)}, timed)
    mv, ex, cp = ms["mv"], ms["exact"], ms["pq"]
    agree = np.mean([np.array_equal(exact.search(q, 5)[0], pq.search(q, 5)[0]) for q in queries])
    print(f"{db.shape[0]} x {db.shape[1]}, load {os.getloadavg()[0]:.2f}: numpy mat-vec {mv:.3f} ms, "
          f"ExactIndex {ex:.3f} ms ({ex / mv:.2f}x), pq {args.pq_m}x4fs + re-rank of {args.candidates}: "
          f"{cp:.3f} ms ({cp / mv:.2f}x the mat-vec), exact top-5 on {agree:.1%} of {len(queries)} queries")


if __name__ == "__main__":
    main()
