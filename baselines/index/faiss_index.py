"""faiss underneath: its OpenMP thread count (:func:`faiss_threads`, :func:`build_threads`) and
:class:`ApproximateIndex`, an approximate faiss index chosen by an index-factory string."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from baselines.index.checks import _check_descriptors, _check_float32_range, _check_k, _row_chunks, _squared_norms
from placebench.errors import RetrievalInputError

if TYPE_CHECKING:
    from baselines.index.exact import ExactIndex

__all__ = ["ApproximateIndex", "build_threads", "faiss_threads", "training_sample"]


def build_threads() -> int:
    """OpenMP threads for faiss training and adding: 1 on machines with at most 2 cores (measured here: PQ
    training took 208 s with 2 threads on a shared, oversubscribed 2-core machine, 12 s with 1, because
    OpenMP threads spin at barriers), otherwise faiss's default."""
    import faiss

    return 1 if (os.cpu_count() or 1) <= 2 else faiss.omp_get_max_threads()


@contextlib.contextmanager
def faiss_threads(n: int) -> Iterator[None]:
    """Temporarily set faiss's OpenMP thread count (restored afterwards, also on error; nothing to do when it
    already is ``n``, the common case of single queries in a loop)."""
    import faiss

    old = faiss.omp_get_max_threads()
    if old == int(n):
        yield
        return
    faiss.omp_set_num_threads(int(n))
    try:
        yield
    finally:
        faiss.omp_set_num_threads(old)


def training_sample(index: ExactIndex | ApproximateIndex, size: int = 20_000) -> np.ndarray:
    n = index.n
    if n <= size:
        return np.asarray(index.descriptors, dtype=np.float32)
    rng = np.random.default_rng(index._seed)
    rows = np.sort(rng.choice(n, size=size, replace=False))
    return np.asarray(index.descriptors[rows], dtype=np.float32)


class ApproximateIndex:
    """An approximate faiss index chosen by an index-factory string (``"IVF256,Flat"``, ``"IVF256,PQ64"``,
    ``"HNSW32,Flat"``...), with the module's search conventions (plain L2 distances, clipped k).

    ``nprobe`` (IVF) and ``ef_search`` (HNSW) trade recall for speed. The distances are those faiss computes
    (exact for Flat codes, quantized for PQ), square-rooted. Missing results (faiss's ``-1``) are dropped only
    when k > n; otherwise a ``-1`` may remain where the index found fewer than k rows (IVF with few probes).
    """

    def __init__(
        self,
        descriptors: np.ndarray,
        factory: str,
        *,
        nprobe: int | None = None,
        ef_search: int | None = None,
        seed: int = 0,
    ) -> None:
        import faiss

        db = _check_descriptors(descriptors)
        _squared_norms(db, "descriptors")
        self.n, self.dim = (int(s) for s in db.shape)
        self.factory = factory
        try:
            self.index = faiss.index_factory(self.dim, factory, faiss.METRIC_L2)
        except RuntimeError as exc:
            raise RetrievalInputError(f"faiss cannot build index factory string {factory!r}: {exc}") from exc
        self._seed = int(seed)
        self.descriptors = db
        sample = training_sample(self)  # type: ignore[arg-type]
        with faiss_threads(build_threads()):
            if not self.index.is_trained:
                self.index.train(sample)
            for start, stop in _row_chunks(self.n, self.dim):
                self.index.add(np.asarray(db[start:stop], dtype=np.float32))
        ivf = faiss.try_extract_index_ivf(self.index) if "IVF" in factory else None
        if ivf is not None and nprobe is not None:
            ivf.nprobe = int(nprobe)
        if ef_search is not None and hasattr(self.index, "hnsw"):
            self.index.hnsw.efSearch = int(ef_search)

    def search(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Like :meth:`ExactIndex.search`, approximately."""
        k = _check_k(k)
        q = np.asarray(query)
        single = q.ndim == 1
        q2 = q[None, :] if single else q
        if q2.ndim != 2 or q2.shape[1] != self.dim:
            raise RetrievalInputError(f"query must have shape (dim,) or (m, dim) with dim={self.dim}, got {q.shape}")
        _check_float32_range(q)
        kk = min(k, self.n)
        threads = 1 if q2.shape[0] == 1 else None
        with faiss_threads(threads) if threads else contextlib.nullcontext():
            d2, idx = self.index.search(np.ascontiguousarray(q2, dtype=np.float32), kk)
        dist = np.sqrt(np.maximum(d2.astype(np.float64), 0.0))
        if single:
            return idx[0].astype(np.int64), dist[0]
        return idx.astype(np.int64), dist
