"""Nearest-neighbour search over descriptor databases: exact, fast for single online queries, memory-bounded.

The localizers answer one frame at a time, so the path that matters is the latency of *one* query against
the whole database. :class:`ExactIndex` is that path.

Conventions (every search function in this package):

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
precomputed, selects the candidates within a proven rounding-error bound of the k-th, and re-ranks them
exactly: compiled (numba, :mod:`~baselines.index.pairwise_sums`), in numpy's own float64 summation order, so
the distances equal numpy's brute force bit for bit, and stopping as soon as the bound excludes the next row.
When other processes hold a core a threaded sgemv waits for a descheduled OpenBLAS worker, so the
single-query scan of a small (<= 32 MiB) database then runs single-threaded (``blas_threads="auto"``). See
docs/performance.md for the measurements.

The modules: :mod:`~baselines.index.exact` (:class:`ExactIndex`), :mod:`~baselines.index.first_passes` and
:mod:`~baselines.index.refined_pq` (its compressed first passes), :mod:`~baselines.index.faiss_index`
(:class:`ApproximateIndex` and faiss's threads), :mod:`~baselines.index.choice` (a localizer's ``index=``),
:mod:`~baselines.index.kernels`, :mod:`~baselines.index.pairwise_sums` (the compiled re-rank) and
:mod:`~baselines.index.checks` (the numerics and input checks).
"""

from __future__ import annotations

from baselines.index.choice import check_index_spec, make_index, top_k_agreement
from baselines.index.exact import STORAGES, ExactIndex
from baselines.index.faiss_index import ApproximateIndex, build_threads, faiss_threads

__all__ = ["STORAGES", "ApproximateIndex", "ExactIndex", "build_threads", "check_index_spec", "faiss_threads",
           "make_index", "top_k_agreement"]
