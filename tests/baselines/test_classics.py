"""``hog`` and ``cohog`` (baselines/classics): against OpenCV directly and a slow transcription of the reference."""

from __future__ import annotations

import math

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")
pytest.importorskip("skimage")

from baselines.classics.cohog import CoHOGLocalizer, cohog_regions, grey_512, region_goodness  # noqa: E402
from baselines.classics.hog import HOGLocalizer  # noqa: E402
from placebench.errors import LocalizerArgumentError, LocalizerInputError  # noqa: E402
from placebench.testing import check_localizer  # noqa: E402
from placebench.traverse import Traverse  # noqa: E402


def _frames(n: int = 4, seed: int = 0, size: tuple[int, int] = (96, 128)) -> np.ndarray:
    from placebench.datasets import synthetic

    route = synthetic(seed=seed, num_frames=n, image_size=size)
    return np.stack([route.database[i] for i in range(n)] + [route.query[i] for i in range(n)])


def _traverse(frames: np.ndarray, name: str) -> Traverse:
    return Traverse.from_function(len(frames), lambda i: frames[i], fingerprint_source=f"classics-{name}", name=name)


# --- hog ------------------------------------------------------------------------------------------------
def test_hog_scores_are_opencv_hog_cosines() -> None:
    frames = _frames(4)
    db, query = frames[:4], frames[5]
    hog = cv2.HOGDescriptor((512, 512), (16, 16), (8, 8), (16, 16), 9)
    direct = [hog.compute(cv2.resize(f, (512, 512))).astype(np.float64).ravel() for f in db]
    q = hog.compute(cv2.resize(query, (512, 512))).astype(np.float64).ravel()
    want = np.array([q @ d / (np.linalg.norm(q) * np.linalg.norm(d)) for d in direct])
    loc = HOGLocalizer(ranking_k=4)
    loc.build(_traverse(db, "hog-db"))
    answer = loc.localize({"image": query})
    got = loc.scores(loc._db, loc.describe_query(loc.preprocess(query)))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
    assert math.isclose(answer.confidence, want.max(), rel_tol=1e-5)
    gaps = np.diff(np.sort(want))
    if gaps.min() > 1e-4:  # a clear order: the ranking is the direct one
        assert list(answer.ranking) == list(np.argsort(-want))
    assert set(loc.last_timings()) == {"preprocess", "network", "search", "matching"}


def test_hog_cache_describes_nothing_the_second_time(tmp_path) -> None:
    frames = _frames(3)
    db = _traverse(frames[:3], "hog-cache")
    first = HOGLocalizer(cache=True, cache_dir=tmp_path)
    first.build(db)
    second = HOGLocalizer(cache=True, cache_dir=tmp_path)
    second.build(db)
    assert (first.extracted, second.extracted) == (3, 0)
    np.testing.assert_array_equal(first._db, second._db)


def test_hog_cache_is_the_checked_descriptor_store(tmp_path) -> None:
    """The classics keep their descriptors in the one store every descriptor localizer uses: an entry whose
    bytes were replaced by another entry's rows (same shape, another route) is not used, said once, and
    recomputed (it had its own unchecked .npy format before)."""
    from baselines.descriptor_store import StaleEntryWarning

    frames = _frames(6)
    first, other = _traverse(frames[:3], "hog-store-a"), _traverse(frames[3:], "hog-store-b")
    HOGLocalizer(cache=True, cache_dir=tmp_path).build(first)
    HOGLocalizer(cache=True, cache_dir=tmp_path).build(other)
    entries = sorted(tmp_path.glob("hog-*.npy"))
    assert len(entries) == 2 and all(e.with_suffix(".json").is_file() for e in entries)  # sidecars
    loc = HOGLocalizer(cache=True, cache_dir=tmp_path)
    mine = loc._entry(first).path
    mine.write_bytes(next(e for e in entries if e != mine).read_bytes())  # a copy over another entry
    with pytest.warns(StaleEntryWarning, match="checksum|sidecar"):
        loc.build(first)
    fresh = HOGLocalizer()
    fresh.build(first)
    assert loc.extracted == 3
    np.testing.assert_array_equal(loc._db, fresh._db)


# --- cohog: an independent slow transcription of the reference steps ------------------------------------
def _slow_regions(grey: np.ndarray) -> np.ndarray:
    """CoHOG_Python's hog.pyx, pixel by pixel: float32 locals for the votes, float64 cells, Python blocks."""
    img = np.sqrt(grey / float(np.max(grey))) * 255
    gx = cv2.Sobel(img, cv2.CV_64F, 1, 0, ksize=5)
    gy = cv2.Sobel(img, cv2.CV_64F, 0, 1, ksize=5)
    mag = abs(cv2.addWeighted(gx, 0.5, gy, 0.5, 0))
    ang = cv2.phase(gx, gy, angleInDegrees=True)
    f32 = np.float32
    unit = 45
    cells = np.zeros((32, 32, 8))
    mag32, ang32 = mag.astype(f32).tolist(), ang.astype(f32).tolist()
    for i in range(32):
        for j in range(32):
            hist = [0.0] * 8
            for y in range(i * 16, (i + 1) * 16):
                for x in range(j * 16, (j + 1) * 16):
                    strength, angle = f32(mag32[y][x]), f32(ang32[y][x])
                    idx = int(angle / f32(unit))
                    mod = f32(math.fmod(angle, unit))
                    lo, hi = (idx - 1, idx % 8) if idx == 8 else (idx, (idx + 1) % 8)
                    hist[lo] += float(strength * (f32(1) - mod / f32(unit)))
                    hist[hi] += float(strength * (mod / f32(unit)))
            cells[i, j] = hist
    out = []
    for i in range(31):
        for j in range(31):
            block = [*cells[i][j], *cells[i][j + 1], *cells[i + 1][j], *cells[i + 1][j + 1]]
            norm = math.sqrt(sum(v ** 2 for v in block))
            out.append([v / norm for v in block] if norm != 0 else block)
    return np.asarray(out, dtype=np.float32)


def _slow_goodness(grey: np.ndarray) -> np.ndarray:
    from skimage.filters.rank import entropy
    from skimage.morphology import disk
    from skimage.util import img_as_ubyte

    ent = cv2.resize(entropy(cv2.resize(img_as_ubyte(grey), (100, 100)), disk(5)), (512, 512))
    good = np.zeros((31, 31), dtype=np.float32)
    for a in range(31):
        for b in range(31):
            local = np.sum(ent[a * 16:a * 16 + 32, b * 16:b * 16 + 32]) / (8 * (16 * 4 * 16))
            good[a, b] = 1 if local >= 0.4 else 0
    return good.ravel()


def _slow_score(query_regions: np.ndarray, goodness: np.ndarray, db_regions: np.ndarray) -> float:
    dots = np.dot(query_regions.astype(np.float64), db_regions.T.astype(np.float64))
    return float(np.sum(np.max(dots, axis=1) * goodness) / np.sum(goodness))


def test_cohog_equals_a_slow_transcription_of_the_reference() -> None:
    frames = _frames(3, seed=1)
    db, query = frames[:3], frames[4]
    greys = [cv2.resize(cv2.cvtColor(f, cv2.COLOR_RGB2GRAY), (512, 512)) for f in (*db, query)]
    slow_db = [_slow_regions(g) for g in greys[:3]]
    slow_q, slow_good = _slow_regions(greys[3]), _slow_goodness(greys[3])
    assert 0 < slow_good.sum() < 961  # the goodness weighting matters on this frame

    for f, g, want in zip(db, greys, slow_db):
        assert np.array_equal(grey_512(f), g)
        np.testing.assert_allclose(cohog_regions(g), want, rtol=0, atol=2e-7)
    np.testing.assert_array_equal(region_goodness(greys[3]), slow_good.astype(bool))

    loc = CoHOGLocalizer(ranking_k=3)
    loc.build(_traverse(db, "cohog-db"))
    answer = loc.localize({"image": query})
    want = np.array([_slow_score(slow_q, slow_good, d) for d in slow_db])
    got = loc.scores(loc._db, loc.describe_query(loc.preprocess(query)))
    np.testing.assert_allclose(got, want, rtol=1e-5)
    assert math.isclose(answer.confidence, want.max(), rel_tol=1e-5)
    assert answer.match == int(np.argmax(want)) or np.sort(want)[-1] - np.sort(want)[-2] < 1e-5


def test_cohog_query_without_a_good_region_abstains() -> None:
    frames = _frames(2)
    loc = CoHOGLocalizer()
    loc.build(_traverse(frames[:2], "cohog-flat"))
    for flat in (np.full((64, 64, 3), 128, np.uint8), np.zeros((64, 64, 3), np.uint8)):
        answer = loc.localize({"image": flat})  # entropy 0 everywhere; black: the reference's 0/0
        assert answer.match is None and answer.confidence == 0.0 and len(answer.ranking) == 0
    assert not np.isnan(cohog_regions(np.zeros((512, 512), np.uint8))).any()


# --- both -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls, kwargs", [(HOGLocalizer, {}), (CoHOGLocalizer, {}),
                                         (HOGLocalizer, {"sequence": True}), (CoHOGLocalizer, {"sequence": True})])
def test_check_localizer_is_clean(cls, kwargs) -> None:
    facts = check_localizer(cls(**kwargs), "placebench/Synthetic-v0", num_frames=8, image_size=(48, 64))
    assert facts["frames"] > 0


@pytest.mark.parametrize("kwargs, needle", [({"sequence": "yes"}, "sequence"), ({"ranking_k": 0}, "ranking_k"),
                                            ({"v_min": 3, "v_max": 2}, "v_min"), ({"cache": 1}, "cache")])
def test_bad_arguments_are_refused(kwargs, needle) -> None:
    for cls in (HOGLocalizer, CoHOGLocalizer):
        with pytest.raises(LocalizerArgumentError, match=needle):
            cls(**kwargs)
    with pytest.raises(LocalizerArgumentError, match="entropy_threshold"):
        CoHOGLocalizer(entropy_threshold=1.5)


def test_bad_frames_are_refused_never_clipped() -> None:
    loc = HOGLocalizer()
    loc.build(_traverse(_frames(2)[:2], "hog-bad"))
    with pytest.raises(LocalizerInputError, match=r"0\.\.255"):
        loc.localize({"image": np.full((8, 8, 3), 300.0)})
    with pytest.raises(LocalizerInputError, match="shape"):
        loc.localize({"image": np.zeros((8, 8, 4), np.uint8)})


def test_built_localizers_deep_copy_for_vector_envs() -> None:
    import copy

    frames = _frames(2)
    for cls in (HOGLocalizer, CoHOGLocalizer):
        loc = cls()
        loc.build(_traverse(frames[:2], f"copy-{cls.name}"))
        twin = copy.deepcopy(loc)
        a, b = loc.localize({"image": frames[2]}), twin.localize({"image": frames[2]})
        assert (a.match, a.confidence) == (b.match, b.confidence)


def test_sequence_abstention_names_the_cones_best_as_candidate() -> None:
    frames = _frames(4)
    loc = HOGLocalizer(sequence=True, mu=1e9, window=0)  # every finite ratio is below mu: abstain
    loc.build(_traverse(frames[:4], "hog-seq"))
    loc.reset()
    answers = [loc.localize({"image": f}) for f in frames[4:]]
    abstained = [a for a in answers if a.match is None]
    assert abstained and all(a.candidate is not None and 0 <= a.candidate < 4 for a in abstained)


@pytest.mark.parametrize("cone_hits", [1, 2, None])
def test_sequence_answers_are_the_cone_over_the_best_scores(cone_hits) -> None:
    """With sequence matching each frame's ``top_k`` best scores, as similarities ``1 / sqrt(2 - 2 score)``,
    are one step of the shared cone matcher with the localizer's own ``cone_hits``; its best index and ratio
    are the answer, and the options are in config()."""
    from baselines.classics.base import top_scores
    from baselines.sequence import ConeMatcher

    frames = _frames(6)
    loc = HOGLocalizer(sequence=True, top_k=3, n_q=3, window=2, cone_hits=cone_hits)
    loc.build(_traverse(frames[:4], f"hog-cone-{cone_hits}"))
    loc.reset()
    assert loc.config()["cone_hits"] == cone_hits and loc.config()["top_k"] == 3
    cone = ConeMatcher(4, n_q=3, window=2, cone_hits=cone_hits)
    for frame in frames[4:]:
        answer = loc.localize({"image": frame})
        scores = loc.scores(loc._db, loc.describe_query(loc._prep(frame, "q")))
        hits = top_scores(scores, 3)
        want = cone.step(hits, 1.0 / np.maximum(np.sqrt(np.maximum(2.0 - 2.0 * scores[hits], 0.0)), 1e-12))
        assert (answer.match, answer.confidence) == (int(want.best), float(want.ratio))
        assert list(answer.ranking) == list(top_scores(scores, 20))
