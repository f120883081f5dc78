"""Thread pools of the numeric libraries: what is loaded, how many threads each runs, how many cores are free.

A process running a localizer holds several independent thread pools: torch's OpenMP runtime (``libgomp``
shipped in torch's wheel), faiss's own OpenMP runtime (a second ``libgomp`` in ``faiss_cpu.libs``) and two
OpenBLAS builds (numpy's pthreads ``scipy_openblas``, faiss's OpenMP one). Each is sized to every core by
default and each busy-waits after a parallel call, so on a small machine they fight over the cores: measured
on the 2-core reference machine, ``unified-imagenet``'s step took 86-113 ms by default against 16-22 ms for
its network's forward alone (issue 15). :mod:`threadpoolctl` sees and sizes all of them;
this module wraps the little the benchmark needs, without importing torch:

* :func:`thread_info`: the loaded pools and their sizes (recorded in every report's ``metadata.threads``);
* :func:`blas_limit`: a cheap context manager (about 15 us) pinning the BLAS pools, e.g. to 1 thread
  around a single query;
* :func:`spare_cores`: how many cores the *other* processes leave free, measured from ``/proc/stat`` over
  the last second minus this process's own CPU time (the load average would count this process's own
  threads and lag a minute behind), so a localizer can size its pools to what is really available;
* :func:`configure_threads`: every pool of the process at ``n`` threads, for good (a Ray worker given
  ``num_cpus=n``: two cells on two cores must not each start a pool per core).

The torch side (``torch.set_num_threads``) lives in :mod:`baselines.threads`, which builds on this module.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

__all__ = ["THREAD_ENV", "THREAD_VARIABLES", "SpareCores", "blas_limit", "configure_threads", "cpu_count", "refresh",
           "spare_cores", "thread_info"]

#: environment variables that change how the OpenMP/BLAS runtimes size or park their threads
THREAD_ENV = ("OMP_NUM_THREADS", "OMP_WAIT_POLICY", "GOMP_SPINCOUNT", "KMP_BLOCKTIME", "MKL_NUM_THREADS",
              "OPENBLAS_NUM_THREADS", "OPENBLAS_THREAD_TIMEOUT")

#: environment variables read by OpenMP, MKL, OpenBLAS, Accelerate, numexpr and BLIS at start-up (sizes)
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                    "NUMEXPR_NUM_THREADS", "BLIS_NUM_THREADS")

_controller: Any = None
_controller_modules = 0
_controller_lock = threading.Lock()


def cpu_count() -> int:
    """Cores this process may run on (its CPU affinity where the platform has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _threadpool_controller() -> Any:
    """One :class:`threadpoolctl.ThreadpoolController` per process, rebuilt when modules were imported since
    (a new extension module may have loaded its own BLAS/OpenMP; building one scans the loaded libraries,
    about a millisecond, while this check costs nothing in a steady loop)."""
    global _controller, _controller_modules
    import threadpoolctl

    with _controller_lock:
        if _controller is None or _controller_modules != len(sys.modules):
            _controller_modules = len(sys.modules)
            _controller = threadpoolctl.ThreadpoolController()
        return _controller


def refresh() -> None:
    """Forget the cached controller (the next :func:`blas_limit` scans the loaded libraries again)."""
    global _controller
    with _controller_lock:
        _controller = None


def thread_info() -> dict[str, Any]:
    """The thread pools loaded in this process and the environment variables that configure them.

    ``{"cores": n, "pools": [{"api", "library", "file", "version", "threads"}, ...], "env": {...}}``: one entry
    per loaded BLAS/OpenMP library (:func:`threadpoolctl.threadpool_info`); ``file`` is the library's file
    name, which tells apart the two ``libgomp`` of torch and faiss.
    """
    import threadpoolctl

    pools = [{"api": d.get("internal_api"), "library": d.get("prefix"), "file": os.path.basename(d.get("filepath", "")),
              "package": _package_of(d.get("filepath", "")), "version": d.get("version"),
              "threads": d.get("num_threads")} for d in threadpoolctl.threadpool_info()]
    return {"cores": cpu_count(), "pools": pools, "env": {k: os.environ[k] for k in THREAD_ENV if k in os.environ}}


def _package_of(path: str) -> str | None:
    """The site-packages folder a shared library comes from (``torch``, ``faiss_cpu.libs``, ``numpy.libs``)."""
    parts = path.replace("\\", "/").split("/")
    if "site-packages" in parts:
        i = parts.index("site-packages")
        return parts[i + 1] if i + 1 < len(parts) - 1 else None
    return None


@contextlib.contextmanager
def blas_limit(n: int | None) -> Iterator[None]:
    """Pin every BLAS pool to ``n`` threads inside the block (``None``: leave them as they are)."""
    if n is None:
        yield
        return
    with _threadpool_controller().limit(limits=int(n), user_api="blas"):
        yield


class SpareCores:
    """Cores left free by *other* processes, measured over about the last ``interval`` seconds.

    ``value()`` reads ``/proc/stat`` (all CPU time spent by the machine) and ``/proc/self/stat`` (this
    process's own) at most once per ``interval``: ``spare = cores - (busy_all - busy_self) / elapsed``, in
    cores, clipped to ``[0, cores]``. Where ``/proc`` is missing (not Linux) it falls back to ``cores -
    load_average + 1`` (the load average counts this process). The first call has no interval yet and
    uses the load average too.
    """

    def __init__(self, interval: float = 1.0) -> None:
        self.interval = float(interval)
        self._last: tuple[float, float, float] | None = None  # (monotonic, machine busy s, own busy s)
        self._value: float | None = None
        self._checked = -math.inf  # monotonic time of the last sample
        self._lock = threading.Lock()

    @staticmethod
    def _sample() -> tuple[float, float, float] | None:
        try:
            with open("/proc/stat", "rb") as f:
                fields = f.readline().split()[1:]
            with open("/proc/self/stat", "rb") as f:
                own = f.read().rsplit(b")", 1)[1].split()
        except OSError:
            return None
        tick = os.sysconf("SC_CLK_TCK")
        values = [int(x) for x in fields]
        idle = values[3] + (values[4] if len(values) > 4 else 0)  # idle + iowait
        busy = (sum(values[:8]) - idle) / tick  # user nice system idle iowait irq softirq steal
        mine = (int(own[11]) + int(own[12])) / tick  # utime + stime of every thread of this process
        return time.monotonic(), busy, mine

    def _load_average_estimate(self) -> float:
        cores = cpu_count()
        try:
            load = os.getloadavg()[0]
        except OSError:
            return float(cores)
        return min(float(cores), max(0.0, cores - load + 1.0))

    def value(self) -> float:
        with self._lock:
            now = time.monotonic()
            if self._value is not None and now - self._checked < self.interval:
                return self._value
            self._checked = now
            sample = self._sample()
            if sample is None:
                self._value = self._load_average_estimate()
                return self._value
            if self._last is None or sample[0] <= self._last[0]:
                self._value = self._load_average_estimate()
            else:
                dt = sample[0] - self._last[0]
                others = max(0.0, (sample[1] - self._last[1]) - (sample[2] - self._last[2])) / dt
                self._value = min(float(cpu_count()), max(0.0, cpu_count() - others))
            self._last = sample
            return self._value


_spare = SpareCores()


def spare_cores() -> float:
    """:meth:`SpareCores.value` of a process-wide instance (sampled at most once a second)."""
    return _spare.value()


def configure_threads(n: int) -> dict[str, Any]:
    """Size every thread pool of this process to ``n`` threads, for good; returns :func:`thread_info` after.

    Sets the :data:`THREAD_VARIABLES` (for runtimes loaded later: torch reads ``OMP_NUM_THREADS`` when it is
    imported), limits every BLAS and OpenMP pool already loaded (threadpoolctl: numpy's OpenBLAS, faiss's
    OpenBLAS and OpenMP, torch's OpenMP), and calls ``torch.set_num_threads`` / ``faiss.omp_set_num_threads``
    when those modules are already imported (never importing them: the core does not import torch; a reused
    Ray worker may hold them from an earlier cell). For processes given a fixed share of the cores, such as
    a Ray task with ``num_cpus=n``; a localizer with ``threads="auto"`` then never runs its network on more
    than ``n`` threads either (:class:`baselines.threads.OnlineThreads` caps at torch's count).
    """
    from placebench.errors import PlacebenchError

    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise PlacebenchError(f"configure_threads: n must be a positive integer, got {n!r}")
    import threadpoolctl

    for name in THREAD_VARIABLES:
        os.environ[name] = str(n)
    threadpoolctl.threadpool_limits(limits=n)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(n)
    faiss = sys.modules.get("faiss")
    if faiss is not None and hasattr(faiss, "omp_set_num_threads"):
        faiss.omp_set_num_threads(n)
    return thread_info()
