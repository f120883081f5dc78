""":class:`ExactIndex`: exact L2 search, fast for one query at a time, with optional compressed first passes
(the conventions and why faiss alone is slow here: :mod:`baselines.index`)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Literal

import numpy as np

from baselines.index.checks import _BLOCK_ELEMENTS, _check_descriptors, _check_float32_range, _check_k, _squared_norms
from baselines.index.first_passes import _FIRST_PASSES
from baselines.index.kernels import (
    _DOT_COLUMNS,
    _U32,
    _U64,
    _blocked_matvec,
    _exact_sq_of,
    _gamma,
    _partial_dots,
    _sq_norm,
    _torch_matvec,
    _torch_view,
    compiled_sums,
)
from baselines.index.refined_pq import _refine_index, _RefinedPQ
from placebench.errors import RetrievalInputError
from placebench.thread_pools import cpu_count, spare_cores

__all__ = ["STORAGES", "ExactIndex", "Storage"]

#: Narrowest rows whose single-query scan is summed in column blocks (:data:`_DOT_COLUMNS` each, a bound 10x
#: tighter at d = 20,480): below it one contiguous scan with its full-length bound leaves about k candidates
#: anyway (measured per call, best of 30, loaded 2-core machine: 100 x 2560 81 us against 90 us in blocks,
#: 1,000 x 2560 184 against 233, 1,000 x 4096 278 against 361; at 111 x 20,480 the blocks win, 453 against
#: 564 us, as the loose bound keeps 15 candidates)
_PARTIAL_MIN_DIM = 4 * _DOT_COLUMNS

Storage = Literal["float32", "float16", "int8", "binary", "pq", "prefix"]
#: First-pass storages. ``float32`` is exact; the others scan compressed codes, keep the best ``candidates``
#: rows and re-rank them exactly in float64 from the original descriptors (which may stay on disk, memory-mapped).
STORAGES: tuple[str, ...] = ("float32", "float16", "int8", "binary", "pq", "prefix")
#: ``blas_threads="auto"`` scans single-threaded on an oversubscribed machine only up to this database size.
_ONE_THREAD_MAX_BYTES = 1 << 25


class ExactIndex:
    """Exact L2 nearest-neighbour search, fast for one query at a time; optional compressed first pass.

    Args:
        descriptors: ``(n, dim)`` array: float32 in memory or memory-mapped (``np.load(..., mmap_mode="r")``)
            is the fast path; any other dtype (e.g. a float16 memmap) or ``chunk_rows`` set is searched in
            row chunks, so the database is never converted or loaded whole. The array is *not* copied: the
            caller must not modify it while the index is in use.
        storage: ``"float32"``: exact search (below). Otherwise a compressed first pass keeps the
            ``candidates`` best rows, which are then re-ranked exactly (float64 distances from
            ``descriptors``): ``"float16"``/``"int8"`` (faiss scalar quantizers), ``"binary"`` (sign bits
            of the mean-centred descriptor, Hamming scan with faiss ``IndexBinaryFlat``), ``"pq"`` (faiss
            fast-scan product quantizer ``PQ{pq_m}x4fs``: ``pq_m`` sub-vectors of 4 bits, SIMD scan; single
            queries on an in-memory float32 database re-rank the candidates against a float16 copy in C++
            first, which costs half the database's size again: see ``_RefinedPQ``),
            ``"prefix"`` (float32 BLAS scan of the first ``prefix_dim`` coordinates: effective for
            PCA-whitened descriptors, whose leading coordinates carry the most variance). A compressed
            pass can miss a true neighbour; with ``candidates >= n`` every row is re-ranked and the answer
            is exact.
        candidates: number of first-pass candidates re-ranked exactly (ignored for ``float32``; at least k).
        chunk_rows: force chunked search with this many rows per chunk (default: only for non-float32 or
            non-contiguous arrays, about 2^24 elements per chunk).
        pq_m: number of PQ sub-vectors (must divide dim; default: the largest divisor of dim <= dim / 4).
        prefix_dim: leading coordinates scanned by ``"prefix"`` (default: dim / 8, at least 1).
        seed: seed of the quantizer training samples.
        blas_threads: the single-query mat-vec of the exact float32 pass: ``"all"`` (one OpenBLAS sgemv,
            threaded: fastest on an idle machine, the scan is memory-bandwidth bound), ``"one"`` (row blocks
            small enough for OpenBLAS to run each on one thread: never waits for another core) or ``"auto"``
            (default: ``"one"`` for a database of at most 32 MiB while other processes hold more than half a
            core, :func:`placebench.thread_pools.spare_cores`, sampled at most once a second, else ``"all"``).
            Measured on the shared 2-core machine at load 13-17: a threaded sgemv over 1,000-3,000 x 2560
            (10-31 MB) took 20-52 ms (its worker thread waits for a core), single-threaded 1.2-2.1 ms; from
            about 50 MB on (10,000 x 1280
            and larger) the threaded scan was as fast or faster even under that load (the wait is a fixed cost,
            the scan time grows with the database). The answer is the same either way (the exactness bound
            holds for any summation order).
        scan: who computes the single-query float32 scan of an in-memory float32 database: ``"numpy"``
            (OpenBLAS, sized by ``blas_threads``) or ``"torch"`` (``torch.mv`` on a zero-copy view, on torch's
            own OpenMP pool at ``torch.get_num_threads()``). A torch localizer passes ``"torch"``: right after
            its network's forward that pool's threads are awake, so the scan runs on every core without
            waking another pool (measured in ``unified``'s step, 111 x 20,480 database: 0.25 ms against
            0.72 ms for the single-threaded OpenBLAS scan, and 3.3 ms for a threaded one, whose worker must
            first be woken). The answer is the same either way (the exactness bound holds for any summation
            order); batches and chunked databases always scan with numpy.

    Exactness of ``"float32"``: the first pass computes ``a_i = ||d_i||^2 - 2 fl32(q . d_i)`` (BLAS, float32
    accumulation, norms in float64). Any summation order of an n-term float32 dot product errs by at most
    ``gamma_n ||q|| ||d_i||`` (Higham, Thm 3.5), so ``|a_i - (e_i - ||q||^2)| <= tau`` with
    ``tau = 2 (2 gamma_dim ||q|| max||d|| + ...)`` (conversion and float64 terms included, factor 2 of safety
    margin). Every true top-k row then satisfies ``a_i <= a_(k) + 2 tau`` (``a_(k)``: k-th smallest ``a``),
    so re-ranking exactly all rows under that threshold returns the brute-force answer, ties included; the
    threshold keeps typically k to a few dozen rows. Single queries for ``k <= 64`` re-rank them compiled
    (:mod:`baselines.index.pairwise_sums`: numpy's own float64 summation order, a fifth of its cost per row) in
    increasing ``a_i``, and stop at the first row with ``a_i > e_k - ||q||^2 + tau`` (``e_k``: the k-th smallest
    exact distance so far), whose true distance, and every later row's, exceeds ``e_k``; without numba they
    re-rank with numpy.
    """

    def __init__(
        self,
        descriptors: np.ndarray,
        storage: Storage | str = "float32",
        *,
        candidates: int = 100,
        chunk_rows: int | None = None,
        pq_m: int | None = None,
        prefix_dim: int | None = None,
        seed: int = 0,
        blas_threads: Literal["auto", "all", "one"] | str = "auto",
        scan: Literal["numpy", "torch"] | str = "numpy",
    ) -> None:
        db = _check_descriptors(descriptors)
        if scan not in ("numpy", "torch"):
            raise RetrievalInputError(f"scan must be 'numpy' or 'torch', got {scan!r}")
        self.scan: str = scan
        if blas_threads not in ("auto", "all", "one"):
            raise RetrievalInputError(f"blas_threads must be 'auto', 'all' or 'one', got {blas_threads!r}")
        self.blas_threads: str = blas_threads
        if storage not in STORAGES:
            raise RetrievalInputError(f"unknown storage {storage!r}; expected one of {', '.join(STORAGES)}")
        if chunk_rows is not None and (isinstance(chunk_rows, bool) or int(chunk_rows) < 1):
            raise RetrievalInputError(f"chunk_rows must be a positive integer or None, got {chunk_rows!r}")
        self.storage: str = storage
        self.candidates: int = _check_k(candidates)
        self._db = db
        self.n, self.dim = (int(s) for s in db.shape)
        self._chunk_rows = int(chunk_rows) if chunk_rows is not None else max(1, _BLOCK_ELEMENTS // self.dim)
        self._direct = chunk_rows is None and db.dtype == np.float32 and db.flags.c_contiguous
        self._sqnorms = _squared_norms(db, "descriptors")
        self._sqnorms32 = self._sqnorms.astype(np.float32)
        self._max_norm = float(np.sqrt(self._sqnorms.max()))
        self._seed = int(seed)
        self._first_pass = None
        self._refine: _RefinedPQ | None = None
        self._torch_db = _torch_view(db) if scan == "torch" and self._direct else None
        # the compiled selection and re-rank of single queries (baselines/index/pairwise_sums.py), or None
        self._sums = compiled_sums() if self._direct else None
        self._kernel_db = np.asarray(db)  # a plain ndarray view (a memmap is a subclass, which numba does not take)
        self._plan = self._sums.summation_plan(self.dim) if self._sums is not None else None
        self._tau_scan = self._tau_coefficients()  # the bound of one full-length float32 scan (the kernels')
        self._cores = cpu_count()  # a syscall: once, not on every single query
        if storage != "float32":
            self._first_pass = _FIRST_PASSES[storage](self, pq_m=pq_m, prefix_dim=prefix_dim)
            self._refine = _refine_index(self)

    # ------------------------------------------------------------------ public API

    @property
    def descriptors(self) -> np.ndarray:
        """The database array searched (not a copy)."""
        return self._db

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        extra = "" if self.storage == "float32" else f", candidates={self.candidates}"
        return f"ExactIndex(n={self.n}, dim={self.dim}, storage={self.storage!r}{extra})"

    def search(self, query: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The k nearest database rows of ``query``: ``(indices int64, distances float64 plain L2)``.

        A 1-D query gives 1-D arrays of length ``min(k, n)``; a 2-D ``(m, dim)`` batch gives ``(m, min(k, n))``
        arrays. Sorted by distance, ties by lowest index.
        """
        k = _check_k(k)
        if (self._first_pass is None and self._direct and type(query) is np.ndarray and query.ndim == 1
                and query.dtype == np.float32 and query.shape[0] == self.dim and query.flags.c_contiguous):
            # the online path, fewest calls: a float32 query is in float32's range iff it is finite, and its
            # float64 squared norm (needed for the bound anyway) is finite iff every entry is
            kk = min(k, self.n)
            if self._compiled_for(kk):  # NaN or inf: the general checks below say so
                found = self._compiled_top_k(query, query, kk)
                if found is not None:
                    return found
            q = query.astype(np.float64)
            qq = _sq_norm(q)
            if math.isfinite(qq):
                return self._search_direct(q, query, min(k, self.n), qq)
        q, single = self._check_query(query)
        kk = min(k, self.n)
        if single and self._refine is not None and kk < self.candidates < self.n:
            raw = np.asarray(query)
            q32 = raw if raw.dtype == np.float32 and raw.flags.c_contiguous else None
            found = self._refine.search(q, math.sqrt(_sq_norm(q)), kk, self.candidates, q32)
            if found is not None:
                return found
        if single and self._first_pass is None:  # the online path: as little work as possible after the scan
            raw = np.asarray(query)
            q32 = raw if raw.dtype == np.float32 and raw.flags.c_contiguous else q.astype(np.float32)
            if self._direct:
                return self._search_direct(q, q32, kk)
            approx = self._approx_sq(q32[None, :])[0]
            return self._rerank(q, self._exact_candidates(q, approx, kk), kk)
        q2 = q[None, :] if single else q
        m = q2.shape[0]
        indices = np.empty((m, kk), dtype=np.int64)
        distances = np.empty((m, kk), dtype=np.float64)
        block = max(1, _BLOCK_ELEMENTS // self.n)
        for start in range(0, m, block):
            stop = min(m, start + block)
            q32 = q2[start:stop].astype(np.float32)
            if self._first_pass is None:
                approx = self._approx_sq(q32)
                for r in range(stop - start):
                    i = start + r
                    cand = self._exact_candidates(q2[i], approx[r], kk)
                    indices[i], distances[i] = self._rerank(q2[i], cand, kk)
            else:
                ncand = max(self.candidates, kk)
                cands = None if ncand >= self.n else self._first_pass.search(q32, ncand)
                for r in range(stop - start):
                    i = start + r
                    if cands is None:
                        cand = np.arange(self.n)
                    else:
                        row = cands[r]
                        cand = np.unique(row[row >= 0])
                        if len(cand) < kk:  # the first pass returned fewer rows than asked: search everything
                            cand = np.arange(self.n)
                    indices[i], distances[i] = self._rerank_candidates(q2[i], q32[r], cand, kk)
        if single:
            return indices[0], distances[0]
        return indices, distances

    # ------------------------------------------------------------------ internals

    def _check_query(self, query: np.ndarray) -> tuple[np.ndarray, bool]:
        """float64 query, (dim,) or (m, dim); whether it was a single 1-D query."""
        q = np.asarray(query)
        if q.dtype.kind not in "fiu":
            raise RetrievalInputError(f"query must be a real numeric array, got dtype {q.dtype}")
        if q.ndim not in (1, 2):
            raise RetrievalInputError(f"query must be 1-D (dim,) or 2-D (m, dim), got shape {q.shape}")
        if q.shape[-1] != self.dim:
            raise RetrievalInputError(f"query has dimension {q.shape[-1]}, the database has dimension {self.dim}")
        q = q.astype(np.float64, copy=False)
        _check_float32_range(q)
        return q, q.ndim == 1

    def _row_blocks(self) -> Iterator[tuple[int, int, np.ndarray]]:
        """(start, stop, float32 rows) chunks of the database."""
        for start in range(0, self.n, self._chunk_rows):
            stop = min(self.n, start + self._chunk_rows)
            yield start, stop, np.asarray(self._db[start:stop], dtype=np.float32)

    def _search_direct(self, q: np.ndarray, q32: np.ndarray, k: int, qq: float | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """One query (float64 ``q``, its float32 ``q32``) over the in-memory float32 database: scan, candidates
        within the bound, exact re-rank; ``qq``: ``q @ q`` (:func:`_sq_norm`) when known. With the compiled
        kernels, one float32 scan and then one call for the rest (:func:`baselines.index.pairwise_sums.top_k`);
        without them, column-blocked partial sums for a tighter bound and candidates narrowed when many, as
        numpy's re-rank costs 4x as much per row."""
        if self._compiled_for(k):
            found = self._compiled_top_k(q32, np.ascontiguousarray(q, dtype=np.float64), k)
            if found is not None:  # always: the caller checked that q is finite
                return found
        approx, terms = self._approx_sq_single(q32)
        cand = self._tighten(q, q32, self._exact_candidates(q, approx, k, qq, terms), k, terms, qq)
        return self._rerank(q, cand, k)

    def _compiled_for(self, k: int) -> bool:
        """Whether a single query for ``k`` rows goes through the compiled kernels (:meth:`_compiled_top_k`)."""
        return self._sums is not None and k <= self._sums.top_k_max and k < self.n

    def _compiled_top_k(self, q32: np.ndarray, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The exact top ``k`` of one query by the compiled kernels: the float32 scan of ``q32`` here, then
        :func:`baselines.index.pairwise_sums.top_k` with ``q`` (``q32`` itself, or the float64 query whose
        float32 rounding it is); None when ``q`` is not finite."""
        idx, sq, finite, _ = self._sums.top_k(self._kernel_db, self._dots_single(q32), self._sqnorms, q, k,
                                              self._tau_scan, *self._plan)
        return (idx, np.sqrt(sq)) if finite else None

    def _approx_sq_single(self, q32: np.ndarray) -> tuple[np.ndarray, int]:
        """One query over the in-memory float32 database: ``(a, terms)``, ``a_i = ||d_i||^2 - 2 q . d_i`` with the
        dot product as float32 BLAS partial sums over at most :data:`_DOT_COLUMNS` columns each, accumulated
        and combined in float64; ``terms``: the length of one float32 partial sum (for the error bound).
        With ``scan="torch"``: one full-length float32 ``torch.mv`` (``terms = dim``; :meth:`_tighten` narrows
        a wide database's candidates afterwards)."""
        if self._torch_db is not None or self.dim < _PARTIAL_MIN_DIM or self._db.nbytes > _ONE_THREAD_MAX_BYTES:
            # torch's scan (then _tighten), narrow rows, or large databases: one contiguous scan (column blocks
            # are strided BLAS calls, measured 2-11x slower at 10,000 x 2560 and 1,000 x 20,480), where the scan,
            # not the few re-ranked rows, dominates
            return self._approx_sq(q32[None, :])[0], self.dim
        dots = _partial_dots(self._db, q32, one_thread=self._one_blas_thread())
        dots *= -2.0
        dots += self._sqnorms
        return dots, _DOT_COLUMNS

    def _approx_sq(self, q32: np.ndarray) -> np.ndarray:
        """a[r, i] = fl32(||d_i||^2 - 2 q_r . d_i), shape (m, n), float32 (one BLAS scan, or ``torch.mv`` for one
        query with ``scan="torch"``, then in place)."""
        m = q32.shape[0]
        if self._direct:
            dots = q32 @ self._db.T if m > 1 else self._dots_single(q32[0])[None, :]
        else:
            dots = np.empty((m, self.n), dtype=np.float32)
            for start, stop, rows in self._row_blocks():
                dots[:, start:stop] = q32 @ rows.T
        dots *= -2.0
        dots += self._sqnorms32
        return dots

    def _dots_single(self, q32: np.ndarray) -> np.ndarray:
        """``db @ q32`` (float32) of one query over the in-memory database: ``torch.mv`` with ``scan="torch"``,
        else one OpenBLAS sgemv, threaded or in single-threaded row blocks (``blas_threads``)."""
        if self._torch_db is not None:
            return _torch_matvec(self._torch_db, q32)
        if self._one_blas_thread():
            return _blocked_matvec(self._db, q32)
        return self._db @ q32

    def _one_blas_thread(self) -> bool:
        """Whether the single-query mat-vec runs as single-threaded blocks (see ``blas_threads``)."""
        if self.blas_threads != "auto":
            return self.blas_threads == "one"
        if self._db.nbytes > _ONE_THREAD_MAX_BYTES:
            return False
        # the cores the *other* processes leave (this process's own threads do not count, unlike in the load
        # average, which also lags a minute behind): sampled at most once a second
        return spare_cores() < self._cores - 0.5

    def _tau(self, q: np.ndarray, qq: float | None = None, terms: int | None = None) -> float:
        """Bound on |a_i - (e_i - ||q||^2)| for every row i (see the class docstring); ``qq``: ``q @ q``;
        ``terms``: the length of each float32 partial dot product (default: ``dim``, one sum)."""
        c0, c1, c2 = self._tau_coefficients(terms)
        qn = math.sqrt(_sq_norm(q) if qq is None else qq)
        return c0 + qn * (c1 + qn * c2)

    def _tau_coefficients(self, terms: int | None = None) -> tuple[float, float, float]:
        """``(c0, c1, c2)`` with ``tau = c0 + c1 |q| + c2 |q|^2`` (:meth:`_tau`), twice the sum of: the float32
        dot products ``2 gamma_terms |q| max|d|`` (times 2 in a), the float64 -> float32 conversion of query and
        database ``4 u32 |q| max|d|``, the float32 norms and combination ``2 u32 (max|d|^2 + |q| max|d|)``, and the
        float64 norms and exact distances ``4 gamma_(dim+2) (|q| + max|d|)^2`` (factor 2: safety margin).
        With partial sums over ``terms`` columns accumulated in float64, sum_b gamma_terms |q_b| . |d_b| <=
        gamma_terms |q| |d| (Cauchy-Schwarz); the float64 accumulation is covered by the float64 term."""
        big = self._max_norm
        g32 = _gamma(self.dim if terms is None else terms, _U32)
        g64 = 4.0 * _gamma(self.dim + 2, _U64)
        c0 = 2.0 * (2.0 * _U32 * big * big + g64 * big * big) + 1e-30
        c1 = 2.0 * ((2.0 * g32 + 6.0 * _U32) * big + 2.0 * g64 * big)
        return c0, c1, 2.0 * g64

    def _exact_candidates(self, q: np.ndarray, approx: np.ndarray, k: int, qq: float | None = None,
                          terms: int | None = None) -> np.ndarray:
        """Every row whose approximate distance is within 2 tau of the k-th smallest: a superset of the top k."""
        if k >= self.n:
            return np.arange(self.n)
        kth = float(np.partition(approx, k - 1)[k - 1])
        return np.flatnonzero(approx <= kth + 2.0 * self._tau(q, qq, terms))

    def _tighten(self, q: np.ndarray, q32: np.ndarray, cand: np.ndarray, k: int, terms: int,
                 qq: float | None = None) -> np.ndarray:
        """Candidates of a full-length float32 scan of a wide database (``terms > _DOT_COLUMNS``) narrowed when
        there are many (more than ``k + 8``): their rows' dot products again as float32 partial sums over
        :data:`_DOT_COLUMNS` columns accumulated in float64, whose bound (gamma_2048, not gamma_dim) is up to
        10x tighter, then the rows within twice that bound of the k-th smallest. Still a superset of the top k:
        the top k lie among the candidates, so the k-th smallest tight value among them is within the tight
        bound of the true k-th distance (the argument of :meth:`_exact_candidates`). Costs a gather of the
        candidate rows, far less than re-ranking them in float64."""
        if terms <= _DOT_COLUMNS or len(cand) <= k + 8:
            return cand
        approx = self._sqnorms[cand] - 2.0 * _partial_dots(self._db[cand], q32)
        kth = float(np.partition(approx, k - 1)[k - 1])
        return cand[approx <= kth + 2.0 * self._tau(q, qq, _DOT_COLUMNS)]

    def _rerank(self, q: np.ndarray, cand: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact float64 distances of the (sorted, unique) candidate rows; the k best by (distance, index)."""
        sq = _exact_sq_of(self._db, cand, q)
        order = np.lexsort((cand, sq))[:k]
        return cand[order], np.sqrt(sq[order])

    def _rerank_candidates(
        self, q: np.ndarray, q32: np.ndarray, cand: np.ndarray, k: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Exact top k among many first-pass candidates: gather them once as float32, one BLAS pass
        (``a_i`` as in the exact search), keep those within the exactness bound, then float64 on those."""
        if len(cand) <= 2 * k or len(cand) > self._chunk_rows:
            return self._rerank(q, cand, k)
        rows = np.asarray(self._db[cand], dtype=np.float32)
        approx = _blocked_matvec(rows, q32)
        approx *= -2.0
        approx += self._sqnorms32[cand]
        kth = float(np.partition(approx, k - 1)[k - 1])
        keep = np.flatnonzero(approx <= kth + 2.0 * self._tau(q))
        sub = cand[keep]
        sq = _exact_sq_of(rows, keep, q)
        order = np.lexsort((sub, sq))[:k]
        return sub[order], np.sqrt(sq[order])
