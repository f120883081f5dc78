"""UnifiedNet: the split of docs/algorithms.md sections 1.1/1.2, descriptor sizes, one BaseNet pass, PCA-whitening
(section 4)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchvision import models

from baselines.unified.net import BACKBONES, UnifiedConfig, UnifiedNet
from baselines.unified.pca import PCAWhitening, whitening_matrix
from placebench.errors import CheckpointError, ModelStateError, UnknownNameError

# docs/algorithms.md section 1.1 table (MobileNetV2) and 1.2 (ShuffleNetV2 keeps its max-pool: stage3 runs at /16)
BASE_SHAPES = {
    ("mobilenet_v2", 5): (96, 14, 14),
    ("mobilenet_v2", 7): (64, 14, 14),
    ("mobilenet_v2", 11): (32, 28, 28),
    ("mobilenet_v2", 14): (24, 56, 56),
    ("shufflenet_v2_x1_0", 5): (232, 14, 14),
    ("shufflenet_v2_x1_0", 7): (232, 14, 14),
    ("shufflenet_v2_x1_0", 11): (232, 14, 14),
}


@pytest.mark.parametrize("backbone", ["mobilenet_v2", "shufflenet_v2_x1_0"])
def test_base_output_shapes_per_volume_at_224(backbone: str) -> None:
    spec = BACKBONES[backbone]
    with torch.device("meta"):
        model = spec.builder(weights=None, num_classes=365)
        x = torch.empty(1, 3, 224, 224)
        for (bb, volume), shape in BASE_SHAPES.items():
            if bb != backbone:
                continue
            parts = spec.split(model, volume)
            assert len(parts.blocks) == volume
            out = torch.nn.Sequential(*parts.base)(x)
            assert tuple(out.shape[1:]) == shape, (backbone, volume)
            # Branch-2 ends at the backbone's last block: stride 32 (7x7) with the max-pool kept
            assert tuple(torch.nn.Sequential(*parts.blocks)(out).shape[1:]) == (spec.descriptor_channels, 7, 7)


def test_mobilenet_split_indices() -> None:
    model = models.mobilenet_v2(weights=None, num_classes=365)
    parts = BACKBONES["mobilenet_v2"].split(model, 11)
    feats = list(model.features)
    assert parts.base == feats[0:7]  # features[0 .. 17-n]
    assert parts.blocks == feats[7:18]  # features[18-n .. 17]
    assert parts.head_conv is feats[18]


def test_shufflenet_keeps_maxpool() -> None:
    net = UnifiedNet("shufflenet_v2_x1_0", volume=11, num_clusters=4, pca_dim=None)
    assert any(isinstance(m, torch.nn.MaxPool2d) for m in net.base)
    assert len(net.place_branch) == 11 and len(net.scene_branch) == 12  # + conv5


@pytest.mark.parametrize(("backbone", "size"), [("mobilenet_v2", 20480), ("shufflenet_v2_x1_0", 29696)])
def test_descriptor_sizes_before_pca(backbone: str, size: int) -> None:
    with torch.device("meta"):
        net = UnifiedNet(backbone, volume=11, num_clusters=64, pca_dim=None)
        out = net(torch.empty(1, 3, 224, 224))
    assert net.netvlad_dim == size == net.descriptor_dim
    assert tuple(out.descriptor.shape) == (1, size)
    assert tuple(out.logits.shape) == (1, 365)


def test_forward_runs_base_once_and_both_heads() -> None:
    torch.manual_seed(0)
    net = UnifiedNet(num_clusters=4, pca_dim=None, num_classes=7).eval()
    calls = []
    net.base.register_forward_hook(lambda *a: calls.append(1))
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        out = net(x)
        assert len(calls) == 1
        assert out.logits.shape == (2, 7) and out.descriptor.shape == (2, 4 * 320)
        np.testing.assert_allclose(out.descriptor.norm(dim=1).numpy(), 1.0, atol=1e-5)
        # the parts agree with the one-pass forward
        feats = net.base(x)
        torch.testing.assert_close(net.classify_features(feats), out.logits)
        torch.testing.assert_close(net.describe_features(feats), out.descriptor)
        assert net(x, scenes=False).logits is None


def test_pca_layer_both_variants_match_numpy() -> None:
    rng = np.random.default_rng(0)
    n, D, d = 40, 12, 5
    X = rng.normal(size=(n, D))
    mu = X.mean(0)
    _, s, vt = np.linalg.svd(X - mu, full_matrices=False)
    for variant, scale in [("code", 1 / np.sqrt(s[:d] + 1e-9)),
                           ("standard", 1 / np.sqrt(s[:d] ** 2 / (n - 1) + 1e-9))]:
        layer = PCAWhitening.from_fit(mu, vt[:d], s[:d], variant=variant, n_samples=n).double()
        x = rng.normal(size=(3, D))
        y = (x - mu) @ (vt[:d].T * scale)
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        np.testing.assert_allclose(layer(torch.as_tensor(x)).detach().numpy(), y, atol=1e-6)  # float32 weights
    # standard whitening of the fitting sample gives unit-variance components
    w, b = whitening_matrix(mu, vt[:d], s[:d], variant="standard", n_samples=n, eps=0.0)
    np.testing.assert_allclose(np.var(X @ w.T + b, axis=0, ddof=1), 1.0, rtol=1e-9)


def test_pca_from_a_fit_object_and_errors() -> None:
    class Fit:
        mean = np.zeros(4)
        components = np.eye(4)[:2]
        singular_values = np.array([2.0, 1.0])
        n_samples = 10

    layer = PCAWhitening.from_fit(Fit(), variant="standard")
    assert layer.is_fitted and layer.out_dim == 2
    with pytest.raises(CheckpointError, match="sample count"):
        PCAWhitening.from_fit(np.zeros(4), np.eye(4)[:2], np.ones(2), variant="standard")
    with pytest.raises(CheckpointError, match="disagree"):
        PCAWhitening.from_fit(np.zeros(3), np.eye(4)[:2], np.ones(2))
    with pytest.raises(ModelStateError, match="not fitted"):
        PCAWhitening(8, 2)(torch.zeros(1, 8))


def test_unfitted_pca_in_the_net_refuses_but_raw_descriptor_works() -> None:
    net = UnifiedNet(num_clusters=2, pca_dim=16).eval()
    x = torch.randn(1, 3, 32, 32)
    with torch.no_grad():
        with pytest.raises(ModelStateError):
            net(x)
        assert net(x, whiten=False).descriptor.shape == (1, 640)
        net.pca.set_projection(torch.randn(16, 640), torch.zeros(16))
        assert net(x).descriptor.shape == (1, 16)
    with pytest.raises(CheckpointError, match="no PCA"):
        UnifiedNet(num_clusters=2, pca_dim=None).eval()(x, whiten=True)


def test_freeze_base_keeps_eval_mode() -> None:
    net = UnifiedNet(num_clusters=2, pca_dim=None).freeze_base()
    net.train()
    assert not net.base.training and net.place_branch.training
    assert not any(p.requires_grad for p in net.base.parameters())


def test_config_validation() -> None:
    with pytest.raises(UnknownNameError, match="mobilenet_v2"):
        UnifiedConfig(backbone="resnet")
    with pytest.raises(ValueError, match="volume"):
        UnifiedConfig(volume=18)
    with pytest.raises(ValueError, match="class names"):
        UnifiedConfig(num_classes=3, class_names=("a", "b"))
    with pytest.raises(ValueError, match="pca_dim"):
        UnifiedConfig(num_clusters=1, pca_dim=321)
    cfg = UnifiedConfig(class_names=tuple(f"c{i}" for i in range(365)))
    assert UnifiedConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(CheckpointError, match="unknown"):
        UnifiedConfig.from_dict({"bogus": 1})
