"""Descriptor matrices as ``.npy`` files: written atomically (streamed batch by batch, never whole in memory)
and opened memory-mapped, so a database larger than RAM can be searched."""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from baselines.index.checks import _check_descriptors
from placebench.atomic import atomic_path
from placebench.errors import RetrievalInputError

__all__ = ["load_descriptors", "save_descriptors", "write_descriptors"]


def save_descriptors(path: str | os.PathLike[str], descriptors: np.ndarray) -> Path:
    """Write a descriptor array to ``path`` (.npy) atomically (temp file + rename)."""
    arr = _check_descriptors(descriptors)
    return write_descriptors(path, arr.shape[0], arr.shape[1], [arr], dtype=arr.dtype)


def write_descriptors(
    path: str | os.PathLike[str],
    n: int,
    dim: int,
    batches: Iterable[np.ndarray],
    *,
    dtype: np.dtype | str = "float32",
) -> Path:
    """Stream row batches (e.g. one per extraction batch) into an ``(n, dim)`` .npy file without holding the
    whole array in memory; written to a temp file and renamed into place only when exactly n rows arrived."""
    path = Path(path)
    with atomic_path(path, suffix=".npy") as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.dtype(dtype), shape=(int(n), int(dim)))
        filled = 0
        for batch in batches:
            b = np.asarray(batch)
            if b.ndim != 2 or b.shape[1] != dim:
                raise RetrievalInputError(f"descriptor batch has shape {b.shape}, expected (rows, {dim})")
            if filled + b.shape[0] > n:
                raise RetrievalInputError(f"more than the declared {n} descriptor rows were written to {path}")
            out[filled : filled + b.shape[0]] = b
            filled += b.shape[0]
        if filled != n:
            raise RetrievalInputError(f"{filled} descriptor rows were written to {path}, expected {n}")
        out.flush()
        del out
    return path


def load_descriptors(path: str | os.PathLike[str], *, mmap: bool = True) -> np.ndarray:
    """Open a descriptor .npy file, memory-mapped read-only by default (pages are read on demand, so a
    database larger than RAM is searchable with :class:`ExactIndex`'s chunked path)."""
    path = Path(path)
    if not path.is_file():
        from placebench.errors import DatasetNotFoundError

        raise DatasetNotFoundError(f"descriptor file {path} does not exist")
    try:
        arr = np.load(path, mmap_mode="r" if mmap else None, allow_pickle=False)
    except ValueError as exc:
        raise RetrievalInputError(f"{path} is not a numeric .npy descriptor file: {exc}") from exc
    return _check_descriptors(arr, what=f"descriptors in {path}")
