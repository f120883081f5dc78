"""The single-query path of the ``"pq"`` storage: the fast-scan pass and a float16 re-rank in one faiss call,
made exact in float64 (the proof is in :class:`_RefinedPQ`'s docstring)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from baselines.index.faiss_index import faiss_threads
from baselines.index.kernels import _U32, _exact_sq_of, _gamma

if TYPE_CHECKING:
    from baselines.index.exact import ExactIndex

#: Largest in-memory float32 database that gets the single-query refine path (its float16 copy is half its size).
_REFINE_MAX_BYTES = 1 << 30
_FLOAT16_MAX = float(np.finfo(np.float16).max)


class _RefinedPQ:
    """The single-query path of ``"pq"``: the fast-scan PQ pass and a re-rank of its ``candidates`` rows against a
    float16 copy of the database in one faiss call (``IndexRefine``), then made exact in float64.

    Why: at 10,000 x 2560 the general path (PQ scan, then numpy gathers the candidate rows) spends about as long
    gathering 200 float32 rows (2 MB) as scanning; the float16 rows are half the bytes and the C++ call has no
    Python between the passes (measured: ``python -m benchmarks.pq_single_query``).

    Exactness. faiss returns the ``m`` candidates with the smallest ``s_i = fl32(||q32 - h_i||^2)``, ``h_i`` the
    float16 rounding of row ``d_i``. With ``e_i = ||d_i - h_i||`` (float64, at build), ``e_q`` a bound on
    ``||q - q32||`` and ``t`` a bound on the float32 rounding of ``s_i`` (any summation order, either the
    ``(q - h)^2`` or the ``||q||^2 + ||h||^2 - 2 q.h`` form, factor 2 of margin), the triangle inequality gives
    ``lo_i = sqrt(max(s_i - t, 0)) - e_i - e_q <= ||q - d_i|| <= sqrt(s_i + t) + e_i + e_q = hi_i``.
    ``U``, the k-th smallest ``hi`` of the returned rows, bounds the k-th true distance; a returned row with
    ``lo_i > U`` cannot be in the top k, and neither can a candidate faiss did not return when
    ``sqrt(max(s_(m) - t, 0)) - max_i e_i - e_q > U``. Otherwise :meth:`search` returns ``None`` and the caller
    re-ranks every candidate. The rows left are re-ranked in float64, so the answer is the general path's (the
    exact re-rank of the candidates), ties included (tested). A database float16 cannot hold (a value beyond
    65504) is re-ranked from its float32 rows instead (``e_i = 0``).
    """

    def __init__(self, index: ExactIndex) -> None:
        import faiss

        self._db = db = index.descriptors
        finite16 = all(float(np.abs(rows).max(initial=0.0)) <= _FLOAT16_MAX for _, _, rows in index._row_blocks())
        if finite16:
            sq = faiss.IndexScalarQuantizer(index.dim, faiss.ScalarQuantizer.QT_fp16, faiss.METRIC_L2)
            err = np.empty(index.n, dtype=np.float64)
            max_h = 0.0
            for start, stop, rows in index._row_blocks():
                sq.add(rows)
                h = sq.reconstruct_n(start, stop - start).astype(np.float64)  # faiss's own float16 rounding
                max_h = max(max_h, float(np.sqrt(np.einsum("ij,ij->i", h, h).max(initial=0.0))))
                h -= rows
                err[start:stop] = np.sqrt(np.einsum("ij,ij->i", h, h))
            self.refine = faiss.IndexRefine(index._first_pass.index, sq)
            self._keep = sq  # IndexRefine does not own the refine index: keep it alive
            self._err = err * (1.0 + 1e-12) + 1e-300  # computed in float64: a relative 1e-12 covers its rounding
            self._err_max = float(self._err.max(initial=0.0))
        else:
            self.refine = faiss.IndexRefineFlat(index._first_pass.index, faiss.swig_ptr(db))
            self._err = np.zeros(index.n, dtype=np.float64)
            self._err_max, max_h = 0.0, index._max_norm
        self._max_h = max_h
        self._err_list: list[float] = self._err.tolist()  # read per returned row in plain Python (see search)
        self._params: dict[tuple[int, int], object] = {}  # faiss search parameters per (m, candidates)
        self._gamma = 2.0 * _gamma(index.dim + 3, _U32)

    def search(self, q: np.ndarray, qn: float, k: int, candidates: int, q32: np.ndarray | None = None,
               ) -> tuple[np.ndarray, np.ndarray] | None:
        """The exact top k of the PQ pass's ``candidates`` best rows for the float64 query ``q`` (norm ``qn``;
        ``q32``: its float32 rounding when the caller has it), or ``None`` (see above).

        The bounds are evaluated on the ``m`` (about k + 8) returned rows in plain Python floats: after the scan
        has flushed the caches, a dozen small numpy calls cost more than the arithmetic (measured 0.06 ms of
        0.63 at 10,000 x 2560)."""
        import faiss

        m = min(candidates, max(2 * k, k + 8))
        params = self._params.get((m, candidates))
        if params is None:
            params = faiss.IndexRefineSearchParameters(k_factor=(candidates + 0.5) / m)
            self._params[(m, candidates)] = params
        if q32 is None:
            q32 = q.astype(np.float32)
        dist = np.empty(m, dtype=np.float32)
        idx = np.empty(m, dtype=np.int64)
        with faiss_threads(1):
            self.refine.search_c(1, faiss.swig_ptr(q32), m, faiss.swig_ptr(dist), faiss.swig_ptr(idx), params)
        pairs = [(x, i) for x, i in zip(dist.tolist(), idx.tolist()) if i >= 0]  # -1: fewer than m candidates
        if len(pairs) < k:
            return None
        side = qn + self._max_h
        t = self._gamma * side * side + 1e-300
        e_q = _U32 * qn + 1e-30
        err = self._err_list
        upper = sorted(math.sqrt(x + t) + err[i] + e_q for x, i in pairs)[k - 1]
        if len(pairs) == m and m < candidates:  # could a candidate faiss did not return be in the top k?
            if math.sqrt(max(pairs[-1][0] - t, 0.0)) - self._err_max - e_q <= upper:
                return None
        keep = np.array([i for x, i in pairs if math.sqrt(max(x - t, 0.0)) - err[i] - e_q <= upper], dtype=np.int64)
        sq = _exact_sq_of(self._db, keep, q)
        order = np.lexsort((keep, sq))[:k]
        return keep[order], np.sqrt(sq[order])


def _refine_index(index: ExactIndex) -> _RefinedPQ | None:
    """The single-query refine path, only for ``"pq"`` on an in-memory float32 database <= 1 GiB."""
    db = index.descriptors
    if (index.storage != "pq" or not index._direct or isinstance(db, np.memmap)
            or db.nbytes > _REFINE_MAX_BYTES):
        return None
    return _RefinedPQ(index)
