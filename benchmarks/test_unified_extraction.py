"""Unified database extraction vs the bare backbone forward, same batch size and input size (issue 6).

Three measurements per batch of ``BATCH`` images at ``SIZE`` x ``SIZE`` (random-initialised networks; no weights
needed), all in ``torch.inference_mode`` on the CPU:

* ``backbone``: torchvision ``mobilenet_v2(num_classes=365)`` forward on a preprocessed batch (the bound);
* ``descriptor``: ``UnifiedNet(...)(x, scenes=False)``: BaseNet + Branch-2 + NetVLAD (K = 64) + PCA-whitening
  (20480 -> 2560) + L2 on the same batch (what database extraction runs per batch);
* ``build``: ``UnifiedLocalizer.build`` on ``BATCH`` frames with the cache off: preprocessing (PIL resize,
  crop, normalise) from uint8 frames + the descriptor forward + indexing, i.e. the whole extraction path;
* ``build_jpeg``: the same from ``BATCH`` 640x480 JPEG files on disk (Pittsburgh-sized; decoding included).
  Decoding and preprocessing of batch i+1 run in a background thread during the forward of batch i.

Goal (issue 6): extraction overhead at most 10% over the backbone forward. Compare the means of one group;
in smoke mode (``--benchmark-disable``) the sizes shrink to keep CI fast.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from placebench.traverse import Traverse

unified = pytest.importorskip("baselines.unified")

BATCH = 16
SIZE = 224


def _sizes(smoke: bool) -> tuple[int, int, int]:
    """(batch, input size, pca dim)."""
    return (2, 64, 64) if smoke else (BATCH, SIZE, 2560)


@pytest.fixture(scope="module")
def nets(request: pytest.FixtureRequest):
    smoke = bool(request.config.getoption("benchmark_disable", default=False))
    batch, size, pca_dim = _sizes(smoke)
    from torchvision import models

    torch.manual_seed(0)
    backbone = models.mobilenet_v2(weights=None, num_classes=365).eval()
    net = unified.UnifiedNet("mobilenet_v2", volume=11, num_clusters=64, pca_dim=pca_dim, input_size=size).eval()
    with torch.no_grad():
        w = torch.randn(pca_dim, net.netvlad_dim) / net.netvlad_dim ** 0.5
        net.pca.set_projection(w, torch.zeros(pca_dim))
    x = torch.randn(batch, 3, size, size)
    return backbone, net, x, batch, size


def test_backbone_forward(benchmark, nets) -> None:
    backbone, _, x, batch, size = nets
    benchmark.group = f"unified extraction, batch {batch}, {size}x{size}"
    benchmark.extra_info["images_per_call"] = batch
    with torch.inference_mode():
        backbone(x)  # warm-up
        benchmark.pedantic(backbone, args=(x,), rounds=5, iterations=1, warmup_rounds=0)


def test_descriptor_forward(benchmark, nets) -> None:
    _, net, x, batch, size = nets
    benchmark.group = f"unified extraction, batch {batch}, {size}x{size}"
    benchmark.extra_info["images_per_call"] = batch

    def run():
        return net(x, scenes=False).descriptor

    with torch.inference_mode():
        run()
        benchmark.pedantic(run, rounds=5, iterations=1, warmup_rounds=0)


def test_build_without_cache(benchmark, nets, tmp_path) -> None:
    _, net, _, batch, size = nets
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, size=(batch, size * 3 // 4 + 8, size + 16, 3), dtype=np.uint8)
    database = Traverse.from_function(batch, lambda i: frames[i], fingerprint_source="bench-unified", name="db")
    localizer = unified.UnifiedLocalizer(net=net, batch_size=batch, cache=False, progress=False)
    benchmark.group = f"unified extraction, batch {batch}, {size}x{size}"
    benchmark.extra_info["images_per_call"] = batch
    localizer.build(database)
    benchmark.pedantic(localizer.build, args=(database,), rounds=5, iterations=1, warmup_rounds=0)


def test_build_from_jpeg_files(benchmark, nets, tmp_path) -> None:
    from PIL import Image

    _, net, _, batch, size = nets
    rng = np.random.default_rng(1)
    h, w = (48, 64) if size < 224 else (480, 640)
    for i in range(batch):
        # smooth random content (JPEG-compressible like a photo), not white noise
        small = rng.integers(0, 256, size=(h // 8, w // 8, 3), dtype=np.uint8)
        Image.fromarray(small).resize((w, h), Image.Resampling.BICUBIC).save(tmp_path / f"{i:04d}.jpg", quality=90)
    database = Traverse.from_folder(tmp_path)
    localizer = unified.UnifiedLocalizer(net=net, batch_size=batch, cache=False, progress=False)
    benchmark.group = f"unified extraction, batch {batch}, {size}x{size}"
    benchmark.extra_info["images_per_call"] = batch
    localizer.build(database)
    benchmark.pedantic(localizer.build, args=(database,), rounds=5, iterations=1, warmup_rounds=0)
