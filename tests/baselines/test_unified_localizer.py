"""The ``unified`` localizer: preprocessing, cached extraction, retrieval + cone matching, end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines.retrieval import ExactIndex
from baselines.sequence import ConeMatcher, cone_match, decide
from baselines.unified.checkpoint import save_checkpoint
from baselines.unified.localizer import UnifiedLocalizer, preprocess
from baselines.unified.net import UnifiedNet
from placebench.errors import EnvStateError, LocalizerError
from placebench.registry import available_localizers, create_localizer
from placebench.traverse import Traverse

SMALL = dict(weights="random", num_clusters=8, input_size=32, cluster_iterations=10, progress=False)




def random_traverse(n: int, seed: int, source: str) -> tuple[Traverse, np.ndarray]:
    imgs = np.random.default_rng(seed).integers(0, 256, size=(n, 24, 40, 3), dtype=np.uint8)
    return Traverse.from_function(n, lambda i: imgs[i], fingerprint_source=source, name=source), imgs


def test_preprocess_resize_shorter_edge_then_centre_crop() -> None:
    img = np.zeros((40, 80, 3), dtype=np.uint8)
    img[:, 30:50] = 255  # a white band in the middle columns survives the centre crop
    x = preprocess(img, 20)  # resize to 20 x 40, crop the central 20 x 20 (columns 10..29)
    assert x.shape == (3, 20, 20)
    white = (1 - 0.485) / 0.229
    black = (0 - 0.485) / 0.229
    assert x[0, 10, 10].item() == pytest.approx(white, abs=1e-3)
    assert x[0, 10, 0].item() == pytest.approx(black, abs=1e-3)
    with pytest.raises(LocalizerError, match="uint8"):
        preprocess(np.zeros((4, 4, 3), dtype=np.float32))


def test_batched_preprocessing_gives_torchvisions_bits(monkeypatch: pytest.MonkeyPatch) -> None:
    """The batch path (crop as uint8, then one ToTensor + Normalize pass over the batch) must feed the network
    exactly what torchvision's per-frame to_tensor + normalize gave, or cached descriptors would change."""
    from PIL import Image
    from torchvision.transforms import InterpolationMode
    from torchvision.transforms import functional as TF

    from baselines.unified.localizer import IMAGENET_MEAN, IMAGENET_STD, preprocess_full

    imgs = np.random.default_rng(3).integers(0, 256, size=(5, 37, 61, 3), dtype=np.uint8)
    for img in imgs:
        pil = TF.center_crop(TF.resize(Image.fromarray(img), 32, interpolation=InterpolationMode.BILINEAR), [32, 32])
        reference = TF.normalize(TF.to_tensor(pil), IMAGENET_MEAN, IMAGENET_STD)
        assert torch.equal(preprocess(img, 32), reference)
        assert torch.equal(preprocess_full(img), TF.normalize(TF.to_tensor(Image.fromarray(img)), IMAGENET_MEAN,
                                                              IMAGENET_STD))
    loc = UnifiedLocalizer(weights="random", input_size=32, cache=False, progress=False)
    batch = loc.preprocess(list(imgs))
    assert batch.shape == (5, 3, 32, 32)
    assert all(torch.equal(batch[i], preprocess(imgs[i], 32)) for i in range(5))
    full = UnifiedLocalizer(weights="random", preprocess="full", cache=False, progress=False)
    with pytest.raises(LocalizerError, match="equally sized images"):
        full.preprocess([imgs[0], imgs[0][:20]])


def test_registered_as_unified() -> None:
    assert "unified" in available_localizers()
    loc = create_localizer("unified", **SMALL)
    assert isinstance(loc, UnifiedLocalizer) and loc.name == "unified"
    json.dumps(loc.config())


def test_build_caches_descriptors_and_clusters(tmp_path: Path) -> None:
    db, _ = random_traverse(12, 0, "db-a")
    first = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    first.build(db)
    # 12 images each for the BatchNorm statistics, the cluster fit and the descriptors
    assert first.extracted == 36 and first.cache_hits == []
    second = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    second.build(db)
    assert second.extracted == 0 and sorted(second.cache_hits) == ["clusters", "descriptors"]
    np.testing.assert_array_equal(np.asarray(first._index.descriptors), np.asarray(second._index.descriptors))
    assert first.config()["model_fingerprint"] == second.config()["model_fingerprint"]
    # another database (different fingerprint) is extracted afresh
    other, _ = random_traverse(12, 1, "db-b")
    second.build(other)
    assert second.extracted == 36
    second.build(db)  # back to the first database: its fit and descriptors come from the cache again
    assert second.extracted == 0 and sorted(second.cache_hits) == ["clusters", "descriptors"]
    # a damaged cache entry is recomputed, not trusted
    for f in tmp_path.glob("unified-*.npy"):
        f.write_bytes(b"garbage")
    third = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    third.build(db)
    assert third.cache_hits == ["clusters"] and third.extracted == 12
    nocache = UnifiedLocalizer(cache=False, cache_dir=tmp_path / "unused", **SMALL)
    nocache.build(db)
    assert nocache.extracted == 36 and not (tmp_path / "unused").exists()


def test_changed_frames_behind_an_unchanged_fingerprint_are_extracted_again(tmp_path: Path) -> None:
    db, _ = random_traverse(12, 7, "db-h")
    loc = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    loc.build(db)
    other, _ = random_traverse(12, 8, "db-h")  # other images, same fingerprint (a stale generator version)
    assert other.fingerprint() == db.fingerprint()
    loc.build(other)
    assert loc.extracted == 36 and loc.cache_hits == []
    loc.build(db)
    assert loc.extracted == 0 and sorted(loc.cache_hits) == ["clusters", "descriptors"]


@pytest.mark.parametrize("cone_hits", [1, 5])
def test_localize_is_retrieval_plus_cone_matching(tmp_path: Path, cone_hits: int) -> None:
    """The cone counts the top ``cone_hits`` of the 5 retrieved rows (default 1; 5 is the earlier rule)."""
    db, imgs = random_traverse(15, 2, "db-c")
    loc = UnifiedLocalizer(cache_dir=tmp_path, **SMALL) if cone_hits == 1 else UnifiedLocalizer(
        cache_dir=tmp_path, cone_hits=cone_hits, **SMALL)
    assert loc.config()["cone_hits"] == cone_hits and loc.config()["top_k"] == 5
    loc.build(db)
    loc.reset()
    index = ExactIndex(np.asarray(loc._index.descriptors))
    matcher = ConeMatcher(15, cone_hits=cone_hits)
    queries = [imgs[i] for i in (3, 4, 5, 6)]
    for img in queries:
        answer = loc.localize({"image": img})
        with torch.no_grad():
            d = loc.net(preprocess(img, 32)[None], scenes=False).descriptor[0].numpy()
        idx, dist = index.search(d, 20)  # the ranking: 20 rows (all 15 here); the cone: the top 5
        np.testing.assert_array_equal(answer.ranking, idx)
        assert len(answer.ranking) == 15
        best, ratio = matcher.step(idx[:5], 1.0 / np.maximum(dist[:5], 1e-12))
        assert answer.confidence == ratio
        assert answer.match == (best if ratio > 1.2 else None)
        assert answer.scenes is None  # an untrained scene head makes no scene guesses
    single = UnifiedLocalizer(cache_dir=tmp_path, sequence=False, **SMALL)
    single.build(db)
    a = single.localize({"image": imgs[7]})
    assert a.match == a.ranking[0] == 7  # a database image retrieves itself
    assert a.confidence > 1e3  # 1 / d with d ~ 0


def test_ranking_k_sets_the_ranking_depth_while_the_cone_keeps_the_top_5(tmp_path: Path) -> None:
    db, imgs = random_traverse(30, 12, "db-rk")
    deep = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    shallow = UnifiedLocalizer(cache_dir=tmp_path, ranking_k=5, **SMALL)
    assert deep.config()["ranking_k"] == 20 and deep.config()["top_k"] == 5 and shallow.config()["ranking_k"] == 5
    for loc in (deep, shallow):
        loc.build(db)
        loc.reset()
    for i in (3, 4, 5, 6, 7):
        a, b = deep.localize({"image": imgs[i]}), shallow.localize({"image": imgs[i]})
        assert len(a.ranking) == 20 and len(b.ranking) == 5
        np.testing.assert_array_equal(a.ranking[:5], b.ranking)
        assert (a.match, a.confidence) == (b.match, b.confidence)  # the cone saw the same 5 rows
    with pytest.raises(LocalizerError, match="ranking_k"):
        UnifiedLocalizer(ranking_k=0, **SMALL)


def test_mu_zero_answers_every_frame_and_thresholding_it_is_the_mu_run(tmp_path: Path) -> None:
    db, imgs = random_traverse(20, 13, "db-mu")
    rng = np.random.default_rng(0)
    frames = [np.clip(imgs[i].astype(int) + rng.integers(-40, 40, imgs[i].shape), 0, 255).astype(np.uint8)
              for i in range(20)]
    runs = {}
    for mu in (0.0, 1.2):
        loc = UnifiedLocalizer(cache_dir=tmp_path, mu=mu, **SMALL)
        loc.build(db)
        loc.reset()
        runs[mu] = [loc.localize({"image": f}) for f in frames]
    assert all(a.match is not None for a in runs[0.0] if a.confidence > 0)
    assert [a.confidence for a in runs[0.0]] == [a.confidence for a in runs[1.2]]
    assert [a.match if a.confidence > 1.2 else None for a in runs[0.0]] == [a.match for a in runs[1.2]]
    assert any(a.match is None for a in runs[1.2])  # the case that matters: mu = 1.2 abstained somewhere


def test_reset_forgets_the_sequence(tmp_path: Path) -> None:
    db, imgs = random_traverse(10, 3, "db-d")
    loc = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    loc.build(db)
    first = [loc.localize({"image": imgs[i]}) for i in range(4)]
    loc.reset()
    again = [loc.localize({"image": imgs[i]}) for i in range(4)]
    assert [(a.match, a.confidence) for a in first] == [(a.match, a.confidence) for a in again]


def test_scene_guesses_from_a_trained_checkpoint(tmp_path: Path) -> None:
    torch.manual_seed(0)
    names = ("street", "park", "plaza", "bridge", "alley", "lobby", "shop")
    net = UnifiedNet(num_clusters=4, pca_dim=None, num_classes=len(names), class_names=names, input_size=32)
    path = save_checkpoint(net, tmp_path / "net.pt")
    db, imgs = random_traverse(8, 4, "db-e")
    db.metadata["scenes"] = [frozenset({"street", "park"})] * 4 + [frozenset({"plaza"})] * 4
    loc = UnifiedLocalizer(path, cache_dir=tmp_path, progress=False, num_scenes=5)
    assert loc.report_scenes and loc.scene_classes == names
    loc.build(db)
    answer = loc.localize({"image": imgs[0]})
    assert sorted(answer.scenes) == ["park", "plaza", "street"]  # restricted to the database vocabulary
    full = UnifiedLocalizer(path, cache_dir=tmp_path, progress=False, scene_vocabulary="model")
    full.build(db)
    guesses = full.localize({"image": imgs[0]}).scenes
    with torch.no_grad():
        logits = net.eval()(preprocess(imgs[0], 32)[None]).logits[0]
    assert guesses == [names[i] for i in torch.topk(logits, 5).indices.tolist()]


def test_bad_use(tmp_path: Path) -> None:
    loc = UnifiedLocalizer(cache_dir=tmp_path, **SMALL)
    with pytest.raises(EnvStateError, match="build"):
        loc.localize({"image": np.zeros((8, 8, 3), np.uint8)})
    with pytest.raises(LocalizerError, match="top_k"):
        UnifiedLocalizer(top_k=0, **SMALL)
    with pytest.raises(LocalizerError, match="scene_vocabulary"):
        UnifiedLocalizer(scene_vocabulary="all", **SMALL)
    with pytest.raises(Exception, match="n_q"):
        UnifiedLocalizer(n_q=0, **SMALL)
    db, _ = random_traverse(3, 5, "db-f")
    with pytest.raises(Exception, match="local features"):
        UnifiedLocalizer(cache_dir=tmp_path, **{**SMALL, "num_clusters": 64}).build(db)


def test_check_localizer_on_the_synthetic_route(tmp_path: Path) -> None:
    testing = pytest.importorskip("placebench.testing")
    facts = testing.check_localizer(UnifiedLocalizer(cache_dir=tmp_path, **SMALL), episodes=2, max_frames=15)
    assert facts["frames"] > 0


@pytest.fixture(scope="module")
def hard_route():
    """The synthetic ``hard`` route, short and small (40 database frames at 48 x 64)."""
    route = pytest.importorskip("placebench.synthetic.route")
    return route.synthetic("hard", seed=0, num_frames=40, image_size=(48, 64))


def _offline_answers(loc: UnifiedLocalizer, episode, mu: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Retrieval + cone matching recomputed outside the localizer from its cached database descriptors:
    (sequence answers, their ratios, single-image top-1)."""
    index = ExactIndex(np.asarray(loc._index.descriptors))
    rows = []
    for i in range(len(episode.query)):
        with torch.inference_mode():
            d = loc.net(preprocess(episode.query[i], loc.input_size)[None], scenes=False).descriptor[0].numpy()
        rows.append(index.search(d, 5))
    dense = np.zeros((len(rows), len(episode.database)))
    for i, (idx, dist) in enumerate(rows):
        dense[i, idx] = 1.0 / np.maximum(dist, 1e-12)
    best, ratio = cone_match(dense)
    return decide(best, ratio, mu), ratio, np.array([idx[0] for idx, _ in rows])


def test_end_to_end_report_is_cone_matching_of_the_same_descriptors(tmp_path: Path, hard_route) -> None:
    """End to end on the hard route (random init, 64 px): a Report comes out for the sequence and the
    single-image form, from one extraction, and its answers are exactly retrieval + cone matching of those
    descriptors (a random network's descriptors are at chance level on this route, so its F1s are not
    compared here: see test_sequence_matching_on_hard_with_imagenet_features)."""
    evaluation = pytest.importorskip("placebench.evaluation")
    from placebench.env.core import PlaceRecognitionEnv

    params = {**SMALL, "num_clusters": 16, "input_size": 64}
    seq_loc = UnifiedLocalizer(cache_dir=tmp_path, **params)
    seq = evaluation.evaluate(seq_loc, PlaceRecognitionEnv(hard_route), progress=False)
    single_loc = UnifiedLocalizer(cache_dir=tmp_path, sequence=False, **params)
    single = evaluation.evaluate(single_loc, PlaceRecognitionEnv(hard_route), progress=False)
    assert single_loc.extracted == 0  # same descriptors, from the cache
    n = len(hard_route.query)
    for rep in (seq, single):
        assert rep.localizer == "unified" and len(rep) == n
        assert rep.queries["query"].tolist() == list(range(n))
        assert all(math.isfinite(rep.summary[k]) for k in ("f1", "max_f1", "precision", "recall"))
    answers, ratio, top1 = _offline_answers(seq_loc, hard_route, mu=1.2)
    np.testing.assert_array_equal(seq.queries["answer"].to_numpy(), answers)
    np.testing.assert_array_equal(seq.queries["confidence"].to_numpy(), ratio)
    np.testing.assert_array_equal(single.queries["answer"].to_numpy(), top1)
    assert (seq.queries["answer"] == -1).any() and (seq.queries["answer"] >= 0).any()  # mu = 1.2 decides


def test_changed_weights_invalidate_the_cache(tmp_path: Path) -> None:
    torch.manual_seed(0)
    net = UnifiedNet(num_clusters=4, pca_dim=None, input_size=32).eval()
    db, _ = random_traverse(6, 6, "db-g")
    loc = UnifiedLocalizer(net=net, cache_dir=tmp_path, progress=False)
    loc.build(db)
    assert loc.extracted == 6
    loc.build(db)
    assert loc.extracted == 0
    with torch.no_grad():
        net.netvlad.conv.bias[0] += 0.5  # an in-place update (as an optimizer step makes)
    loc.build(db)
    assert loc.extracted == 6


@pytest.mark.slow
@pytest.mark.weights
def test_sequence_matching_on_hard_with_imagenet_features(tmp_path: Path) -> None:
    """With informative descriptors (ImageNet MobileNetV2 + database k-means NetVLAD, 160 px), the default cone
    (one hit per frame) beats the same descriptors' single-image top-1 in max-F1 on the hard route, under its
    hard (3 m) and soft (6 m) ground truth, and in precision with every frame answered, averaged over three
    route seeds (about 45 s; `python -m benchmarks.sequence_study` prints the per-seed table of the note)."""
    study = pytest.importorskip("benchmarks.sequence_study")
    from baselines.unified_imagenet import imagenet_mobilenet_v2_path
    from placebench.errors import WeightsNotFoundError

    try:
        imagenet_mobilenet_v2_path()
    except WeightsNotFoundError as exc:
        pytest.skip(f"no ImageNet MobileNetV2 weights here: {exc}")
    rows = [study.study(preset="hard", seed=seed, num_frames=100, image_size=(120, 160), weights="imagenet",
                        input_size=160, clusters=32, hits=(1,), cache_dir=str(tmp_path)) for seed in (0, 1, 2)]
    mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0] if "F1" in k or "P all" in k}
    assert all(r["hard R@1"] > 2 * r["hard chance"] for r in rows)  # the descriptors carry signal
    # the default cone (one hit per frame) gains over single-image retrieval of the same descriptors
    for gt in ("hard", "soft"):
        assert mean[f"{gt} cone 1 max F1"] > mean[f"{gt} single max F1"], rows
    assert mean["hard cone 1 P all"] > mean["hard single P all"], rows


def test_index_choice(tmp_path: Path, same_ranking) -> None:
    """``index=`` picks the retrieval index: a compressed pass re-ranked over every row answers exactly as the
    default exact index, an approximate faiss index is used as given, and a bad choice fails at construction."""
    db, imgs = random_traverse(30, 6, "db-g")
    exact = UnifiedLocalizer(cache_dir=tmp_path, sequence=False, **SMALL)
    exact.build(db)
    assert isinstance(exact._index, ExactIndex) and exact._index.storage == "float32"
    pq = UnifiedLocalizer(cache_dir=tmp_path, sequence=False, index="pq", index_params={"candidates": 30},
                          **SMALL)
    hnsw = UnifiedLocalizer(cache_dir=tmp_path, sequence=False, index="HNSW8,Flat",
                            index_params={"ef_search": 64}, **SMALL)
    for loc in (pq, hnsw):
        loc.build(db)
    assert pq._index.storage == "pq" and type(hnsw._index).__name__ == "ApproximateIndex"
    assert hnsw._index.index.hnsw.efSearch == 64
    db_desc = np.asarray(exact._index.descriptors, dtype=np.float64)
    for i in (0, 11, 29):
        want = exact.localize({"image": imgs[i]})
        got = pq.localize({"image": imgs[i]})
        with torch.inference_mode():
            d = exact.net(preprocess(imgs[i], 32)[None], scenes=False).descriptor[0].numpy().astype(np.float64)
        dist = np.linalg.norm(db_desc - d, axis=1)  # the reference order; near-ties may swap between paths
        same_ranking(got.ranking, want.ranking, dist)
        assert got.match == want.match == i  # a database image retrieves itself: 1 / d with d ~ 0 in both
        assert min(got.confidence, want.confidence) > 1e3  # (d ~ 0 is all rounding: its inverse is not compared)
        assert hnsw.localize({"image": imgs[i]}).match == i  # a database image retrieves itself
    cfg = hnsw.config()
    assert (cfg["index"], cfg["index_params"]) == ("HNSW8,Flat", {"ef_search": 64})
    json.dumps(cfg)
    with pytest.raises(LocalizerError, match="nprobe"):
        UnifiedLocalizer(index="pq", index_params={"nprobe": 4}, **SMALL)
    with pytest.raises(LocalizerError, match="index must be"):
        UnifiedLocalizer(index="", **SMALL)
    bad = UnifiedLocalizer(cache_dir=tmp_path, index="NotAnIndex", **SMALL)
    with pytest.raises(Exception, match="NotAnIndex"):
        bad.build(db)


def test_tqdm_disable_silences_every_bar_of_the_build(capsys, monkeypatch) -> None:
    """Issue 21, item 12: ``TQDM_DISABLE=1`` silences the build's bars (batch-norm statistics, clusters,
    descriptors) even when the localizer was made with ``progress=True``."""
    db, _ = random_traverse(12, 3, "db-tqdm")
    params = {**SMALL, "progress": True}
    monkeypatch.setenv("TQDM_DISABLE", "1")
    UnifiedLocalizer(cache=False, **params).build(db)
    assert "unified" not in capsys.readouterr().err
    monkeypatch.setenv("TQDM_DISABLE", "")
    UnifiedLocalizer(cache=False, **params).build(db)
    assert "unified" in capsys.readouterr().err  # the bars the variable silenced
