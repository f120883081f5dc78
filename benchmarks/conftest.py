"""Shared fixtures of the benchmark suite (pytest-benchmark; not part of the default test run).

Run the measurements::

    python -m pytest benchmarks/ --benchmark-only -p no:cacheprovider            # sizes up to 10k x 2560
    python -m pytest benchmarks/ --benchmark-only --bench-large -p no:cacheprovider  # + 100k rows, 20480-d

Smoke test (CI): ``python -m pytest benchmarks/ --benchmark-disable -q`` runs every benchmark body once on
small inputs (sizes are capped at ``SMOKE_ROWS`` when benchmarking is disabled), in seconds.
"""

from __future__ import annotations

import numpy as np
import pytest

#: Database rows used for every size when benchmarks are disabled (smoke mode).
SMOKE_ROWS = 500


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("placebench benchmarks")
    group.addoption(
        "--bench-large",
        action="store_true",
        default=False,
        help="also run the large retrieval sizes (100k x 2560, 10k x 10240/20480; about 1 GB each)",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "large: benchmark on a large (about 1 GB) database; needs --bench-large")


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--bench-large"):
        return
    skip = pytest.mark.skip(reason="large benchmark: pass --bench-large")
    for item in items:
        if "large" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def smoke(request: pytest.FixtureRequest) -> bool:
    """True when pytest-benchmark is disabled (``--benchmark-disable``): use tiny inputs."""
    return bool(request.config.getoption("benchmark_disable", default=False))


@pytest.fixture(scope="session")
def rows(smoke: bool):
    """``rows(n)``: the database size to use for a nominal size n (capped in smoke mode)."""

    def _rows(n: int) -> int:
        return min(n, SMOKE_ROWS) if smoke else n

    return _rows


@pytest.fixture(scope="session")
def unit_vectors():
    """``unit_vectors(n, dim, seed)``: L2-normalised Gaussian float32 rows, cached per session."""
    cache: dict[tuple[int, int, int], np.ndarray] = {}

    def _make(n: int, dim: int, seed: int = 0) -> np.ndarray:
        key = (n, dim, seed)
        if key not in cache:
            rng = np.random.default_rng(seed)
            x = rng.standard_normal((n, dim), dtype=np.float32)
            x /= np.linalg.norm(x, axis=1, keepdims=True)
            cache[key] = x
        return cache[key]

    return _make


@pytest.fixture
def cycle():
    """``cycle(queries)``: a callable returning the next query each call (benchmarks see fresh queries)."""

    def _cycle(queries: np.ndarray):
        state = {"i": 0}

        def _next() -> np.ndarray:
            q = queries[state["i"] % len(queries)]
            state["i"] += 1
            return q

        return _next

    return _cycle
