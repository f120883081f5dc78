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
