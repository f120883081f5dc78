"""Per-query latency of the unified localizer's matching (issue 6): exact top-5 retrieval + sparse 1/d
similarity + one online cone-matching step, at 10,000 database images x 2560 dims, against one numpy
float32 matrix-vector product over the same database (the memory-bandwidth bound of any exact query).

Goal: within 1.2x of the mat-vec. Both see a fresh query each call; compare the means of the group.
"""

from __future__ import annotations

import numpy as np
import pytest

retrieval = pytest.importorskip("baselines.retrieval")
sequence = pytest.importorskip("baselines.sequence")

N_DB, DIM, K = 10_000, 2560, 5


@pytest.fixture(scope="module")
def database(request: pytest.FixtureRequest):
    smoke = bool(request.config.getoption("benchmark_disable", default=False))
    n = 500 if smoke else N_DB
    rng = np.random.default_rng(0)
    db = rng.standard_normal((n, DIM), dtype=np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    # queries near a forward walk through the database, as in a localization episode
    walk = np.minimum(np.arange(256) * max(1, n // 256), n - 1)
    queries = db[walk] + 0.05 * rng.standard_normal((256, DIM), dtype=np.float32)
    queries /= np.linalg.norm(queries, axis=1, keepdims=True)
    return db, queries


def _cycle(queries: np.ndarray):
    """A callable returning the next query row each call."""
    state = {"i": 0}

    def nxt() -> np.ndarray:
        state["i"] += 1
        return queries[state["i"] % len(queries)]

    return nxt


def test_numpy_matvec(benchmark, database) -> None:
    db, queries = database
    nxt = _cycle(queries)
    benchmark.group = f"unified query, {len(db)} x {DIM}"
    benchmark(lambda: db @ nxt())


def test_retrieval_plus_sequence_step(benchmark, database) -> None:
    db, queries = database
    index = retrieval.ExactIndex(db, storage="float32")
    matcher = sequence.ConeMatcher(len(db), n_q=10, v_min=0.4, v_max=2.5, window=10)
    nxt = _cycle(queries)

    def query():
        idx, dist = index.search(nxt(), K)
        return matcher.step(idx, 1.0 / np.maximum(dist, 1e-12))

    for _ in range(10):  # a full window: the steady state of an episode
        query()
    benchmark.group = f"unified query, {len(db)} x {DIM}"
    benchmark(query)
