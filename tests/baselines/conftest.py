"""Shared settings for the baselines' tests."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True, scope="module")
def _one_torch_thread():
    """Tiny CPU forwards run on one intra-op thread: under ``pytest -n 2`` on two cores torch's default threads
    per worker oversubscribe the CPU (measured on the loaded 2-core machine: a 32 px MobileNetV2 forward took
    755 ms of CPU with 2 threads, 10 ms with 1). ``tests/conftest.py`` sets the thread variables for xdist
    workers; this also covers runs without ``-n``."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def assert_same_ranking(got, want, score, *, atol: float = 1e-5) -> None:
    """``got`` ranks like ``want`` up to near-ties: at every position the two rows' reference scores
    (``score[row]``, e.g. cosine similarities or distances in float64) agree within ``atol``. Two search paths
    (a cosine scan, a faiss index, a re-ranked PQ pass) round differently, so rows whose scores differ by
    less than their rounding may swap, and which ones do depends on the CPU (issue 21, item 13): exact equality
    of the orders would test one machine's float rounding. A swap beyond ``atol`` still fails."""
    import numpy as np

    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape, (got, want)
    s = np.asarray(score, dtype=np.float64)
    gap = np.abs(s[got] - s[want])
    assert gap.max(initial=0.0) <= atol, f"rankings differ beyond near-ties: {got} vs {want} (score gaps {gap})"


@pytest.fixture
def same_ranking():
    """:func:`assert_same_ranking` (a fixture, so test modules need not import this conftest)."""
    return assert_same_ranking
