"""The compressed first passes of :class:`~baselines.index.exact.ExactIndex`: each scans codes of the database
and returns the best ``candidates`` rows, which the index then re-ranks exactly."""

from __future__ import annotations

import contextlib
from typing import TYPE_CHECKING

import numpy as np

from baselines.index.faiss_index import build_threads, faiss_threads, training_sample
from baselines.index.kernels import _blocked_matvec
from placebench.errors import RetrievalInputError

if TYPE_CHECKING:
    from baselines.index.exact import ExactIndex


class _FaissPass:
    """A faiss index over the database, searched single-threaded for single queries."""

    def __init__(self, faiss_index: object, encode: object = None) -> None:
        self.index = faiss_index
        self.encode = encode

    def search(self, q32: np.ndarray, ncand: int) -> np.ndarray:
        x = q32 if self.encode is None else self.encode(q32)
        threads = 1 if q32.shape[0] == 1 else None
        with faiss_threads(threads) if threads else contextlib.nullcontext():
            _, idx = self.index.search(np.ascontiguousarray(x), ncand)
        return idx


def _scalar_pass(qtype_name: str):
    def build(index: ExactIndex, **_: object) -> _FaissPass:
        import faiss

        sq = faiss.IndexScalarQuantizer(index.dim, getattr(faiss.ScalarQuantizer, qtype_name), faiss.METRIC_L2)
        with faiss_threads(build_threads()):
            sq.train(training_sample(index))
            for _, _, rows in index._row_blocks():
                sq.add(rows)
        return _FaissPass(sq)

    return build


def _binary_pass(index: ExactIndex, **_: object) -> _FaissPass:
    import faiss

    mean = np.zeros(index.dim, dtype=np.float64)
    for _, _, rows in index._row_blocks():
        mean += rows.sum(axis=0, dtype=np.float64)
    mean = (mean / index.n).astype(np.float32)
    nbits = 8 * ((index.dim + 7) // 8)
    binary = faiss.IndexBinaryFlat(nbits)

    def encode(x: np.ndarray) -> np.ndarray:
        return np.packbits(x > mean, axis=1)

    with faiss_threads(build_threads()):
        for _, _, rows in index._row_blocks():
            binary.add(encode(rows))
    return _FaissPass(binary, encode)


def _pq_pass(index: ExactIndex, *, pq_m: int | None = None, **_: object) -> _FaissPass:
    """faiss fast-scan product quantizer ``PQ{m}x4fs``: m sub-vectors of 4 bits, SIMD lookup-table scan."""
    import faiss

    dim = index.dim
    if pq_m is None:
        pq_m = max(m for m in range(1, max(1, dim // 4) + 1) if dim % m == 0)
    if int(pq_m) < 1 or dim % int(pq_m) != 0:
        raise RetrievalInputError(f"pq_m={pq_m} must divide the descriptor dimension {dim}")
    pq = faiss.IndexPQFastScan(dim, int(pq_m), 4, faiss.METRIC_L2)
    pq.pq.cp.min_points_per_centroid = 1  # small databases: train anyway, without faiss's stderr warning
    with faiss_threads(build_threads()):
        pq.train(training_sample(index, 5_000))
        for _, _, rows in index._row_blocks():
            pq.add(rows)
    return _FaissPass(pq)


class _PrefixPass:
    """float32 BLAS scan of the leading coordinates: ||p||^2 - 2 q_p . p."""

    def __init__(self, index: ExactIndex, *, prefix_dim: int | None = None, **_: object) -> None:
        p = max(1, index.dim // 8) if prefix_dim is None else int(prefix_dim)
        if not 1 <= p <= index.dim:
            raise RetrievalInputError(f"prefix_dim must be in [1, {index.dim}], got {prefix_dim}")
        self.p = p
        self.codes = np.empty((index.n, p), dtype=np.float32)
        for start, stop, rows in index._row_blocks():
            self.codes[start:stop] = rows[:, :p]
        self.sqnorms = np.einsum("ij,ij->i", self.codes, self.codes)

    def search(self, q32: np.ndarray, ncand: int) -> np.ndarray:
        qp = np.ascontiguousarray(q32[:, : self.p])
        dots = _blocked_matvec(self.codes, qp[0])[None, :] if qp.shape[0] == 1 else qp @ self.codes.T
        approx = self.sqnorms - 2.0 * dots
        return np.argpartition(approx, ncand - 1, axis=1)[:, :ncand]


_FIRST_PASSES = {
    "float16": _scalar_pass("QT_fp16"),
    "int8": _scalar_pass("QT_8bit"),
    "binary": _binary_pass,
    "pq": _pq_pass,
    "prefix": _PrefixPass,
}
