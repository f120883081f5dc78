"""Nearest-neighbour search over descriptor databases: exact, fast for single online queries, memory-bounded.

The localizers answer one frame at a time, so the path that matters is the latency of *one* query against
the whole database. :class:`ExactIndex` is that path.

Conventions (every search function in this module):

* ``search(query, k)`` takes a 1-D query of length ``dim`` (returns 1-D arrays of length ``min(k, n)``) or a
  2-D batch ``(m, dim)`` (returns ``(m, min(k, n))`` arrays). ``k`` larger than the database is clipped to
  ``n`` (no ``-1`` padding, unlike faiss).
* ``distances`` are **plain Euclidean** (L2, *not* squared): ``sqrt(sum_j (q_j - d_j)^2)``, computed in
  float64 from the stored values (float32/float16 descriptors are converted to float64 exactly), returned as
  float64. The unified localizer's similarity 1/d uses them directly.
* Results are sorted by distance, ascending; **ties are broken by the lowest database index first**.
* ``storage="float32"`` is *exact*: the answer equals the brute-force answer ``lexsort((index, d))[:k]`` of the
  float64 distances to every database row, including ties. See :class:`ExactIndex` for the proof sketch.

Why faiss is slow for single queries here (measured on the project's 2-core machine, faiss-cpu 1.15.1):
``IndexFlatL2.search`` with one query does not use BLAS (its BLAS path starts at
``faiss.cvar.distance_compute_blas_threshold`` query*database products and, forced on, runs a 1-row sgemm
that is slower still) and it parallelises over *queries*, so one query runs its own scalar-per-row distance
loop on one core while the other core idles: about 8-9 ms at 10,000 x 2560, versus about 2 ms for one
OpenBLAS ``sgemv`` (two threads, memory-bandwidth bound). :class:`ExactIndex` therefore computes
``||d||^2 - 2 q.d`` with one BLAS mat-vec over the (contiguous, float32) database with ``||d||^2``
precomputed, selects candidates with ``argpartition``-style selection, and re-ranks the few candidates
exactly. When other processes hold a core a threaded sgemv waits for a descheduled OpenBLAS worker, so the
single-query scan of a small (<= 32 MiB) database then runs single-threaded (``blas_threads="auto"``). See
docs/performance.md for the measurements.
"""

from __future__ import annotations

import contextlib
import inspect
import math
import numbers
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from placebench.atomic import atomic_path
from placebench.errors import MissingDependencyError, RetrievalInputError
from placebench.thread_pools import cpu_count, spare_cores

__all__ = [
    "STORAGES",
    "ApproximateIndex",
    "ExactIndex",
    "build_threads",
    "check_index_spec",
    "faiss_threads",
    "load_descriptors",
    "make_index",
    "save_descriptors",
    "top_k_agreement",
    "write_descriptors",
]

Storage = Literal["float32", "float16", "int8", "binary", "pq", "prefix"]
#: First-pass storages. ``float32`` is exact; the others scan compressed codes, keep the best ``candidates``
#: rows and re-rank them exactly in float64 from the original descriptors (which may stay on disk, memory-mapped).
STORAGES: tuple[str, ...] = ("float32", "float16", "int8", "binary", "pq", "prefix")

_U32 = float(np.finfo(np.float32).eps) / 2  # unit roundoff of float32
_U64 = float(np.finfo(np.float64).eps) / 2
#: Elements per block of float64 work (about 128 MB): bounds the temporary memory of chunked passes.
_FLOAT32_MAX = float(np.finfo(np.float32).max)
_BLOCK_ELEMENTS = 1 << 24
#: Largest matrix (elements) of one single-threaded BLAS mat-vec for the *small* products of a single query
#: (first-pass prefix scan, candidate re-rank). OpenBLAS 0.3.31 runs an sgemv on one thread below about 400k
#: elements and threaded above; on a shared, oversubscribed machine a threaded sgemv waits for a descheduled
#: worker thread (measured: 30-45 ms instead of 0.05 ms for 200 x 2560 at load 17 on 2 cores), so these products
#: are split into row blocks below the threshold. The full-database exact pass stays one threaded sgemv: it is
#: memory-bandwidth bound and about 2x faster with both cores on an idle machine.
_SINGLE_THREAD_ELEMENTS = 1 << 18
#: ``blas_threads="auto"`` scans single-threaded on an oversubscribed machine only up to this database size.
_ONE_THREAD_MAX_BYTES = 1 << 25
#: Columns per float32 partial dot product of the single-query scan of a wide (d > this), small (at most
#: ``_ONE_THREAD_MAX_BYTES``) database: the
#: partial sums are accumulated in float64, so the rounding-error bound of the scan is gamma_2048, not
#: gamma_d (10x tighter at d = 20,480), and about 10x fewer rows fall within it and need the float64 re-rank
#: (measured: about half of a 100 x 20,480 database before, which cost 3x the mat-vec itself).
_DOT_COLUMNS = 2048
#: float64 elements of the exact re-rank's working buffer (256 KiB, well inside a core's L2 cache)
_RERANK_ELEMENTS = 1 << 15


def _gamma(n: int, u: float) -> float:
    """Higham's gamma_n = n u / (1 - n u): bounds the rounding error of any n-term dot product ordering."""
    nu = n * u
    if nu >= 0.5:
        return float("inf")
    return nu / (1.0 - nu)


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
    threshold keeps typically k to a few dozen rows.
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
            q = query.astype(np.float64)
            qq = float(q @ q)
            if math.isfinite(qq):
                return self._search_direct(q, query, min(k, self.n), qq)
        q, single = self._check_query(query)
        kk = min(k, self.n)
        if single and self._refine is not None and kk < self.candidates < self.n:
            raw = np.asarray(query)
            q32 = raw if raw.dtype == np.float32 and raw.flags.c_contiguous else None
            found = self._refine.search(q, math.sqrt(float(q @ q)), kk, self.candidates, q32)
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
        within the bound, narrowed when many, exact re-rank; ``qq``: ``q @ q`` when known."""
        approx, terms = self._approx_sq_single(q32)
        cand = self._tighten(q, q32, self._exact_candidates(q, approx, k, qq, terms), k, terms, qq)
        return self._rerank(q, cand, k)

    def _approx_sq_single(self, q32: np.ndarray) -> tuple[np.ndarray, int]:
        """One query over the in-memory float32 database: ``(a, terms)``, ``a_i = ||d_i||^2 - 2 q . d_i`` with the
        dot product as float32 BLAS partial sums over at most :data:`_DOT_COLUMNS` columns each, accumulated
        and combined in float64; ``terms``: the length of one float32 partial sum (for the error bound).
        With ``scan="torch"``: one full-length float32 ``torch.mv`` (``terms = dim``; :meth:`_tighten` narrows
        a wide database's candidates afterwards)."""
        if self._torch_db is not None or self.dim <= _DOT_COLUMNS or self._db.nbytes > _ONE_THREAD_MAX_BYTES:
            # torch's scan (then _tighten), or large databases: one contiguous scan (column blocks are strided
            # BLAS calls, measured 2-11x slower at 10,000 x 2560 and 1,000 x 20,480), where the scan, not the
            # few re-ranked rows, dominates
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
            if m > 1:
                dots = q32 @ self._db.T
            elif self._torch_db is not None:
                dots = _torch_matvec(self._torch_db, q32[0])[None, :]
            elif self._one_blas_thread():
                dots = _blocked_matvec(self._db, q32[0])[None, :]
            else:
                dots = (self._db @ q32[0])[None, :]
        else:
            dots = np.empty((m, self.n), dtype=np.float32)
            for start, stop, rows in self._row_blocks():
                dots[:, start:stop] = q32 @ rows.T
        dots *= -2.0
        dots += self._sqnorms32
        return dots

    def _one_blas_thread(self) -> bool:
        """Whether the single-query mat-vec runs as single-threaded blocks (see ``blas_threads``)."""
        if self.blas_threads != "auto":
            return self.blas_threads == "one"
        if self._db.nbytes > _ONE_THREAD_MAX_BYTES:
            return False
        # the cores the *other* processes leave (this process's own threads do not count, unlike in the load
        # average, which also lags a minute behind): sampled at most once a second
        return spare_cores() < cpu_count() - 0.5

    def _tau(self, q: np.ndarray, qq: float | None = None, terms: int | None = None) -> float:
        """Bound on |a_i - (e_i - ||q||^2)| for every row i (see the class docstring); ``qq``: ``q @ q``;
        ``terms``: the length of each float32 partial dot product (default: ``dim``, one sum). With partial
        sums over ``terms`` columns accumulated in float64, sum_b gamma_terms |q_b| . |d_b| <= gamma_terms
        ||q|| ||d|| (Cauchy-Schwarz); the float64 accumulation is covered by the float64 term below."""
        qn = math.sqrt(float(q @ q) if qq is None else qq)
        big = self._max_norm
        t = 2.0 * _gamma(self.dim if terms is None else terms, _U32) * qn * big  # float32 dots (times 2 in a)
        t += 4.0 * _U32 * qn * big  # float64 -> float32 conversion of query (and database, if not float32)
        t += 2.0 * _U32 * (big * big + qn * big)  # float32 norms and the in-place float32 combination
        t += 4.0 * _gamma(self.dim + 2, _U64) * (qn + big) ** 2  # float64 norms and exact distances
        return 2.0 * t + 1e-30  # factor 2: safety margin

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


def _torch_view(db: np.ndarray) -> Any:
    """A zero-copy torch tensor over the float32 database (read-only arrays too: the index never writes)."""
    import warnings

    try:
        import torch
    except ModuleNotFoundError as exc:
        raise MissingDependencyError("ExactIndex(scan='torch') needs torch: pip install 'placebench[torch]', "
                                     "or use scan='numpy'", name="torch") from exc
    with warnings.catch_warnings():  # torch warns that a read-only array stays read-only behind the tensor
        warnings.simplefilter("ignore", UserWarning)
        return torch.from_numpy(db)


def _torch_matvec(db: Any, q32: np.ndarray) -> np.ndarray:
    """``db @ q32`` (float32) with ``torch.mv`` on torch's intra-op pool; a float32 numpy array."""
    import torch

    query = q32 if q32.flags.writeable else q32.copy()
    return torch.mv(db, torch.from_numpy(query)).numpy()


def _partial_dots(rows: np.ndarray, q32: np.ndarray, *, one_thread: bool = False) -> np.ndarray:
    """``rows @ q32`` as float32 BLAS partial sums over :data:`_DOT_COLUMNS` columns each, accumulated in
    float64 (the error bound of one partial sum: gamma_2048); ``one_thread``: each partial product as
    single-threaded row blocks (:func:`_blocked_matvec`)."""
    dots = np.zeros(rows.shape[0], dtype=np.float64)
    for start in range(0, rows.shape[1], _DOT_COLUMNS):
        cols, qs = rows[:, start:start + _DOT_COLUMNS], q32[start:start + _DOT_COLUMNS]
        dots += _blocked_matvec(cols, qs) if one_thread else cols @ qs
    return dots


def _blocked_matvec(rows: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``rows @ q`` as single-threaded BLAS calls on row blocks (see ``_SINGLE_THREAD_ELEMENTS``)."""
    step = max(1, _SINGLE_THREAD_ELEMENTS // max(rows.shape[1], 1))
    if rows.shape[0] <= step:
        return rows @ q
    out = np.empty(rows.shape[0], dtype=np.result_type(rows, q))
    for start in range(0, rows.shape[0], step):
        out[start : start + step] = rows[start : start + step] @ q
    return out


def _exact_sq_of(db: np.ndarray, rows: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The reference squared distances ``((db[rows] - q) ** 2).sum(axis=1)`` in float64 (numpy's pairwise sum),
    bit for bit, a block of rows at a time in one float64 buffer of at most
    :data:`_RERANK_ELEMENTS`: the rows are gathered, converted, differenced, squared and summed while they stay
    in the core's cache, and no temporary grows with the number of candidates. Each row's sum is the same
    pairwise float64 sum of the same differences, so the result equals the reference exactly. Measured in an
    online step of ``unified`` (111 x 20,480 database, about 20 candidates, right after the network's forward
    has evicted the caches): 0.5 ms against 1.0 ms for gathering every candidate first; 440 against 550 us
    warm."""
    m, dim = len(rows), q.shape[0]
    step = max(1, _RERANK_ELEMENTS // max(dim, 1))
    out = np.empty(m, dtype=np.float64)
    buf = np.empty((min(step, m), dim), dtype=np.float64)
    if step == 1:  # wide rows: each row converted straight from the database, no gathered copy
        row = buf[0]
        for j, i in enumerate(rows.tolist()):
            row[...] = db[i]  # float32 -> float64 is exact; then same-dtype loops, faster than a mixed subtract
            row -= q
            np.square(row, out=row)
            out[j] = row.sum()
        return out
    for start in range(0, m, step):
        block = rows[start:start + step]
        diff = buf[: len(block)]
        diff[...] = db[block]
        diff -= q
        np.square(diff, out=diff)
        diff.sum(axis=1, out=out[start:start + len(block)])
    return out


# ---------------------------------------------------------------------- compressed first passes


def _training_sample(index: ExactIndex, size: int = 20_000) -> np.ndarray:
    n = index.n
    if n <= size:
        return np.asarray(index.descriptors, dtype=np.float32)
    rng = np.random.default_rng(index._seed)
    rows = np.sort(rng.choice(n, size=size, replace=False))
    return np.asarray(index.descriptors[rows], dtype=np.float32)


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
            sq.train(_training_sample(index))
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
        pq.train(_training_sample(index, 5_000))
        for _, _, rows in index._row_blocks():
            pq.add(rows)
    return _FaissPass(pq)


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


# ---------------------------------------------------------------------- approximate faiss indexes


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
        sample = _training_sample(self)  # type: ignore[arg-type]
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


# ---------------------------------------------------------------------- descriptor cache on disk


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
