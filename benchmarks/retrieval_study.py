"""Retrieval measurements for docs/performance.md: single-query latency of faiss, numpy and ExactIndex, the
compressed first passes (agreement with exact search and latency against the number of re-ranked
candidates) and approximate faiss indexes (recall against exact search).

Timing is *interleaved*: every query is answered by every method in turn, repeated, and the median per
method is reported with its ratio to numpy's mat-vec measured in the same loop, because the machines these
run on are shared and noisy (ratios within one run are meaningful, absolute times only with the machine).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping

import numpy as np

from baselines.retrieval import ApproximateIndex, ExactIndex, faiss_threads, top_k_agreement

from .descriptors import DescriptorSet


def interleaved_median(
    funcs: Mapping[str, Callable[[np.ndarray], object]], queries: np.ndarray, repeat: int = 3
) -> dict[str, float]:
    """Median seconds per call of each function, calls interleaved query by query (one warm-up round)."""
    for f in funcs.values():
        f(queries[0])
    times: dict[str, list[float]] = {name: [] for name in funcs}
    for _ in range(repeat):
        for q in queries:
            for name, f in funcs.items():
                t0 = time.perf_counter()
                f(q)
                times[name].append(time.perf_counter() - t0)
    return {name: float(np.median(v)) for name, v in times.items()}


def single_query_methods(database: np.ndarray, k: int = 5) -> dict[str, Callable[[np.ndarray], object]]:
    """The single-query contenders: faiss defaults and variants, numpy, and the project's ExactIndex."""
    import faiss

    flat = faiss.IndexFlatL2(database.shape[1])
    flat.add(database)
    sqnorms = np.einsum("ij,ij->i", database, database)
    index = ExactIndex(database)

    def faiss_default(q: np.ndarray) -> object:
        return flat.search(q[None, :], k)

    def faiss_one_thread(q: np.ndarray) -> object:
        with faiss_threads(1):
            return flat.search(q[None, :], k)

    def numpy_matvec(q: np.ndarray) -> object:
        return database @ q

    def numpy_topk(q: np.ndarray) -> object:
        a = sqnorms - 2.0 * (database @ q)
        return np.argpartition(a, k - 1)[:k]

    def exact_index(q: np.ndarray) -> object:
        return index.search(q, k)

    return {
        "faiss IndexFlatL2 (default)": faiss_default,
        "faiss IndexFlatL2 (1 thread)": faiss_one_thread,
        "numpy mat-vec": numpy_matvec,
        "numpy mat-vec + argpartition": numpy_topk,
        "ExactIndex float32": exact_index,
    }


def single_query_table(database: np.ndarray, queries: np.ndarray, k: int = 5, repeat: int = 3) -> list[dict]:
    """Rows {method, ms, vs_numpy} for one database (ratio to numpy mat-vec in the same loop)."""
    med = interleaved_median(single_query_methods(database, k), queries, repeat)
    base = med["numpy mat-vec"]
    return [{"method": m, "ms": t * 1e3, "vs_numpy": t / base} for m, t in med.items()]


def faiss_batch_ms(database: np.ndarray, queries: np.ndarray, k: int = 5) -> float:
    """faiss IndexFlatL2 per-query time when all queries are searched as one batch (the paper's regime)."""
    import faiss

    flat = faiss.IndexFlatL2(database.shape[1])
    flat.add(database)
    flat.search(queries[:2], k)
    t0 = time.perf_counter()
    flat.search(queries, k)
    return (time.perf_counter() - t0) / len(queries) * 1e3


#: Compressed first passes measured on the page: (label, storage, constructor kwargs).
COMPRESSED_CONFIGS: tuple[tuple[str, str, dict], ...] = (
    ("pq 1280x4fs", "pq", {"pq_m": 1280}),
    ("pq 640x4fs", "pq", {"pq_m": 640}),
    ("pq 320x4fs", "pq", {"pq_m": 320}),
    ("prefix 320 float32", "prefix", {"prefix_dim": 320}),
    ("binary 2560 bits", "binary", {}),
    ("int8 (faiss SQ8)", "int8", {}),
    ("float16 (faiss SQfp16)", "float16", {}),
)


def compressed_sweep(
    ds: DescriptorSet,
    candidates: tuple[int, ...] = (25, 50, 100, 150, 200, 400, 800),
    configs: tuple[tuple[str, str, dict], ...] = COMPRESSED_CONFIGS,
    k: int = 5,
    timed_queries: int = 40,
    repeat: int = 2,
    progress: Callable[[str], None] = print,
) -> list[dict]:
    """Rows {config, candidates, agreement (top-k set equals exact), ms, vs_numpy, build_s} for each config."""
    db, queries = ds.database, ds.queries
    exact = ExactIndex(db)
    exact_idx, _ = exact.search(queries, k)
    rows: list[dict] = []
    timed = queries[:timed_queries]
    for label, storage, kwargs in configs:
        t0 = time.perf_counter()
        index = ExactIndex(db, storage, candidates=max(candidates), **kwargs)
        build_s = time.perf_counter() - t0
        funcs: dict[str, Callable[[np.ndarray], object]] = {"numpy mat-vec": lambda q: db @ q}
        agreement = {}
        for c in candidates:
            index_c = _with_candidates(index, c)
            idx, _ = index_c.search(queries, k)
            agreement[c] = top_k_agreement(idx, exact_idx)
            funcs[str(c)] = lambda q, ix=index_c: ix.search(q, k)
        med = interleaved_median(funcs, timed, repeat)
        for c in candidates:
            rows.append(
                {
                    "config": label,
                    "candidates": c,
                    "agreement": agreement[c],
                    "ms": med[str(c)] * 1e3,
                    "vs_numpy": med[str(c)] / med["numpy mat-vec"],
                    "build_s": build_s,
                }
            )
        progress(
            f"  {label}: built in {build_s:.1f} s; "
            + ", ".join(f"{c}: {agreement[c]:.3f} @ {med[str(c)] * 1e3:.2f} ms" for c in candidates)
        )
    return rows


def _with_candidates(index: ExactIndex, candidates: int) -> ExactIndex:
    """A shallow copy of a built index with another candidate count (the first pass is shared)."""
    clone = object.__new__(ExactIndex)
    clone.__dict__.update(index.__dict__)
    clone.candidates = candidates
    return clone


#: Approximate faiss indexes measured on the page: (factory string, search parameters).
APPROXIMATE_CONFIGS: tuple[tuple[str, dict], ...] = (
    ("IVF100,Flat", {"nprobe": 1}),
    ("IVF100,Flat", {"nprobe": 8}),
    ("IVF100,Flat", {"nprobe": 32}),
    ("IVF100,PQ640x4fs", {"nprobe": 8}),
    ("IVF100,PQ640x4fs", {"nprobe": 32}),
    ("HNSW32,Flat", {"ef_search": 64}),
    ("HNSW32,Flat", {"ef_search": 256}),
)


def approximate_sweep(
    ds: DescriptorSet,
    configs: tuple[tuple[str, dict], ...] = APPROXIMATE_CONFIGS,
    k: int = 5,
    timed_queries: int = 40,
    repeat: int = 2,
    progress: Callable[[str], None] = print,
) -> list[dict]:
    """Rows {factory, params, recall@1, top-k agreement, ms, vs_numpy, build_s} for each approximate index."""
    db, queries = ds.database, ds.queries
    exact_idx, _ = ExactIndex(db).search(queries, k)
    built: dict[str, ApproximateIndex] = {}
    rows = []
    for factory, params in configs:
        t0 = time.perf_counter()
        if factory not in built:
            built[factory] = ApproximateIndex(db, factory)
        index = built[factory]
        build_s = time.perf_counter() - t0
        _apply_params(index, params)
        idx, _ = index.search(queries, k)
        med = interleaved_median(
            {"numpy mat-vec": lambda q: db @ q, "index": lambda q, ix=index: ix.search(q, k)},
            queries[:timed_queries],
            repeat,
        )
        row = {
            "factory": factory,
            "params": ", ".join(f"{key}={v}" for key, v in params.items()),
            "recall_at_1": float(np.mean(idx[:, 0] == exact_idx[:, 0])),
            "agreement": top_k_agreement(idx, exact_idx),
            "recall_at_k": float(np.mean([len(set(a) & set(e)) / k for a, e in zip(idx, exact_idx)])),
            "ms": med["index"] * 1e3,
            "vs_numpy": med["index"] / med["numpy mat-vec"],
            "build_s": build_s,
        }
        rows.append(row)
        progress(
            f"  {factory} {row['params']}: R@1 {row['recall_at_1']:.3f}, top-{k} {row['agreement']:.3f}, "
            f"{row['ms']:.2f} ms"
        )
    return rows


def _apply_params(index: ApproximateIndex, params: dict) -> None:
    import faiss

    if "nprobe" in params:
        faiss.extract_index_ivf(index.index).nprobe = int(params["nprobe"])
    if "ef_search" in params:
        index.index.hnsw.efSearch = int(params["ef_search"])
