"""Single-query retrieval latency against database size and dimension (the paper's Table 7 grid):
faiss ``IndexFlatL2`` (default threading and one thread), numpy mat-vec, and the project's ``ExactIndex``;
plus the compressed first pass and an HNSW index at 10,000 x 2560. Compare within one run (same machine)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.retrieval import ApproximateIndex, ExactIndex, faiss_threads

METHODS = ("faiss-default", "faiss-1thread", "numpy-matvec", "exactindex")
SIZES = [
    pytest.param(1_000, id="1k"),
    pytest.param(10_000, id="10k"),
    pytest.param(100_000, id="100k", marks=pytest.mark.large),
]
DIMS = [
    320,
    640,
    1280,
    2560,
    5120,
    pytest.param(10240, marks=pytest.mark.large),
    pytest.param(20480, marks=pytest.mark.large),
]


def _searcher(method: str, db: np.ndarray, k: int = 5):
    if method.startswith("faiss"):
        import faiss

        flat = faiss.IndexFlatL2(db.shape[1])
        flat.add(db)
        if method == "faiss-1thread":

            def run(q: np.ndarray):
                with faiss_threads(1):
                    return flat.search(q[None, :], k)

            return run
        return lambda q: flat.search(q[None, :], k)
    if method == "numpy-matvec":
        return lambda q: db @ q
    index = ExactIndex(db)
    return lambda q: index.search(q, k)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n", SIZES)
def test_single_query_vs_database_size(benchmark, unit_vectors, rows, cycle, method: str, n: int) -> None:
    db = unit_vectors(rows(n), 2560)
    run = _searcher(method, db)
    nxt = cycle(unit_vectors(64, 2560, seed=1))
    benchmark.group = f"single query, n={n}, dim=2560"
    benchmark(lambda: run(nxt()))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("dim", DIMS)
def test_single_query_vs_dimension(benchmark, unit_vectors, rows, cycle, method: str, dim: int) -> None:
    db = unit_vectors(rows(10_000), dim)
    run = _searcher(method, db)
    nxt = cycle(unit_vectors(64, dim, seed=1))
    benchmark.group = f"single query, n=10000, dim={dim}"
    benchmark(lambda: run(nxt()))


@pytest.mark.parametrize("storage,kwargs", [("pq", {"pq_m": 640}), ("prefix", {"prefix_dim": 320})])
def test_compressed_first_pass(benchmark, unit_vectors, rows, cycle, smoke, storage: str, kwargs: dict) -> None:
    db = unit_vectors(rows(10_000), 2560)
    if smoke:
        kwargs = {"pq_m": 64} if storage == "pq" else kwargs
    index = ExactIndex(db, storage, candidates=200, **kwargs)
    nxt = cycle(unit_vectors(64, 2560, seed=1))
    benchmark.group = "compressed first pass + exact re-rank (200 candidates), n=10000, dim=2560"
    benchmark(lambda: index.search(nxt(), 5))


def test_batch_exact(benchmark, unit_vectors, rows) -> None:
    """1,000 queries as one batch (the regime of the paper's 0.62 ms/query)."""
    db = unit_vectors(rows(10_000), 2560)
    queries = unit_vectors(rows(1_000), 2560, seed=1)
    index = ExactIndex(db)
    benchmark.group = "batch of 1000 queries, n=10000, dim=2560"
    benchmark.pedantic(index.search, args=(queries, 5), rounds=3, iterations=1)


def test_hnsw_single_query(benchmark, unit_vectors, rows, cycle) -> None:
    db = unit_vectors(rows(10_000), 2560)
    index = ApproximateIndex(db, "HNSW32,Flat", ef_search=64)
    nxt = cycle(unit_vectors(64, 2560, seed=1))
    benchmark.group = "approximate, n=10000, dim=2560"
    benchmark(lambda: index.search(nxt(), 5))
