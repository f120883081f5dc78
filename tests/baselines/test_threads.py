"""baselines.threads: each part of an online step runs with its own thread sizes and is timed."""

from __future__ import annotations

import os

import pytest
import threadpoolctl
import torch

from baselines import threads as T
from baselines.threads import OnlineThreads, configure_threads
from placebench import evaluate, make_env
from placebench.errors import LocalizerError, PlacebenchError


def _blas() -> set[int]:
    return {d["num_threads"] for d in threadpoolctl.threadpool_info() if d["user_api"] == "blas"}


def test_parts_get_their_own_thread_sizes_and_the_step_restores_torchs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(T, "spare_cores", lambda: 2.0)
    monkeypatch.setattr(T, "cpu_count", lambda: 2)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        online = OnlineThreads("auto")
        seen = {}
        with online.step():
            for part in T.PARTS:
                with online.part(part, database_bytes=1000):
                    seen[part] = (torch.get_num_threads(), _blas())
        assert seen["network"][0] == 2  # two free cores: the forward uses both
        assert seen["preprocess"][0] == seen["matching"][0] == seen["search"][0] == 1
        assert seen["search"][1] == {1}  # a small database is scanned on one BLAS thread
        assert torch.get_num_threads() == 2
        assert set(online.last_timings()) == set(T.PARTS) and all(v >= 0 for v in online.last_timings().values())
        monkeypatch.setattr(T, "spare_cores", lambda: 1.1)  # another process holds a core
        with online.step(), online.part("network"):
            assert torch.get_num_threads() == 1
        torch.set_num_threads(1)  # the caller's count caps "auto"
        monkeypatch.setattr(T, "spare_cores", lambda: 2.0)
        with online.step(), online.part("network"):
            assert torch.get_num_threads() == 1
        with OnlineThreads(2).step() as fixed, fixed.part("network"):
            assert torch.get_num_threads() == 2
        assert online.settings()["steps_per_thread_count"]["network"] == {"1": 2, "2": 1}
    finally:
        torch.set_num_threads(before)


def test_large_databases_are_scanned_threaded_when_cores_are_free(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(T, "spare_cores", lambda: 2.0)
    online = OnlineThreads("auto")
    outside = _blas()
    with online.step(), online.part("search", database_bytes=T.THREADED_SCAN_BYTES + 1):
        assert _blas() == outside


def test_bad_thread_settings() -> None:
    with pytest.raises(LocalizerError, match="threads must be 'auto' or a positive integer"):
        OnlineThreads(0)
    with pytest.raises(LocalizerError, match="threads must be"):
        OnlineThreads("many")
    with pytest.raises(PlacebenchError, match="configure_threads: n must be a positive integer, got 0"):
        configure_threads(0)


def test_configure_threads_sizes_torch_blas_and_faiss(monkeypatch) -> None:
    import faiss

    from placebench.thread_pools import THREAD_VARIABLES

    for name in THREAD_VARIABLES:  # configure_threads sets them for runtimes loaded later: undone after
        monkeypatch.setenv(name, os.environ[name]) if name in os.environ else monkeypatch.delenv(name, raising=False)

    before = (torch.get_num_threads(), faiss.omp_get_max_threads(), threadpoolctl.threadpool_info())
    try:
        info = configure_threads(1)
        assert torch.get_num_threads() == 1 and faiss.omp_get_max_threads() == 1 and _blas() == {1}
        assert all(p["threads"] == 1 for p in info["pools"])
        assert all(os.environ[name] == "1" for name in THREAD_VARIABLES)
    finally:
        torch.set_num_threads(before[0])
        faiss.omp_set_num_threads(before[1])
        for d in before[2]:
            threadpoolctl.threadpool_limits(d["num_threads"], user_api=d["user_api"])


def test_localizers_report_their_parts_through_evaluate() -> None:
    import placebench.datasets as ds
    from baselines.alexnet import AlexNetLocalizer
    from baselines.unified import UnifiedLocalizer

    data = ds.synthetic(num_frames=12, image_size=(48, 64))
    for loc in (AlexNetLocalizer(random_init=True, resize=64, crop=64, sequence=True),
                UnifiedLocalizer(weights="random", num_clusters=8, input_size=32, cluster_iterations=5,
                                 progress=False, cache=False)):
        report = evaluate(loc, make_env(data), progress=False)
        steps = report.metadata["timings"]["steps_ms"]
        assert set(steps) == set(T.PARTS) and all(steps[p]["n"] == len(report) for p in T.PARTS)
        # the parts are inside the step: their sum never exceeds the step's own time
        parts = sum(steps[p]["mean"] for p in T.PARTS)
        assert parts <= report.metadata["timings"]["step_latency_ms"]["mean"] * 1.0001
        settings = report.metadata["threads"]["localizer"]
        assert settings["policy"] == "auto" and "network" in settings["steps_per_thread_count"]
