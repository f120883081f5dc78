"""Opt-in precision="bf16" of the torch localizers: fp32 stays the default and unchanged; bf16 descriptors
are close to fp32's and the configuration says which ran."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from baselines.alexnet import AlexNetLocalizer
from baselines.global_descriptor import to_network_input
from baselines.lite0 import Lite0GeMLocalizer
from baselines.unified import UnifiedLocalizer
from baselines.unified.localizer import preprocess
from placebench.errors import LocalizerError
from placebench.traverse import Traverse


def _frames(n: int = 6, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, 72, 96, 3), dtype=np.uint8)


def _cosine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))


@pytest.mark.parametrize("cls", [AlexNetLocalizer, Lite0GeMLocalizer])
def test_global_descriptor_bf16_is_close_and_fp32_unchanged(cls) -> None:
    frames = list(_frames())
    torch.manual_seed(0)
    fp32 = cls(random_init=True, resize=64, crop=64)
    bf16 = cls(random_init=True, resize=64, crop=64, precision="bf16")
    bf16.net.load_state_dict(fp32.net.state_dict())
    # fp32 (the default): exactly the network on the preprocessed batch, L2-normalised, as before the option
    with torch.inference_mode():
        x = to_network_input(frames, resize=64, crop=64, mean=fp32.mean, std=fp32.std)
        expected = torch.nn.functional.normalize(fp32.describe(x).float().flatten(1), dim=1).numpy()
    np.testing.assert_array_equal(fp32.descriptors(frames), expected)
    assert fp32.config()["precision"] == "fp32"
    got = bf16.descriptors(frames)
    assert got.dtype == np.float32 and _cosine(got, expected).min() > 0.99
    assert not np.array_equal(got, expected)  # it did run in bfloat16
    assert bf16.config() != fp32.config() and bf16.config()["precision"] == "bf16"


def test_unified_bf16_has_its_own_config_and_cache_entries(tmp_path) -> None:
    frames = _frames(12, seed=1)
    db = Traverse.from_function(12, lambda i: frames[i], fingerprint_source="precision-test", name="db")
    small = dict(weights="random", num_clusters=8, input_size=48, cluster_iterations=5, progress=False,
                 cache_dir=tmp_path)
    fp32 = UnifiedLocalizer(**small)
    fp32.build(db)
    # fp32 (the default) queries: the network itself on the preprocessed frame, as before the option
    with torch.inference_mode():
        q = fp32.net(preprocess(frames[3], 48)[None], scenes=False).descriptor[0].numpy()
    np.testing.assert_array_equal(fp32.localize({"image": frames[3]}).ranking, fp32._index.search(q, fp32.ranking_k)[0])
    bf16 = UnifiedLocalizer(precision="bf16", **small)
    bf16.build(db)
    assert not bf16.cache_hits  # bf16 never reuses fp32's cached fit or descriptors
    assert fp32.config()["precision"] == "fp32" and bf16.config()["precision"] == "bf16"
    again = UnifiedLocalizer(**small)
    again.build(db)
    assert {"descriptors", "clusters"} <= set(again.cache_hits)  # fp32's cache keys are unchanged


@pytest.mark.weights
def test_unified_imagenet_bf16_descriptors_are_close_to_fp32(tmp_path) -> None:
    """The same fitted ImageNet network in bf16 (stem, NetVLAD and PCA in fp32) and in fp32: cosine > 0.99.
    (A random MobileNetV2 with re-estimated BatchNorm statistics is too fragile for bfloat16: 0.92-0.94.)"""
    import copy

    import placebench.datasets as ds
    from baselines.unified_imagenet import imagenet_mobilenet_v2_path
    from placebench.errors import WeightsNotFoundError

    try:
        imagenet_mobilenet_v2_path()
    except WeightsNotFoundError as exc:
        pytest.skip(str(exc))
    from baselines.unified_imagenet import UnifiedImageNetLocalizer

    ep = ds.synthetic(num_frames=12, image_size=(160, 160))
    fp32 = UnifiedImageNetLocalizer(num_clusters=16, input_size=160, cluster_iterations=5, progress=False,
                                    cache=False)
    fp32.build(ep.database)
    net = copy.deepcopy(fp32.net)
    net.netvlad_trained = True  # keep fp32's database fit
    bf16 = UnifiedLocalizer(net=net, precision="bf16", input_size=160, progress=False, cache=False)
    bf16.build(ep.database)
    a, b = np.asarray(fp32._index.descriptors), np.asarray(bf16._index.descriptors)
    assert _cosine(a, b).min() > 0.99 and not np.array_equal(a, b)


def test_unknown_precision_is_refused() -> None:
    with pytest.raises(LocalizerError, match="precision must be one of 'fp32', 'bf16'"):
        AlexNetLocalizer(random_init=True, precision="fp16")
    with pytest.raises(LocalizerError, match="precision"):
        UnifiedLocalizer(weights="random", precision="half", progress=False)
