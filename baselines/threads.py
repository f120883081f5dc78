"""Thread sizing of the torch localizers: one online step part by part, and the process-wide setting.

Why (issue 15, measured on the 2-core reference machine): torch's OpenMP pool, numpy's OpenBLAS pool and
faiss's OpenMP pool are each sized to every core and each spin-waits after a parallel call, so a step that
runs them one after another makes each wait for cores the previous one's idle threads still occupy; under
load a 2-thread forward of one 224 x 224 frame took 104-190 ms against 15-20 ms single-threaded, because
every one of its parallel regions waits at a barrier for a thread that has no core. :class:`OnlineThreads`
therefore sizes each part of ``localize()`` on its own:

* ``preprocess``: torch at 1 thread (a 3 x 224 x 224 normalisation is too small to gain from a second one);
* ``network``: torch at ``threads`` (default ``"auto"``: torch's own thread count outside the step, which
  is every core unless the caller or :func:`configure_threads` lowered it, but never more than the cores
  the other processes leave free, at least 1: :func:`placebench.thread_pools.spare_cores`, sampled once a
  second; an integer fixes it);
* ``search``: torch at the network's count (the exact index scans with ``torch.mv`` on the pool the forward
  has just woken: :class:`baselines.retrieval.ExactIndex` ``scan="torch"``), every BLAS pool at 1 thread (a
  threaded OpenBLAS sgemv wakes a worker that then spins for about 0.1 s, on the core the next forward
  needs) unless the database is larger than :data:`THREADED_SCAN_BYTES` and two cores are free, and faiss's
  OpenMP at 1 thread (a single query);
* ``matching``: torch at 1 thread (numpy work on a few rows).

Constructing one also sets glibc's allocator for torch inference (:func:`baselines.allocator.tune_allocator`:
batched forwards otherwise map and fault in fresh memory for every large activation), once per process.

Between steps torch keeps the caller's thread count (restored at the end of every step). ``build()``'s
batched extraction runs at the network's count too (:meth:`OnlineThreads.batched`): every core on an idle
machine, fewer when other processes hold them. OpenMP's wait policy (``OMP_WAIT_POLICY``, ``GOMP_SPINCOUNT``) is read
once when the runtime loads and cannot be changed from Python; with the pools sized as above no pool
is left spinning on a core another part needs, so nothing here depends on it (``KMP_BLOCKTIME`` belongs to
Intel's OpenMP, which neither torch's nor faiss's wheel loads: :func:`placebench.thread_pools.thread_info`).

:func:`configure_threads` (:func:`placebench.thread_pools.configure_threads`, re-exported here) sets every pool
of the process at once (torch intra-op, every BLAS and OpenMP pool, faiss): for worker processes that are
given a fixed share of the cores (Ray workers).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import Counter
from collections.abc import Iterator, Mapping
from typing import Any

import torch

from baselines.allocator import allocator_state, tune_allocator
from placebench.errors import LocalizerError
from placebench.thread_pools import blas_limit, configure_threads, cpu_count, spare_cores

__all__ = ["PARTS", "THREADED_SCAN_BYTES", "OnlineThreads", "check_threads", "configure_threads"]

#: the parts of an online step, in order (the keys of ``last_timings()``)
PARTS: tuple[str, ...] = ("preprocess", "network", "search", "matching")
#: databases above this size are scanned with every BLAS thread when two cores are free (the scan then
#: dominates the step: 100,000 x 2560 float32 takes about 36 ms threaded against 60 ms on one thread)
THREADED_SCAN_BYTES = 256 << 20


def check_threads(threads: object, who: str) -> int | str:
    """``"auto"`` or a positive integer, else :class:`LocalizerError` naming ``who``."""
    if threads == "auto":
        return "auto"
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise LocalizerError(f"{who}: threads must be 'auto' or a positive integer, got {threads!r}")
    return int(threads)


class OnlineThreads:
    """Per-part thread sizes and wall times of one ``localize()`` step (module docstring).

    Use::

        with self._threads.step():
            with self._threads.part("preprocess"): ...
            with self._threads.part("network"): ...
            with self._threads.part("search", database_bytes=db.nbytes): ...
            with self._threads.part("matching"): ...
        self._threads.last_timings()    # {"preprocess": s, "network": s, "search": s, "matching": s}
    """

    def __init__(self, threads: int | str = "auto", who: str = "localizer") -> None:
        self.threads = check_threads(threads, who)
        tune_allocator()  # once per process: batched forwards reuse heap memory instead of faulting pages in
        self._timings: dict[str, float] = {}
        self._used: dict[str, Counter[int]] = {p: Counter() for p in (*PARTS, "build")}
        self._outside: int | None = None  # torch's thread count when the current step began

    def network_threads(self) -> int:
        """torch threads for the forward of one frame now (inside a step: capped by the count outside it)."""
        if self.threads != "auto":
            return int(self.threads)
        cap = self._outside if self._outside is not None else torch.get_num_threads()
        return max(1, min(cap, cpu_count(), math.floor(spare_cores() + 0.5)))

    @contextlib.contextmanager
    def step(self) -> Iterator[OnlineThreads]:
        """One ``localize()`` call: clears the timings, restores torch's thread count at the end."""
        self._timings = {}
        saved = self._outside = torch.get_num_threads()
        try:
            yield self
        finally:
            self._outside = None
            if torch.get_num_threads() != saved:
                torch.set_num_threads(saved)

    @contextlib.contextmanager
    def part(self, name: str, *, database_bytes: int = 0) -> Iterator[None]:
        """Run one part with its thread sizes; its wall time goes to :meth:`last_timings`."""
        blas: int | None = None
        n = self.network_threads() if name in ("network", "search") else 1
        if name == "search":
            threaded = database_bytes > THREADED_SCAN_BYTES and spare_cores() >= 1.5
            blas = None if threaded else 1
        if torch.get_num_threads() != n:
            torch.set_num_threads(n)
        self._used[name][n if name != "search" else (blas or 0)] += 1
        t0 = time.perf_counter()
        if name == "search":
            from baselines.retrieval import faiss_threads

            with faiss_threads(1), blas_limit(blas):  # faiss first: it loads its own OpenBLAS
                yield
        else:
            yield
        self._timings[name] = self._timings.get(name, 0.0) + time.perf_counter() - t0

    @contextlib.contextmanager
    def batched(self) -> Iterator[int]:
        """torch threads for batched work outside the online step (``build()``'s extraction): the network
        count now (every core the other processes leave free, capped by torch's own count), restored after.
        Measured at load 9-12 on 2 cores: batches of 16 at 224 took 72 ms an image on 1 thread and 122 ms on 2
        (each parallel region waits for the thread without a core)."""
        saved = self._outside = torch.get_num_threads()
        n = self.network_threads()
        self._outside = None
        if n != saved:
            torch.set_num_threads(n)
        self._used["build"][n] += 1
        try:
            yield n
        finally:
            if torch.get_num_threads() != saved:
                torch.set_num_threads(saved)

    def last_timings(self) -> Mapping[str, float]:
        """Seconds per part of the last step (only the parts it ran)."""
        return dict(self._timings)

    def settings(self) -> dict[str, Any]:
        """What the steps so far used: the policy, and per part how many steps ran at each thread count
        (``search``: the BLAS limit, 0 = the pools' own size)."""
        return {"policy": self.threads, "cores": cpu_count(), "torch_threads_outside_steps": torch.get_num_threads(),
                "steps_per_thread_count": {p: {str(k): v for k, v in sorted(c.items())}
                                           for p, c in self._used.items() if c},
                "faiss_threads_search": 1, "allocator": allocator_state()}
