"""SeqSLAM: the vectorised online implementation equals a loop-by-loop transcription of its equations."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from baselines.seqslam import (
    SeqSLAMLocalizer,
    enhance_contrast,
    patch_normalise,
    preprocess,
    sequence_scores,
    uniqueness,
)
from placebench.episode_data import EpisodeData
from placebench.errors import LocalizerError
from placebench.ground_truth import GroundTruth
from placebench.testing import check_localizer
from placebench.traverse import Traverse


# --- brute-force transcriptions of the module docstring's equations, one scalar at a time -------------
def bf_patch_normalise(img: np.ndarray, patch: int) -> np.ndarray:
    out = np.zeros_like(img, dtype=np.float64)
    for r in range(0, img.shape[0], patch):
        for c in range(0, img.shape[1], patch):
            tile = [float(img[y, x]) for y in range(r, r + patch) for x in range(c, c + patch)]
            mean = sum(tile) / len(tile)
            std = math.sqrt(sum((t - mean) ** 2 for t in tile) / len(tile))
            for y in range(r, r + patch):
                for x in range(c, c + patch):
                    out[y, x] = (img[y, x] - mean) / std if std > 1e-6 else 0.0
    return out


def bf_difference(db: list[np.ndarray], q: np.ndarray) -> list[float]:
    return [sum(abs(float(a) - float(b)) for a, b in zip(d.ravel(), q.ravel())) / q.size for d in db]


def bf_enhance(col: list[float], window: int) -> list[float]:
    n, half = len(col), window // 2
    out = []
    for j in range(n):
        seg = col[max(0, j - half):min(n - 1, j + half) + 1]
        mean = sum(seg) / len(seg)
        std = math.sqrt(sum((s - mean) ** 2 for s in seg) / len(seg))
        out.append((col[j] - mean) / max(std, 1e-12))
    return [o + math.sqrt(2 * half) for o in out]


def bf_sequence(columns: list[list[float]], i: int, length: int, velocities: tuple[float, ...]) -> list[float]:
    """S[j] for query i, given the enhanced columns of every query so far (columns[k][j])."""
    n = len(columns[0])
    scores = []
    for j in range(n):
        best = math.inf
        for v in velocities:
            terms = []
            for k in range(i - length + 1, i + 1):
                if k < 0:
                    continue
                x = j - math.floor(v * (i - k) + 0.5)
                if x >= 0:
                    terms.append(columns[k][x])
            best = min(best, sum(terms) / len(terms))
        scores.append(best)
    return scores


def bf_uniqueness(scores: list[float], window: int) -> tuple[int, float]:
    best = min(range(len(scores)), key=lambda j: (scores[j], j))
    rest = [s for j, s in enumerate(scores) if abs(j - best) > window // 2]
    if not rest:
        return best, 1.0
    s1, s2 = scores[best], min(rest)
    if s1 > 0:
        return best, s2 / s1
    return best, math.inf if s2 > 0 else 1.0


def _traverse(frames: np.ndarray, name: str) -> Traverse:
    return Traverse.from_function(len(frames), lambda i: frames[i], fingerprint_source=f"test-{name}",
                                  name=name)


# --- tests ------------------------------------------------------------------------------------------
def test_patch_normalise_matches_brute_force() -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, size=(8, 12)).astype(np.float32)
    img[:4, :4] = 7.0  # a flat tile becomes zeros
    np.testing.assert_allclose(patch_normalise(img, 4), bf_patch_normalise(img, 4), atol=1e-5)


@pytest.mark.parametrize("window", [1, 4, 5, 10])
def test_enhance_contrast_matches_brute_force(window: int) -> None:
    rng = np.random.default_rng(window)
    col = rng.random(17) * 100 + 1000  # a large offset: the cumulative-sum std must stay accurate
    np.testing.assert_allclose(enhance_contrast(col, window), bf_enhance(list(col), window), atol=1e-8)


@pytest.mark.parametrize(("length", "velocities"), [(4, (0.8, 1.0, 1.25)), (3, (0.5, 2.0)), (1, (1.0,))])
def test_localizer_equals_brute_force_transcription(length: int, velocities: tuple[float, ...]) -> None:
    rng = np.random.default_rng(length)
    db_frames = rng.integers(0, 256, size=(9, 16, 32, 3), dtype=np.uint8)
    q_frames = rng.integers(0, 256, size=(7, 16, 32, 3), dtype=np.uint8)
    loc = SeqSLAMLocalizer(width=16, height=8, patch=4, sequence_length=length, velocities=velocities,
                           contrast_window=4, uniqueness_window=2, num_candidates=9)
    loc.build(_traverse(db_frames, "db"))
    loc.reset()
    db = [preprocess(f, width=16, height=8, patch=4) for f in db_frames]
    columns: list[list[float]] = []
    for i, frame in enumerate(q_frames):
        columns.append(bf_enhance(bf_difference(db, preprocess(frame, width=16, height=8, patch=4)), 4))
        expected = bf_sequence(columns, i, length, velocities)
        best, conf = bf_uniqueness(expected, 2)
        ans = loc.localize({"image": frame})
        assert ans.match == best
        assert ans.confidence == pytest.approx(conf, rel=1e-5)  # float32 pixels vs float64 loops
        assert list(ans.ranking) == sorted(range(9), key=lambda j: (expected[j], j))


def test_sequence_scores_vectorised_equals_loops() -> None:
    rng = np.random.default_rng(3)
    hist = rng.random((12, 5))
    got = sequence_scores(hist, (0.8, 1.0, 1.2))
    cols = [list(hist[:, k]) for k in range(5)]
    np.testing.assert_allclose(got, bf_sequence(cols, 4, 5, (0.8, 1.0, 1.2)))


def test_uniqueness_edge_cases() -> None:
    assert uniqueness(np.array([0.0, 1.0, 2.0, 3.0]), 2) == (0, math.inf)
    assert uniqueness(np.array([0.0, 0.0, 0.0]), 2) == (0, 1.0)
    assert uniqueness(np.array([2.0, 1.0, 2.0]), 4) == (1, 1.0)  # the window covers everything
    assert uniqueness(np.array([4.0, 2.0, 9.0, 9.0, 5.0]), 2) == (1, 2.5)


def test_recovers_a_route_under_illumination_change() -> None:
    """Query = database brightened/contrast-changed with noise: SeqSLAM finds the aligned frame."""
    rng = np.random.default_rng(7)
    db_frames = rng.integers(0, 256, size=(40, 32, 64, 3), dtype=np.uint8)
    noisy = 0.5 * db_frames.astype(np.float64) + 60 + rng.normal(0, 40, db_frames.shape)
    q_frames = np.clip(noisy, 0, 255).astype(np.uint8)
    loc = SeqSLAMLocalizer()
    loc.build(_traverse(db_frames, "db"))
    loc.reset()
    matches = [loc.localize({"image": f}).match for f in q_frames[5:30]]
    assert matches == list(range(5, 30))
    assert loc.config()["online"] is True


def test_abstains_below_min_uniqueness_and_resets() -> None:
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, size=(12, 32, 64, 3), dtype=np.uint8)
    loc = SeqSLAMLocalizer(min_uniqueness=1e9)
    loc.build(_traverse(frames, "db"))
    ans = loc.localize({"image": frames[3]})
    assert ans.match is None and 1.0 <= ans.confidence < 1e9
    loc.reset()
    assert len(loc._history) == 0


def test_bad_input_is_rejected() -> None:
    with pytest.raises(ValueError, match="multiples of patch"):
        SeqSLAMLocalizer(width=30, patch=8)
    with pytest.raises(ValueError, match="velocities"):
        SeqSLAMLocalizer(velocities=())
    with pytest.raises(LocalizerError, match="before build"):
        SeqSLAMLocalizer().localize({"image": np.zeros((8, 8, 3), np.uint8)})
    loc = SeqSLAMLocalizer()
    loc.build(Traverse(pd.DataFrame({"path": [None]}), frame_function=lambda i: np.zeros((8, 8, 3), np.uint8)))
    with pytest.raises(ValueError, match="image"):
        loc.localize({"image": np.zeros((2, 2, 2, 2), np.uint8)})


def _route(n: int = 30, seed: int = 0) -> EpisodeData:
    """A sliding window over a random strip: database frame i and query frame i show the same place."""
    rng = np.random.default_rng(seed)
    strip = rng.integers(0, 256, size=(32, 48 + 4 * n, 3)).astype(np.float64)
    db = np.stack([strip[:, 4 * i:4 * i + 48] for i in range(n)]).astype(np.uint8)
    q = np.clip(0.7 * db + 40 + rng.normal(0, 20, db.shape), 0, 255).astype(np.uint8)
    return EpisodeData(query=Traverse.from_function(n, lambda i: q[i], fingerprint_source=f"q{seed}", name="q"),
                       database=Traverse.from_function(n, lambda i: db[i], fingerprint_source=f"d{seed}", name="d"),
                       ground_truth=GroundTruth.from_tolerance(n, n, 2), tolerance=2, name="strip")


def test_passes_check_localizer() -> None:
    facts = check_localizer(SeqSLAMLocalizer(width=16, height=8, patch=4), _route(), check_determinism=True)
    assert facts["precision"] > 0.9


def test_passes_check_localizer_on_the_synthetic_route() -> None:
    from placebench.datasets import synthetic

    route = synthetic(preset="hard", seed=0, num_frames=16, image_size=(32, 64))
    facts = check_localizer(SeqSLAMLocalizer(), route, episodes=1)
    assert facts["frames"] == len(route.query)


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"sequence_length": 2.5}, "seqslam: sequence_length must be an integer >= 1, got float 2.5"),
    ({"sequence_length": 2.0}, "seqslam: sequence_length must be an integer >= 1, got float 2.0"),
    ({"sequence_length": True}, "seqslam: sequence_length must be an integer >= 1, got bool True"),
    ({"sequence_length": "3"}, "seqslam: sequence_length must be an integer >= 1, got str '3'"),
    ({"sequence_length": 0}, "seqslam: sequence_length must be an integer >= 1, got int 0"),
    ({"width": 63.9}, "seqslam: width must be an integer >= 1, got float 63.9"),
    ({"patch": False}, "seqslam: patch must be an integer >= 1, got bool False"),
    ({"contrast_window": 9.5}, "seqslam: contrast_window must be an integer >= 1, got float 9.5"),
    ({"uniqueness_window": -1}, "seqslam: uniqueness_window must be an integer >= 0, got int -1"),
    ({"num_candidates": 19.99}, "seqslam: num_candidates must be an integer >= 1, got float 19.99"),
    ({"velocities": ()}, "seqslam: velocities must be a non-empty list of finite numbers > 0, got tuple ()"),
    ({"velocities": 1.0}, "seqslam: velocities must be a non-empty list of finite numbers > 0, got float 1.0"),
    ({"velocities": "1.0"}, "seqslam: velocities must be a non-empty list of finite numbers > 0, got str '1.0'"),
    ({"velocities": [1.0, 0.0]}, "seqslam: velocities[1] must be a finite number > 0, got float 0.0"),
    ({"velocities": [1.0, float("nan")]}, "seqslam: velocities[1] must be a finite number > 0, got float nan"),
    ({"velocities": [float("inf")]}, "seqslam: velocities[0] must be a finite number > 0, got float inf"),
    ({"velocities": [True]}, "seqslam: velocities[0] must be a finite number > 0, got bool True"),
    ({"min_uniqueness": "1.1"}, "seqslam: min_uniqueness must be a finite number >= 0, got str '1.1'"),
    ({"min_uniqueness": float("nan")}, "seqslam: min_uniqueness must be a finite number >= 0, got float nan"),
    ({"min_uniqueness": -0.5}, "seqslam: min_uniqueness must be a finite number >= 0, got float -0.5"),
    ({"width": 30, "patch": 8}, "seqslam: width=30 and height=32 must be multiples of patch=8"),
])
def test_arguments_are_refused_never_truncated(kwargs: dict, needle: str) -> None:
    from placebench.errors import LocalizerArgumentError

    with pytest.raises(LocalizerArgumentError) as err:
        SeqSLAMLocalizer(**kwargs)
    assert str(err.value) == needle


def test_numpy_integers_and_arrays_are_accepted() -> None:
    loc = SeqSLAMLocalizer(sequence_length=np.int64(4), velocities=np.array([0.9, 1.1]), min_uniqueness=1)
    assert loc.sequence_length == 4 and type(loc.sequence_length) is int
    assert loc.velocities == (0.9, 1.1) and loc.min_uniqueness == 1.0


def test_a_float_argument_on_the_command_line_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    from placebench.cli.main import main

    out = tmp_path / "run"
    rc = main(["run", "seqslam", "--env-arg", "num_frames=12", "--arg", "sequence_length=2.5", "--no-progress",
               "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == ["placebench run: error: seqslam: sequence_length must be an integer >= 1, got "
                               "float 2.5"]
    assert not out.exists()
