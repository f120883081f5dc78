"""placebench.thread_pools: the loaded thread pools, BLAS pinning, and the spare-core estimate (no torch)."""

from __future__ import annotations

import numpy as np
import pytest
import threadpoolctl

from placebench import thread_pools as threads


def _blas_threads() -> list[int]:
    return [d["num_threads"] for d in threadpoolctl.threadpool_info() if d["user_api"] == "blas"]


def test_thread_info_lists_numpys_blas_pool_with_its_size() -> None:
    np.ones((4, 4)) @ np.ones(4)
    info = threads.thread_info()
    assert info["cores"] >= 1
    blas = [p for p in info["pools"] if p["api"] == "openblas" or (p["library"] and "blas" in p["library"])]
    assert blas and all(isinstance(p["threads"], int) and p["threads"] >= 1 for p in blas)
    assert any(p["package"] == "numpy.libs" for p in blas)  # which wheel a pool comes from
    assert set(info["env"]) <= set(threads.THREAD_ENV)


def test_blas_limit_pins_every_blas_pool_and_restores_it() -> None:
    before = _blas_threads()
    with threads.blas_limit(1):
        assert set(_blas_threads()) == {1}
    assert _blas_threads() == before
    with threads.blas_limit(None):  # None leaves the pools alone
        assert _blas_threads() == before


def test_spare_cores_counts_only_the_other_processes(monkeypatch: pytest.MonkeyPatch) -> None:
    """spare = cores - (machine busy - own busy) / elapsed, over the interval between two samples."""
    monkeypatch.setattr(threads, "cpu_count", lambda: 2)
    samples = iter([(100.0, 50.0, 10.0), (101.0, 51.6, 10.9), (102.0, 53.6, 12.0)])
    spare = threads.SpareCores(interval=0.0)
    monkeypatch.setattr(spare, "_sample", lambda: next(samples))
    monkeypatch.setattr(spare, "_load_average_estimate", lambda: -1.0)
    assert spare.value() == -1.0  # no interval yet: the load-average fallback
    assert spare.value() == pytest.approx(2 - (1.6 - 0.9))  # others used 0.7 of a core
    assert spare.value() == pytest.approx(2 - 0.9)  # others 2.0 - own 1.1 = 0.9 core


def test_spare_cores_is_sampled_at_most_once_per_interval(monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    spare = threads.SpareCores(interval=3600.0)
    monkeypatch.setattr(spare, "_sample", lambda: calls.append(1) or (float(len(calls)), 0.0, 0.0))
    first = spare.value()
    assert spare.value() == first and len(calls) == 1
    assert 0.0 <= threads.spare_cores() <= threads.cpu_count()
