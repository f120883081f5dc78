"""CoHOG's database scoring (issue 22): one float32 GEMM per block of database images against the reference's
float64 ``961 x 961`` product per image, on a 111-image database (CoHOG's paper setting), plus the query's
encoding (HOG regions and entropy goodness) and ``hog``'s. Compare the two scoring groups as a ratio; the
per-query figures of the whole localizer are ``python -m benchmarks.classics_timing``."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("skimage")

from baselines.classics.cohog import DEPTH, REGIONS, cohog_regions, cohog_scores, region_goodness
from baselines.classics.hog import hog_descriptor


def _regions(n: int, seed: int = 0) -> np.ndarray:
    """Unit, non-negative region descriptors like CoHOG's (``[n, 961 * 32]`` float32)."""
    x = np.random.default_rng(seed).random((n, REGIONS, DEPTH), dtype=np.float32)
    x /= np.linalg.norm(x, axis=2, keepdims=True)
    return x.reshape(n, REGIONS * DEPTH)


def _per_image(database: np.ndarray, query: np.ndarray) -> np.ndarray:
    """The reference's loop: a float64 product of the good query regions with each image's regions."""
    q = query.astype(np.float64)
    regions = database.reshape(len(database), REGIONS, DEPTH)
    return np.array([np.max(q @ regions[j].T.astype(np.float64), axis=1).mean() for j in range(len(database))])


@pytest.mark.parametrize("method", ["block-gemm", "per-image-float64"])
def test_cohog_scoring_111(benchmark, smoke, method: str) -> None:
    n = 8 if smoke else 111
    database, query = _regions(n), _regions(1, seed=1).reshape(REGIONS, DEPTH)[:800]
    fn = cohog_scores if method == "block-gemm" else _per_image
    benchmark.group = f"cohog scoring, {n} database images, 800 good query regions"
    scores = benchmark(fn, database, query)
    np.testing.assert_allclose(scores, _per_image(database, query), rtol=1e-5)


@pytest.mark.parametrize("part", ["cohog-regions", "cohog-goodness", "hog"])
def test_query_encoding(benchmark, part: str) -> None:
    rng = np.random.default_rng(0)
    grey = rng.integers(0, 256, (512, 512), dtype=np.uint8)
    rgb = rng.integers(0, 256, (512, 512, 3), dtype=np.uint8)
    fn = {"cohog-regions": lambda: cohog_regions(grey), "cohog-goodness": lambda: region_goodness(grey),
          "hog": lambda: hog_descriptor(rgb)}[part]
    benchmark.group = "query encoding, 512 x 512"
    benchmark(fn)
