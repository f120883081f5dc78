"""The synthetic route discriminates: pixel-nn is good on `easy`, poor on `hard`, and sequence matching
over past frames recovers Recall@1 on `hard` (issue 5's "Must show").

Protocol (the same as the issue-5 note's table): Recall@1 over the queries that have a positive
(``placebench.metrics.recall_at_k`` -> ``recall_at_1_with_positive``) of ``pixel-nn``'s descriptor
(``baselines.sanity.pixel_descriptor``, nearest neighbour by cosine); the sequence figure feeds each query's
top-5 hits to ``baselines.sequence.cone_match`` with its default ``cone_hits=1`` (the top-1 hit counts:
OMPR's single-hit input; n_q=10, v 0.4..2.5, the paper's
parameters). Targets are checked on the *mean over seeds 0, 1, 2* (one seed is one random route: a route
that happens to be mostly arcades or parking lots moves a single figure by 0.1), on 160 database frames at
64 x 64 (the note also gives the default 500 frames at 224 x 224, seeds 0..4).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from placebench.datasets import synthetic
from placebench.metrics import recall_at_k

sanity = pytest.importorskip("baselines.sanity")
sequence = pytest.importorskip("baselines.sequence")

SIZE = {"num_frames": 160, "image_size": (64, 64)}
SEEDS = (0, 1, 2)


@cache
def _recalls(preset: str, seed: int) -> tuple[float, float]:
    """(single-frame Recall@1, cone-matched Recall@1) of pixel-nn on one route."""
    ep = synthetic(preset, seed=seed, **SIZE)
    db = np.stack([sanity.pixel_descriptor(ep.database[i]) for i in range(len(ep.database))])
    q = np.stack([sanity.pixel_descriptor(ep.query[i]) for i in range(len(ep.query))])
    sim = q @ db.T
    top = np.argmax(sim, axis=1)
    positives = ep.ground_truth.all_positives()
    single = recall_at_k(rankings=top[:, None], positives=positives, ks=[1], n_db=len(db))
    top5 = np.argsort(-sim, axis=1, kind="stable")[:, :5]
    sparse = np.zeros_like(sim)
    np.put_along_axis(sparse, top5, np.clip(np.take_along_axis(sim, top5, axis=1), 1e-6, None), axis=1)
    best, _ = sequence.cone_match(sparse, n_q=10, v_min=0.4, v_max=2.5, window=10)
    seq = recall_at_k(rankings=best[:, None], positives=positives, ks=[1], n_db=len(db))
    return single["recall_at_1_with_positive"], seq["recall_at_1_with_positive"]


def _mean(preset: str, seeds: tuple[int, ...]) -> tuple[float, float]:
    r = np.array([_recalls(preset, s) for s in seeds])
    return float(r[:, 0].mean()), float(r[:, 1].mean())


def test_pixel_nn_is_good_on_easy() -> None:
    single, _ = _mean("easy", SEEDS)
    assert single >= 0.9


def test_pixel_nn_is_poor_on_hard_and_sequences_recover() -> None:
    single, seq = _mean("hard", SEEDS)
    assert single <= 0.6
    assert seq - single >= 0.2


@pytest.mark.slow
def test_spread_over_seeds() -> None:
    """Behind -m slow: seeds 0..4; every route orders easy > hard and sequences help on every hard route."""
    seeds = tuple(range(5))
    for s in seeds:
        easy, _ = _recalls("easy", s)
        hard, hard_seq = _recalls("hard", s)
        assert easy > hard + 0.2 and hard_seq > hard + 0.1
    easy, _ = _mean("easy", seeds)
    hard, hard_seq = _mean("hard", seeds)
    assert easy >= 0.9 and hard <= 0.6 and hard_seq - hard >= 0.2
