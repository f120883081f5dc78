"""Exact cosine ranking over L2-normalised descriptors: one mat-vec and a top-k selection.

:func:`top_k_indices` is the one top-k selection of the baselines (``pixel-nn`` and the descriptor localizers'
default search); :class:`CosineScan` is the search the descriptor pipeline runs when no retrieval index is
chosen (``index=None``), with the index's conventions (:mod:`baselines.index`): it returns the ranked rows
and their plain L2 distances, ``||q - d_j|| = sqrt(max(2 - 2 c_j, 0))`` for unit vectors, plus the cosines
``c_j = <q, d_j>`` themselves (the top-1 confidence of a cosine method).
"""

from __future__ import annotations

import numpy as np

__all__ = ["CosineScan", "top_k_indices"]


def top_k_indices(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` highest ``scores``, best first; ties by the lower index, also across the k-th place
    (every row tied with the k-th score is a candidate before the ``(-score, index)`` sort)."""
    n = scores.size
    k = min(int(k), n)
    if k <= 0:
        return np.zeros(0, dtype=np.int64)
    if k < n:
        part = np.argpartition(-scores, k - 1)[:k]
        kth = scores[part].min()
        ties = np.flatnonzero(scores >= kth)
        part = ties if ties.size >= k else part  # NaN scores compare false: keep argpartition's choice
    else:
        part = np.arange(n)
    return part[np.lexsort((part, -scores[part]))][:k].astype(np.int64)


class CosineScan:
    """Exact cosine search of an ``(n, D)`` matrix of unit rows (not copied)."""

    def __init__(self, descriptors: np.ndarray) -> None:
        self.descriptors = descriptors

    def search(self, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, L2 distances float64, cosines)`` of the ``k`` most similar rows, best first."""
        cos = self.descriptors @ q
        rows = top_k_indices(cos, k)
        best = cos[rows]
        return rows, np.sqrt(np.maximum(2.0 - 2.0 * best.astype(np.float64), 0.0)), best
