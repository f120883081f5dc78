"""alexnet-fc6: the descriptor is torchvision's fc6 after its ReLU; weights are never fetched."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn
from torchvision.models import alexnet

from baselines.alexnet import ALEXNET_WEIGHTS_FILE, AlexNetLocalizer, AlexNetTrunk
from placebench.episode_data import EpisodeData
from placebench.errors import CheckpointError, LocalizerArgumentError, LocalizerError, WeightsNotFoundError
from placebench.ground_truth import GroundTruth
from placebench.testing import check_localizer
from placebench.traverse import Traverse


def _frames(n: int, seed: int = 0, size: tuple[int, int] = (72, 96)) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, *size, 3), dtype=np.uint8)


def _traverse(frames: np.ndarray) -> Traverse:
    return Traverse.from_function(len(frames), lambda i: frames[i], fingerprint_source="alexnet-test")


def test_fc6_is_classifier_linear_1_after_relu_2() -> None:
    """Independently of the trunk: fc6 = ReLU(classifier[1](flatten(avgpool(features(x)))))."""
    torch.manual_seed(0)
    net = alexnet(weights=None).eval()
    classifier = list(net.classifier.children())
    assert isinstance(classifier[0], nn.Dropout)
    assert isinstance(classifier[1], nn.Linear) and classifier[1].out_features == 4096
    assert classifier[1].in_features == 256 * 6 * 6
    assert isinstance(classifier[2], nn.ReLU)
    trunk = AlexNetTrunk(net, "fc6").eval()
    x = torch.randn(2, 3, 96, 96)
    with torch.no_grad():
        pre = net.classifier[1](torch.flatten(net.avgpool(net.features(x)), 1))
        got = trunk(x)
    assert got.shape == (2, 4096)
    torch.testing.assert_close(got, torch.relu(pre))
    assert (got >= 0).all() and (pre < 0).any()  # rectified: the pre-activation does go negative


def test_conv3_is_features_6_after_relu_7_and_64896_d() -> None:
    torch.manual_seed(0)
    net = alexnet(weights=None).eval()
    feats = list(net.features.children())
    assert isinstance(feats[6], nn.Conv2d) and feats[6].out_channels == 384
    assert isinstance(feats[7], nn.ReLU)
    trunk = AlexNetTrunk(net, "conv3").eval()
    x = torch.randn(1, 3, 224, 224)
    with torch.no_grad():
        expected = torch.relu(net.features[:7](x)).flatten(1)
        got = trunk(x)
    assert got.shape == (1, 64896)
    torch.testing.assert_close(got, expected)


def test_localizer_descriptor_is_4096_unit_and_non_negative() -> None:
    loc = AlexNetLocalizer(random_init=True, resize=64, crop=64)
    d = loc.descriptors(list(_frames(3)))
    assert d.shape == (3, 4096) and d.dtype == np.float32
    assert (d >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, rtol=1e-5)


def test_nearest_neighbour_and_confidence_is_best_cosine() -> None:
    frames = _frames(6, seed=1)
    loc = AlexNetLocalizer(random_init=True, resize=64, crop=64, ranking_k=4)
    loc.build(_traverse(frames))
    loc.reset()
    db = loc.descriptors(list(frames))
    for i in (0, 3, 5):
        ans = loc.localize({"image": frames[i]})
        assert ans.match == i
        assert ans.confidence == pytest.approx(float(db[i] @ db[i]), abs=1e-5)
        assert ans.ranking[0] == i and len(ans.ranking) == 4
    cfg = loc.config()
    assert cfg["layer"] == "fc6" and cfg["weights"] == "random" and cfg["sequence"] is False


def test_sequence_matching_option_uses_the_cone_matcher() -> None:
    frames = _frames(30, seed=2)
    loc = AlexNetLocalizer(random_init=True, resize=64, crop=64, sequence=True, mu=1.0)
    loc.build(_traverse(frames))
    loc.reset()
    answers = [loc.localize({"image": frames[i]}) for i in range(12)]
    assert [a.match for a in answers[5:]] == list(range(5, 12))
    assert all(a.confidence >= 1.0 for a in answers)
    assert loc.config()["n_q"] == 10 and loc.config()["cone_hits"] == 1
    every_hit = AlexNetLocalizer(random_init=True, resize=64, crop=64, sequence=True, mu=1.0, cone_hits=None)
    assert every_hit.config()["cone_hits"] is None
    with pytest.raises(LocalizerArgumentError, match="cone_hits"):
        AlexNetLocalizer(random_init=True, sequence=True, cone_hits=0)


def test_missing_weights_say_how_to_get_them(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    with pytest.raises(WeightsNotFoundError, match=ALEXNET_WEIGHTS_FILE) as info:
        AlexNetLocalizer()
    assert "hub/checkpoints" in str(info.value) and "random_init=True" in str(info.value)
    with pytest.raises(WeightsNotFoundError, match="does not exist"):
        AlexNetLocalizer(weights=tmp_path / "nope.pth")


def test_a_foreign_checkpoint_is_rejected(tmp_path) -> None:
    bad = tmp_path / "bad.pth"
    torch.save({"features.0.weight": torch.zeros(1)}, bad)
    with pytest.raises(CheckpointError, match="not a torchvision AlexNet"):
        AlexNetLocalizer(weights=bad)


@pytest.mark.slow  # writes two 240 MB checkpoints
def test_weights_load_strictly_from_a_path_and_from_the_torch_cache(tmp_path, monkeypatch) -> None:
    net = alexnet(weights=None)
    good = tmp_path / "alexnet.pth"
    torch.save(net.state_dict(), good)
    loc = AlexNetLocalizer(weights=good, resize=64, crop=64)
    torch.testing.assert_close(loc.net.body[-2].weight, net.classifier[1].weight)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    (tmp_path / "hub" / "checkpoints").mkdir(parents=True)
    good.rename(tmp_path / "hub" / "checkpoints" / ALEXNET_WEIGHTS_FILE)
    cached = AlexNetLocalizer(resize=64, crop=64)
    torch.testing.assert_close(cached.net.body[0][0].weight, net.features[0].weight)
    assert cached.config()["weights"] == ALEXNET_WEIGHTS_FILE


def test_bad_arguments_and_order() -> None:
    with pytest.raises(ValueError, match="layer must be one of"):
        AlexNetLocalizer("fc7", random_init=True)
    from placebench.errors import LocalizerArgumentError

    with pytest.raises(LocalizerArgumentError, match="alexnet-fc6: layer must be one of 'conv3', 'fc6', got int 6"):
        AlexNetLocalizer(6, random_init=True)  # was str(6), refused only after the network was built
    loc = AlexNetLocalizer(random_init=True, resize=64, crop=64)
    with pytest.raises(LocalizerError, match="before build"):
        loc.localize({"image": _frames(1)[0]})


def _route(n: int = 24, seed: int = 0) -> EpisodeData:
    """A sliding window over a random strip: database frame i and query frame i show the same place."""
    rng = np.random.default_rng(seed)
    strip = rng.integers(0, 256, size=(64, 64 + 4 * n, 3)).astype(np.float64)
    db = np.stack([strip[:, 4 * i:4 * i + 64] for i in range(n)]).astype(np.uint8)
    q = np.clip(0.8 * db + 30 + rng.normal(0, 10, db.shape), 0, 255).astype(np.uint8)
    return EpisodeData(query=Traverse.from_function(n, lambda i: q[i], fingerprint_source=f"q{seed}", name="q"),
                       database=Traverse.from_function(n, lambda i: db[i], fingerprint_source=f"d{seed}", name="d"),
                       ground_truth=GroundTruth.from_tolerance(n, n, 2), tolerance=2, name="strip")


@pytest.mark.parametrize("sequence", [False, True])
def test_passes_check_localizer(sequence: bool) -> None:
    loc = AlexNetLocalizer(random_init=True, resize=64, crop=64, sequence=sequence)
    facts = check_localizer(loc, _route(), check_determinism=True)
    assert facts["frames"] == 2 * 24


def test_index_option_ranks_like_the_cosine_scan(same_ranking) -> None:
    """``index=`` (any GlobalDescriptorLocalizer): the L2 order of the unit descriptors is the cosine order, so
    an exact or fully re-ranked index answers as the default scan; bad choices fail at construction."""
    frames = _frames(24, seed=3)
    kw = dict(random_init=True, resize=64, crop=64, ranking_k=6)
    scan = AlexNetLocalizer(**kw)
    exact = AlexNetLocalizer(index="float32", **kw)
    pq = AlexNetLocalizer(index="pq", index_params={"candidates": 24}, **kw)
    seq = [AlexNetLocalizer(index=i, sequence=True, mu=1.0, **kw) for i in (None, "float32")]
    for loc in (scan, exact, pq, *seq):
        loc.build(_traverse(frames))
        loc.reset()
    queries = [frames[i] + np.uint8(3) for i in range(12)]  # near, not equal to, the database frames
    for q in queries:
        want = scan.localize({"image": q})
        cosine = scan._db.astype(np.float64) @ scan.descriptors([q])[0].astype(np.float64)  # the reference
        for loc in (exact, pq):
            got = loc.localize({"image": q})
            same_ranking(got.ranking, want.ranking, cosine)  # near-ties may swap: rounding differs by path
            same_ranking([got.match], [want.match], cosine)
            assert got.confidence == pytest.approx(want.confidence, abs=1e-5)
        a, b = (loc.localize({"image": q}) for loc in seq)
        assert a.match == b.match  # ratios differ in the 5th digit: sqrt(2 - 2 cos) loses digits to cancellation
        assert a.confidence == pytest.approx(b.confidence, rel=1e-4)
    assert exact.config()["index"] == "float32" and "index" not in scan.config()
    with pytest.raises(LocalizerError, match="without an index"):
        AlexNetLocalizer(index_params={"candidates": 5}, **kw)
    with pytest.raises(LocalizerError, match="takes no parameter"):
        AlexNetLocalizer(index="HNSW32,Flat", index_params={"candidates": 5}, **kw)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"n_q": 2.5}, "n_q must be an integer >= 1, got float 2.5"),
    ({"top_k": True}, "top_k must be an integer >= 1, got bool True"),
    ({"window": "3"}, "window must be an integer >= 0, got str '3'"),
    ({"batch_size": 0}, "batch_size must be an integer >= 1, got int 0"),
    ({"v_min": float("nan")}, "v_min must be"),
    ({"v_min": 3.0, "v_max": 2.0}, "v_min <= v_max"),
    ({"sequence": "yes"}, "sequence must be true or false"),
    ({"mu": "1.2"}, "mu must be"),
])
def test_global_descriptor_arguments_are_refused_never_truncated(kwargs: dict, match: str) -> None:
    """The shared GlobalDescriptorLocalizer options (alexnet-fc6, gem-lite0): n_q=2.5 used to become 2."""
    from placebench.errors import LocalizerArgumentError

    with pytest.raises(LocalizerArgumentError, match=match):
        AlexNetLocalizer(random_init=True, **kwargs)
