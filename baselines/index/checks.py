"""Input checks shared by every index: descriptor matrices, queries, ``k``, and the row-chunked passes that
keep memory bounded (the conventions: :mod:`baselines.index`)."""

from __future__ import annotations

import numbers
from collections.abc import Iterator

import numpy as np

from placebench.errors import RetrievalInputError

_FLOAT32_MAX = float(np.finfo(np.float32).max)
#: Elements per block of float64 work (about 128 MB): bounds the temporary memory of chunked passes.
_BLOCK_ELEMENTS = 1 << 24


def _check_float32_range(q: np.ndarray) -> None:
    """Refuse NaN, inf and values beyond float32's range (3.4e38) in a 1-D or 2-D query: every first pass and
    every faiss index computes in float32."""
    fits = np.abs(q) <= _FLOAT32_MAX
    if not fits.all():
        where = "" if q.ndim == 1 else f" row {int(np.flatnonzero(~fits.all(axis=1))[0])}"
        raise RetrievalInputError(f"query{where} holds NaN or inf or a value beyond float32's range "
                                  f"(|x| > {_FLOAT32_MAX:.3g}; searches compute in float32)")


def _check_k(k: object) -> int:
    if type(k) is int and k >= 1:  # the common case, without the ABC instance checks below
        return k
    if isinstance(k, bool) or not isinstance(k, numbers.Integral):
        raise RetrievalInputError(f"k must be a positive integer, got {k!r} ({type(k).__name__})")
    if int(k) < 1:
        raise RetrievalInputError(f"k must be >= 1, got {k}")
    return int(k)


def _check_descriptors(descriptors: object, what: str = "descriptors") -> np.ndarray:
    if not isinstance(descriptors, np.ndarray):
        descriptors = np.asarray(descriptors)
    if descriptors.ndim != 2:
        raise RetrievalInputError(f"{what} must be a 2-D array (n, dim), got shape {descriptors.shape}")
    n, dim = descriptors.shape
    if n < 1 or dim < 1:
        raise RetrievalInputError(f"{what} must hold at least one row and one column, got shape {descriptors.shape}")
    if descriptors.dtype.kind not in "fiu":
        raise RetrievalInputError(f"{what} must be a real numeric array, got dtype {descriptors.dtype}")
    return descriptors


def _row_chunks(n: int, dim: int, elements: int = _BLOCK_ELEMENTS) -> Iterator[tuple[int, int]]:
    step = max(1, elements // max(dim, 1))
    for start in range(0, n, step):
        yield start, min(n, start + step)


def _squared_norms(descriptors: np.ndarray, what: str) -> np.ndarray:
    """float64 ||d||^2 of every row, computed chunk by chunk; raises on NaN/inf rows (naming the first)."""
    n, dim = descriptors.shape
    out = np.empty(n, dtype=np.float64)
    for start, stop in _row_chunks(n, dim):
        chunk = np.asarray(descriptors[start:stop], dtype=np.float64)
        out[start:stop] = np.einsum("ij,ij->i", chunk, chunk)
        bad = ~np.isfinite(out[start:stop])
        if bad.any():
            row = start + int(np.flatnonzero(bad)[0])
            raise RetrievalInputError(f"{what} row {row} holds NaN or inf (or values too large to square)")
    return out
