"""Hard-negative mining over a descriptor cache (ALGORITHMS.md section 3.2).

For query ``q`` with cached descriptor ``x_q`` (distances are Euclidean, not squared):

1. the positive is the nearest cached database descriptor among ``q``'s positives (within 10 m), at
   distance ``d_p``;
2. negative candidates: ``n_sample`` (1000) database images drawn uniformly *with replacement* from those
   that are not non-negatives of ``q`` (more than 25 m away), united with ``q``'s previous hard negatives
   (the negative cache) and deduplicated;
3. the ``n_candidates`` (100) candidates nearest to ``x_q`` are kept;
4. those violating the margin, ``d_n < d_p + m`` with ``m = sqrt(0.1)`` (the [NNV] test, consistent with the
   loss), are the hard negatives, at most ``n_neg`` (10), nearest first. None -> the query is skipped.

The chosen negatives become ``q``'s negative cache. Descriptors are refreshed (recomputed in eval mode) every
``refresh_every`` queries by the training loop; the miner only reads the cache it is given.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.training.data import TripletData
from placebench.progress import show_progress

#: the triplet margin of the reference implementation, sqrt(0.1)
MARGIN = math.sqrt(0.1)


@dataclass(frozen=True)
class Tuple:
    """One training tuple: query index, positive database index, hard-negative database indices."""

    query: int
    positive: int
    negatives: np.ndarray


def euclidean(x: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """``||rows_j - x||_2`` for every row, accumulated in float64 (cached descriptors are float32)."""
    diff = rows.astype(np.float64, copy=False) - x.astype(np.float64, copy=False)
    return np.sqrt(np.einsum("ij,ij->i", diff, diff))


def sample_complement(excluded: np.ndarray, n_total: int, size: int, rng: np.random.Generator) -> np.ndarray:
    """``size`` indices drawn uniformly with replacement from ``[0, n_total)`` minus sorted ``excluded``.

    Rank ``r`` of the allowed set maps to ``r + #{k : excluded[k] - k <= r}``, so the allowed set is never
    materialised (a 10,000-image database times 7,000 queries would be 70 M indices).
    """
    n_allowed = n_total - excluded.size
    if n_allowed <= 0:
        return np.zeros(0, dtype=np.int64)
    ranks = rng.integers(0, n_allowed, size=size)
    shifted = excluded - np.arange(excluded.size)
    return ranks + np.searchsorted(shifted, ranks, side="right")


class HardNegativeMiner:
    """Picks (query, positive, hard negatives) from cached descriptors; keeps a negative cache per query."""

    def __init__(self, data: TripletData, *, n_sample: int = 1000, n_candidates: int = 100, n_neg: int = 10,
                 margin: float = MARGIN) -> None:
        if min(n_sample, n_candidates, n_neg) < 1:
            raise ValueError(f"n_sample, n_candidates and n_neg must be >= 1, got {n_sample}, {n_candidates}, "
                             f"{n_neg}")
        self.data = data
        self.n_sample, self.n_candidates, self.n_neg, self.margin = n_sample, n_candidates, n_neg, margin
        self.negative_cache: list[np.ndarray] = [np.zeros(0, dtype=np.int64) for _ in range(data.n_queries)]

    def mine(self, query: int, query_descriptors: np.ndarray, db_descriptors: np.ndarray,
             rng: np.random.Generator) -> Tuple | None:
        """The tuple of ``query``, or ``None`` when no sampled negative violates the margin."""
        x = query_descriptors[query]
        pos = self.data.positives[query]
        d_pos_all = euclidean(x, db_descriptors[pos])
        j = int(np.argmin(d_pos_all))
        d_pos = float(d_pos_all[j])
        sample = sample_complement(self.data.non_negatives[query], len(db_descriptors), self.n_sample, rng)
        cand = np.unique(np.concatenate([sample, self.negative_cache[query]]))
        if cand.size == 0:
            return None
        d_neg = euclidean(x, db_descriptors[cand])
        order = np.argsort(d_neg, kind="stable")[: self.n_candidates]
        cand, d_neg = cand[order], d_neg[order]
        hard = cand[d_neg < d_pos + self.margin][: self.n_neg]
        if hard.size == 0:
            return None
        self.negative_cache[query] = hard.astype(np.int64)
        return Tuple(int(query), int(pos[j]), hard.astype(np.int64))

    def mine_many(self, queries: Iterable[int], query_descriptors: np.ndarray, db_descriptors: np.ndarray,
                  rng: np.random.Generator) -> tuple[list[Tuple], int]:
        """Tuples for ``queries`` (in order) and the number skipped for lack of a violating negative."""
        out, skipped = [], 0
        for q in queries:
            t = self.mine(int(q), query_descriptors, db_descriptors, rng)
            if t is None:
                skipped += 1
            else:
                out.append(t)
        return out, skipped

    def state_dict(self) -> dict[str, Any]:
        return {"negative_cache": [c.copy() for c in self.negative_cache]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        cache = state["negative_cache"]
        if len(cache) != self.data.n_queries:
            raise ValueError(f"negative cache has {len(cache)} queries, the data has {self.data.n_queries}")
        self.negative_cache = [np.asarray(c, dtype=np.int64) for c in cache]


def compute_descriptors(describe: Callable[[Any], Any], images: Any, n: int, *, batch_size: int,
                        progress: str | None = None) -> np.ndarray:
    """Stack ``describe(batch)`` over ``images`` (an indexable of ready inputs) into a float32 array.

    ``describe`` receives a list of indices and returns a ``[B, D]`` numpy array; the output is preallocated
    once its width is known, so the cache costs ``n x D x 4`` bytes and nothing more.
    """
    from tqdm.auto import tqdm

    out: np.ndarray | None = None
    bar = tqdm(range(0, n, batch_size), desc=progress, leave=False, disable=progress is None or not show_progress())
    for start in bar:
        idx = list(range(start, min(n, start + batch_size)))
        block = np.asarray(describe(idx), dtype=np.float32)
        if out is None:
            out = np.empty((n, block.shape[1]), dtype=np.float32)
        out[start:start + len(idx)] = block
    if out is None:
        raise ValueError("no images to describe")
    return out
