"""Which index a localizer's ``index=`` option builds: validated before any descriptor exists
(:func:`check_index_spec`), then built (:func:`make_index`); and :func:`top_k_agreement` to compare them."""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines.index.exact import STORAGES, ExactIndex
from baselines.index.faiss_index import ApproximateIndex
from placebench.errors import RetrievalInputError

__all__ = ["check_index_spec", "make_index", "top_k_agreement"]


def _index_class(index: str) -> type:
    return ExactIndex if index in STORAGES else ApproximateIndex


def check_index_spec(index: str, params: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Validate a retrieval index choice before any descriptor exists; returns the parameters as a dict.

    ``index``: a storage of :class:`ExactIndex` (``"float32"``: exact; ``"pq"``, ``"float16"``, ...: a compressed
    first pass re-ranked exactly) or a faiss index-factory string for :class:`ApproximateIndex` (``"IVF256,Flat"``,
    ``"HNSW32,Flat"``, ...; faiss itself checks the string when the index is built). ``params``: keyword
    arguments of that class (``candidates``, ``pq_m``... or ``nprobe``, ``ef_search``).
    """
    if not isinstance(index, str) or not index.strip():
        raise RetrievalInputError(f"index must be a storage ({', '.join(STORAGES)}) or a faiss index-factory "
                                  f"string such as 'HNSW32,Flat', got {index!r}")
    params = dict(params or {})
    cls = _index_class(index)
    allowed = [n for n in inspect.signature(cls.__init__).parameters if n not in ("self", "descriptors", "storage",
                                                                               "factory")]
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        raise RetrievalInputError(f"index {index!r} ({cls.__name__}) takes no parameter {', '.join(unknown)}; "
                                  f"it takes {', '.join(allowed)}")
    return params


def make_index(descriptors: np.ndarray, index: str = "float32", params: Mapping[str, Any] | None = None,
               ) -> ExactIndex | ApproximateIndex:
    """The retrieval index ``index`` (see :func:`check_index_spec`) over ``descriptors``: what a localizer's
    ``index=`` option builds, so every localizer can search exactly, compressed or approximately."""
    params = check_index_spec(index, params)
    if index in STORAGES:
        return ExactIndex(descriptors, index, **params)
    return ApproximateIndex(descriptors, index, **params)


def top_k_agreement(approx_indices: np.ndarray, exact_indices: np.ndarray) -> float:
    """Fraction of queries whose approximate top-k *set* equals the exact top-k set (rows of 2-D arrays)."""
    a = np.sort(np.atleast_2d(approx_indices), axis=1)
    e = np.sort(np.atleast_2d(exact_indices), axis=1)
    if a.shape != e.shape:
        raise RetrievalInputError(f"index arrays differ in shape: {a.shape} vs {e.shape}")
    return float(np.mean(np.all(a == e, axis=1)))
