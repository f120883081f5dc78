"""Sequence matcher step (issue 6's incremental ConeMatcher): K = 5 retrieved per frame, n_q = 10; goal
>= 30,000 steps/s at 10,000 database images with the default one hit per frame counted (``cone_hits=1``,
issue 26), 10,000 with all five (the paper: 40 frames/s). Compare the two within one run."""

from __future__ import annotations

import numpy as np
import pytest

sequence = pytest.importorskip("baselines.sequence")


@pytest.mark.parametrize("cone_hits", [1, 2, 5])
@pytest.mark.parametrize("n_db", [1_000, 10_000])
def test_cone_matcher_step(benchmark, rows, n_db: int, cone_hits: int) -> None:
    n = rows(n_db)
    rng = np.random.default_rng(0)
    steps = 256
    # top-K hits of a forward walk: the true place plus random distractors, similarities 1/d-like
    true = np.minimum(np.arange(steps) * n // steps, n - 1)
    offsets = np.array([rng.choice(np.arange(1, n), size=4, replace=False) for _ in range(steps)])
    hits = np.column_stack([true, (true[:, None] + offsets) % n])  # distinct per row
    sims = np.sort(rng.uniform(0.5, 2.0, size=(steps, 5)), axis=1)[:, ::-1].copy()
    matcher = sequence.ConeMatcher(n, n_q=10, cone_hits=cone_hits)
    for i in range(10):  # fill the window first: the steady state is what an online localizer sees
        matcher.step(hits[i], sims[i])
    state = {"i": 10}

    def step():
        i = state["i"] % steps
        state["i"] += 1
        return matcher.step(hits[i], sims[i])

    benchmark.group = f"sequence matcher step, K=5, n_q=10, n_db={n}"
    benchmark(step)
