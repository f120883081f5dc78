"""Environment step overhead (issue 4's PlaceRecognitionEnv): with frames already in memory (a frame function
returning cached arrays) and with JPEG decoding from disk, for a trivial localizer's action, so the time is
the environment's own cost per frame (parse the action, score it, emit the next observation)."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

env_core = pytest.importorskip("placebench.env.core")

from placebench.episode_data import EpisodeData  # noqa: E402
from placebench.ground_truth import GroundTruth  # noqa: E402
from placebench.traverse import Traverse  # noqa: E402

N = 200
SIZE = (240, 320)


def _frames(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 256, size=(N, 30, 40, 3), dtype=np.uint8)
    return np.stack([np.asarray(Image.fromarray(f).resize(SIZE[::-1], Image.Resampling.BILINEAR)) for f in base])


def _cached_episode() -> EpisodeData:
    q, d = _frames(0), _frames(1)
    query = Traverse.from_function(N, lambda i: q[i], fingerprint_source="bench-q", name="q")
    database = Traverse.from_function(N, lambda i: d[i], fingerprint_source="bench-d", name="db")
    return EpisodeData(query, database, GroundTruth.from_tolerance(N, N, 2), name="bench-cached")


def _jpeg_episode(folder) -> EpisodeData:
    trav = {}
    for name, seed in (("q", 0), ("db", 1)):
        paths = []
        for i, frame in enumerate(_frames(seed)):
            p = folder / name / f"{i:05d}.jpg"
            p.parent.mkdir(parents=True, exist_ok=True)
            Image.fromarray(frame).save(p, quality=90)
            paths.append(p)
        trav[name] = Traverse.from_paths(paths, name=name)
    return EpisodeData(trav["q"], trav["db"], GroundTruth.from_tolerance(N, N, 2), name="bench-jpeg")


def _run_steps(benchmark, env) -> None:
    env.reset(seed=0)
    state = {"t": 0}
    action = {
        "match": 0,
        "confidence": 1.0,
        "ranking": np.zeros(env.ranking_k, np.int64),
        "scenes": np.full(5, -1, np.int64),
    }

    def step():
        action["match"] = state["t"] % env.n_db
        _, _, terminated, _, _ = env.step(action)
        state["t"] += 1
        if terminated:
            env.reset()
            state["t"] = 0

    benchmark.group = "env step (240x320 frames)"
    benchmark(step)


def test_env_step_cached_frames(benchmark) -> None:
    _run_steps(benchmark, env_core.make_env(_cached_episode()))


def test_env_step_jpeg_decoding(benchmark, tmp_path) -> None:
    _run_steps(benchmark, env_core.make_env(_jpeg_episode(tmp_path)))
