"""Small generated episodes for the environment, runner and contract-checker tests (no files, no network)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from placebench import EpisodeData, GroundTruth, Traverse

SCENE_CLASSES = ("corridor", "street", "park", "shop")


class PlaceFrames:
    """Deterministic frames: place ``j`` is a fixed random pattern; frame ``i`` shows place ``places[i]``
    plus independent noise. A top-level class, so traverses built on it pickle (async vector envs)."""

    def __init__(self, places: np.ndarray, size: tuple[int, int], seed: int, noise: int) -> None:
        self.places, self.size, self.seed, self.noise = np.asarray(places), tuple(size), int(seed), int(noise)

    def __call__(self, i: int) -> np.ndarray:
        h, w = self.size
        base = np.random.default_rng([self.seed, int(self.places[i])]).integers(0, 256, (h, w, 3))
        if self.noise:
            base = base + np.random.default_rng([self.seed, 10_000 + int(i)]).integers(-self.noise, self.noise + 1,
                                                                                        (h, w, 3))
        return np.clip(base, 0, 255).astype(np.uint8)


def make_episode(n_db: int = 30, n_q: int | None = None, *, size: tuple[int, int] = (12, 16), tolerance: int = 1,
                 seed: int = 0, noise: int = 20, aligned: bool = True, unmatched: int = 0,
                 scenes: bool = True, positions: bool = True) -> EpisodeData:
    """An episode whose query frame ``i`` shows database place ``i`` (``aligned``) or a shuffled place;
    the last ``unmatched`` queries show places that are not in the database (no positive)."""
    n_q = n_db if n_q is None else n_q
    rng = np.random.default_rng(seed)
    mapping = np.arange(n_q) % n_db if aligned else rng.integers(0, n_db, n_q)
    places = mapping.copy()
    if unmatched:
        mapping[-unmatched:] = -1
        places[-unmatched:] = n_db + np.arange(unmatched)  # unseen patterns
    db_cols, q_cols = {}, {}
    if scenes:
        db_lab = [frozenset({SCENE_CLASSES[j % len(SCENE_CLASSES)]}) for j in range(n_db)]
        db_cols["scenes"] = db_lab
        q_cols["scenes"] = [frozenset({SCENE_CLASSES[int(p) % len(SCENE_CLASSES)]}) for p in places]
    if positions:
        db_cols.update(east=np.arange(n_db) * 5.0, north=np.zeros(n_db))
        q_cols.update(east=places * 5.0 + 1.0, north=np.ones(n_q))
    fp = f"test-episode:{n_db}:{n_q}:{size}:{seed}:{noise}:{aligned}:{unmatched}"
    database = Traverse.from_function(n_db, PlaceFrames(np.arange(n_db), size, seed, 0), name="db",
                                      fingerprint_source=fp + ":db", **db_cols)
    query = Traverse.from_function(n_q, PlaceFrames(places, size, seed, noise), name="query",
                                   fingerprint_source=fp + ":q", **q_cols)
    gt = GroundTruth.from_tolerance(n_q, n_db, tolerance, mapping=mapping)
    return EpisodeData(query, database, gt, sequential=aligned, scene_classes=SCENE_CLASSES if scenes else (),
                       name="test-episode", frame_aligned=aligned and n_q == n_db and not unmatched,
                       tolerance=tolerance)


@pytest.fixture
def episode_factory() -> Callable[..., EpisodeData]:
    return make_episode


@pytest.fixture
def episode() -> EpisodeData:
    return make_episode()
