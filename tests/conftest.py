"""Suite-wide settings.

Under ``pytest -n N`` every worker would otherwise start as many BLAS/OpenMP/torch threads as there are
cores: on the 2-core CI machine two workers x two threads made small torch forwards about ten times slower
(oversubscription). Each worker therefore runs single-threaded, unless the caller set the variables.
"""

from __future__ import annotations

import os

_THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def pytest_configure(config) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER"):
        for name in _THREAD_VARIABLES:
            os.environ.setdefault(name, "1")
