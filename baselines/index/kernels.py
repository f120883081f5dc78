"""The numeric kernels of the exact search: rounding-error bounds, single-threaded and column-blocked mat-vecs,
torch's mat-vec, and the exact float64 re-rank, compiled (:mod:`baselines.index.pairwise_sums`) or with numpy
(the reasons and measurements are beside each constant)."""

from __future__ import annotations

import functools
from types import SimpleNamespace
from typing import Any

import numpy as np

from placebench.errors import MissingDependencyError

_U32 = float(np.finfo(np.float32).eps) / 2  # unit roundoff of float32
_U64 = float(np.finfo(np.float64).eps) / 2
#: Largest matrix (elements) of one single-threaded BLAS mat-vec for the *small* products of a single query
#: (first-pass prefix scan, candidate re-rank). OpenBLAS 0.3.31 runs an sgemv on one thread below about 400k
#: elements and threaded above; on a shared, oversubscribed machine a threaded sgemv waits for a descheduled
#: worker thread (measured: 30-45 ms instead of 0.05 ms for 200 x 2560 at load 17 on 2 cores), so these products
#: are split into row blocks below the threshold. The full-database exact pass stays one threaded sgemv: it is
#: memory-bandwidth bound and about 2x faster with both cores on an idle machine.
_SINGLE_THREAD_ELEMENTS = 1 << 18
#: Columns per float32 partial dot product of the single-query scan of a wide (d > this), small (at most
#: ``_ONE_THREAD_MAX_BYTES``) database: the
#: partial sums are accumulated in float64, so the rounding-error bound of the scan is gamma_2048, not
#: gamma_d (10x tighter at d = 20,480), and about 10x fewer rows fall within it and need the float64 re-rank
#: (measured: about half of a 100 x 20,480 database before, which cost 3x the mat-vec itself).
_DOT_COLUMNS = 2048
#: float64 elements of the exact re-rank's working buffer (256 KiB, well inside a core's L2 cache)
_RERANK_ELEMENTS = 1 << 15


#: Longest float64 dot product OpenBLAS runs on one thread (its ``ddot`` threads above 10,000 elements): a
#: query's squared norm is summed in pieces of this length, so it never wakes a BLAS worker thread (measured
#: at d = 20,480 on the shared 2-core machine: one threaded ``q @ q`` 6 us at best, 390 us median under load,
#: as it waits for the worker; in pieces 3 calls of about 1.5 us)
_NORM_PIECE = 8192


def _sq_norm(q: np.ndarray) -> float:
    """``q @ q`` of a 1-D float64 query, single-threaded (pieces of :data:`_NORM_PIECE`); it only sizes error
    bounds (which carry a factor 2 of margin), so the summation order does not matter."""
    if q.shape[0] <= _NORM_PIECE:
        return float(q @ q)
    return float(sum(float(q[s:s + _NORM_PIECE] @ q[s:s + _NORM_PIECE]) for s in range(0, q.shape[0], _NORM_PIECE)))


def _gamma(n: int, u: float) -> float:
    """Higham's gamma_n = n u / (1 - n u): bounds the rounding error of any n-term dot product ordering."""
    nu = n * u
    if nu >= 0.5:
        return float("inf")
    return nu / (1.0 - nu)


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


@functools.lru_cache(maxsize=1)
def compiled_sums() -> SimpleNamespace | None:
    """The compiled exact re-rank (:mod:`baselines.index.pairwise_sums`: ``exact_rows``, ``top_k``, with
    ``summation_plan`` and ``top_k_max``), loaded and checked once per process; None when numba is not
    installed, cannot cache its code or the check failed (then numpy sums)."""
    try:
        from baselines.index import pairwise_sums

        return pairwise_sums.checked()
    except ModuleNotFoundError:  # numba or llvmlite missing: numpy's sum, the same answers
        return None
    except (RuntimeError, OSError) as exc:  # e.g. numba finds no writable cache directory for its compiled code
        import warnings

        warnings.warn(f"the compiled exact re-rank could not be loaded ({type(exc).__name__}: {exc}); ExactIndex "
                      "uses numpy's sum instead (same answers, slower). numba caches its compiled code in "
                      "NUMBA_CACHE_DIR, if set, else beside baselines/index/pairwise_sums.py or in the user's "
                      "cache directory: make one of them writable", RuntimeWarning, stacklevel=2)
        return None


def _exact_sq_of(db: np.ndarray, rows: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The reference squared distances ``((db[rows] - q) ** 2).sum(axis=1)`` in float64, bit for bit: compiled
    (:mod:`baselines.index.pairwise_sums`) for an in-memory C-contiguous float32 ``db``, else
    :func:`_numpy_exact_sq_of`."""
    sums = compiled_sums()
    if sums is None or db.dtype != np.float32 or not db.flags.c_contiguous or db.ndim != 2:
        return _numpy_exact_sq_of(db, rows, q)
    return sums.exact_rows(np.asarray(db), np.ascontiguousarray(rows, dtype=np.int64),
                           np.ascontiguousarray(q, dtype=np.float64),
                           *sums.summation_plan(q.shape[0]))


def _numpy_exact_sq_of(db: np.ndarray, rows: np.ndarray, q: np.ndarray) -> np.ndarray:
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
