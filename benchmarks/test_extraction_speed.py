"""Database extraction per backbone: ``localizer.build(database)`` on 64 generated frames (descriptor
extraction, plus the NetVLAD cluster fit for an untrained unified network), random-initialised networks at a
small input size (no weights are needed or downloaded). Reported per build; divide by 64 for per image
(smoke mode, ``--benchmark-disable``: 8 frames)."""

from __future__ import annotations

import numpy as np
import pytest

from placebench.errors import PlacebenchError
from placebench.traverse import Traverse

N_FRAMES = 64

#: name -> (entry-point name, constructor kwargs): data, not code paths.
BACKBONES: dict[str, tuple[str, dict]] = {
    "pixel-nn": ("pixel-nn", {}),
    "alexnet-fc6": ("alexnet-fc6", {"random_init": True, "resize": 128, "crop": 128}),
    "gem-lite0": ("gem-lite0", {"random_init": True, "resize": 128, "crop": 128}),
    "unified-mobilenet_v2": (
        "unified",
        {
            "weights": "random",
            "input_size": 128,
            "cache": False,
            "progress": False,
            "cluster_images": 64,
            "cluster_per_image": 20,
            "cluster_iterations": 10,
        },
    ),
    "unified-shufflenet_v2": (
        "unified",
        {
            "weights": "random",
            "backbone": "shufflenet_v2_x1_0",
            "input_size": 128,
            "cache": False,
            "progress": False,
            "cluster_images": 64,
            "cluster_per_image": 20,
            "cluster_iterations": 10,
        },
    ),
}


@pytest.fixture(scope="module")
def database(smoke: bool) -> Traverse:
    n = 8 if smoke else N_FRAMES
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(n, 96, 128, 3), dtype=np.uint8)
    return Traverse.from_function(n, lambda i: frames[i], fingerprint_source=f"bench-extraction-{n}", name="db")


@pytest.mark.parametrize("backbone", list(BACKBONES))
def test_database_extraction(benchmark, database: Traverse, smoke: bool, backbone: str) -> None:
    registry = pytest.importorskip("placebench.registry")
    name, kwargs = BACKBONES[backbone]
    if name not in registry.available_localizers():
        pytest.skip(f"localizer {name!r} is not registered")
    try:
        localizer = registry.create_localizer(name, **kwargs)
    except (ImportError, TypeError, ValueError, PlacebenchError) as exc:  # a backbone this install cannot build
        pytest.skip(f"{backbone}: {exc}")
    benchmark.group = f"database extraction, {N_FRAMES} frames"
    benchmark.pedantic(localizer.build, args=(database,), rounds=1 if smoke else 3, iterations=1)
