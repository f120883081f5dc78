"""The CPU threads a sweep worker may use, set in one place (:func:`configure_threads`).

A Ray task that asks for ``num_cpus=n`` must not start a thread per core of the node: with two cells per
two-core machine, each with its own OpenMP/BLAS/torch pool of two threads, the cells would oversubscribe the
CPU. :func:`configure_threads` is called in the worker before the localizer is built; it is the single
function to swap for the project-wide thread helper (issue "latency").
"""

from __future__ import annotations

import os
import sys

__all__ = ["THREAD_VARIABLES", "configure_threads"]

#: environment variables read by OpenMP, MKL, OpenBLAS, Accelerate, numexpr and BLIS at start-up
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                    "NUMEXPR_NUM_THREADS", "BLIS_NUM_THREADS")


def configure_threads(n: int) -> dict[str, int]:
    """Limit this process to ``n`` compute threads; return what was set.

    Sets the :data:`THREAD_VARIABLES` (for libraries loaded later, torch included: it reads
    ``OMP_NUM_THREADS`` when imported), limits the BLAS/OpenMP pools already loaded with threadpoolctl, and
    calls ``torch.set_num_threads`` / ``faiss.omp_set_num_threads`` when those are already imported (a Ray
    worker process is reused across tasks, so an earlier cell may have imported them).
    """
    n = max(1, int(n))
    for name in THREAD_VARIABLES:
        os.environ[name] = str(n)
    applied = {"env": n}
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # threadpoolctl comes with the ray extra; without it only the variables are set
        pass
    else:
        threadpool_limits(limits=n)
        applied["threadpoolctl"] = n
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)
        applied["torch"] = n
    faiss = sys.modules.get("faiss")
    if faiss is not None and hasattr(faiss, "omp_set_num_threads"):
        faiss.omp_set_num_threads(n)
        applied["faiss"] = n
    return applied
