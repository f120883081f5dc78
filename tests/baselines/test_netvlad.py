"""NetVLAD against a direct numpy evaluation of docs/algorithms.md section 2, and its centroid initialisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from baselines.unified.netvlad import NetVLAD, kmeans_centroids, sample_local_features
from placebench.errors import CheckpointError, TrainingDataError


def numpy_netvlad(fmap: np.ndarray, w: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Section 2 step by step for one map ``[D, H, W]``, float64, explicit loops over clusters."""
    D = fmap.shape[0]
    f = fmap.reshape(D, -1).T.astype(np.float64)  # [N, D] columns f_i
    f = f / np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
    logits = f @ w.T + b  # [N, K]
    logits -= logits.max(axis=1, keepdims=True)
    a = np.exp(logits)
    a /= a.sum(axis=1, keepdims=True)
    K = c.shape[0]
    V = np.zeros((K, D))
    for k in range(K):
        V[k] = (a[:, k:k + 1] * (f - c[k])).sum(axis=0)
        V[k] /= max(np.linalg.norm(V[k]), 1e-12)
    v = V.reshape(-1)  # k-major
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("seed", range(3))
def test_forward_equals_numpy(seed: int) -> None:
    g = torch.Generator().manual_seed(seed)
    K, D = 5 + seed, 7 + 3 * seed
    layer = NetVLAD(K, D).double()
    with torch.no_grad():
        layer.conv.weight.copy_(torch.randn(K, D, 1, 1, generator=g, dtype=torch.float64))
        layer.conv.bias.copy_(torch.randn(K, generator=g, dtype=torch.float64))
        layer.centroids.copy_(torch.randn(K, D, generator=g, dtype=torch.float64))
    x = torch.randn(3, D, 4, 5, generator=g, dtype=torch.float64)
    out = layer(x).detach().numpy()
    assert out.shape == (3, K * D)
    w, b, c = (layer.conv.weight.detach().numpy()[:, :, 0, 0], layer.conv.bias.detach().numpy(),
               layer.centroids.detach().numpy())
    for i in range(3):
        np.testing.assert_allclose(out[i], numpy_netvlad(x[i].numpy(), w, b, c), atol=1e-5, rtol=0)


def test_forward_float32_within_1e5() -> None:
    g = torch.Generator().manual_seed(11)
    layer = NetVLAD(16, 32)
    with torch.no_grad():
        layer.conv.weight.normal_(generator=g)
        layer.centroids.normal_(generator=g)
    x = torch.randn(2, 32, 6, 6, generator=g)
    out = layer(x).detach().numpy()
    w, b, c = (layer.conv.weight.detach().double().numpy()[:, :, 0, 0], layer.conv.bias.detach().double().numpy(),
               layer.centroids.detach().double().numpy())
    for i in range(2):
        np.testing.assert_allclose(out[i], numpy_netvlad(x[i].double().numpy(), w, b, c), atol=1e-5, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-6)


def test_parameter_names_and_shapes() -> None:
    layer = NetVLAD(64, 320)
    assert layer.output_dim == 20480
    assert dict((k, tuple(v.shape)) for k, v in layer.state_dict().items()) == {
        "conv.weight": (64, 320, 1, 1), "conv.bias": (64,), "centroids": (64, 320)}
    with pytest.raises(ValueError, match=r"\[B, 320, H, W\]"):
        layer(torch.zeros(1, 3, 2, 2))


def test_eq3_init_is_the_distance_softmax() -> None:
    rng = np.random.default_rng(0)
    D, K = 6, 4
    desc = rng.normal(size=(200, D))
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    cent = rng.normal(size=(K, D)) * 0.5
    layer = NetVLAD(K, D).double()
    alpha = layer.init_from_clusters(cent, desc, variant="eq3")
    sq = ((desc[:, None, :] - cent[None]) ** 2).sum(-1)
    two = np.sort(sq, axis=1)[:, :2]
    assert alpha == pytest.approx(-math.log(0.01) / np.mean(two[:, 1] - two[:, 0]))
    # soft assignment = softmax_k(-alpha ||x - c_k||^2) (Eq. 3) for unit-norm x
    logits = (layer.conv(torch.as_tensor(desc).T.reshape(1, D, 200, 1))[0, :, :, 0].T).detach().numpy()
    ref = -alpha * sq
    a = np.exp(logits - logits.max(1, keepdims=True))
    a /= a.sum(1, keepdims=True)
    r = np.exp(ref - ref.max(1, keepdims=True))
    r /= r.sum(1, keepdims=True)
    np.testing.assert_allclose(a, r, atol=1e-10)
    np.testing.assert_allclose(layer.conv.bias.detach().numpy(), -alpha * (cent ** 2).sum(1))
    np.testing.assert_allclose(layer.centroids.detach().numpy(), cent)


def test_code_init_variant() -> None:
    rng = np.random.default_rng(1)
    desc, cent = rng.normal(size=(50, 3)), rng.normal(size=(5, 3))
    layer = NetVLAD(5, 3).double()
    alpha = layer.init_from_clusters(cent, desc, variant="code")
    sq = ((desc[:, None, :] - cent[None]) ** 2).sum(-1)  # [n, K] squared distances
    delta = np.sort(sq, axis=0)[:2] ** 2  # each centroid's two nearest descriptors, squared again
    assert alpha == pytest.approx(-math.log(0.01) / np.mean(delta[1] - delta[0]))
    np.testing.assert_allclose(layer.conv.bias.detach().numpy(), -alpha * np.linalg.norm(cent, axis=1))
    np.testing.assert_allclose(layer.conv.weight.detach().numpy()[:, :, 0, 0], 2 * alpha * cent)


def test_init_rejects_bad_input() -> None:
    layer = NetVLAD(4, 3)
    with pytest.raises(CheckpointError, match=r"\[4, 3\]"):
        layer.init_from_clusters(np.zeros((3, 3)), np.zeros((10, 3)))
    with pytest.raises(TrainingDataError, match="> 0"):
        layer.init_from_clusters(np.zeros((4, 3)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="variant"):
        layer.init_from_clusters(np.eye(4, 3), np.eye(3)[[0, 1, 2, 0]], variant="nope")  # type: ignore[arg-type]


def test_init_warns_when_the_features_are_degenerate() -> None:
    """Nearly identical local features (an untrained BaseNet) give a huge alpha: say so instead of training on it."""
    import warnings

    rng = np.random.default_rng(0)
    base = rng.standard_normal(3)
    base /= np.linalg.norm(base)
    feats = base + 1e-5 * rng.standard_normal((40, 3))
    cents = base + 1e-5 * rng.standard_normal((4, 3))
    with pytest.warns(RuntimeWarning, match="nearly identical"):
        NetVLAD(4, 3).init_from_clusters(cents, feats)
    spread = rng.standard_normal((40, 3))
    spread /= np.linalg.norm(spread, axis=1, keepdims=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        NetVLAD(4, 3).init_from_clusters(spread[:4], spread)  # ordinary features: no warning


def test_kmeans_and_local_feature_sampling() -> None:
    g = torch.Generator().manual_seed(0)
    maps = torch.randn(3, 8, 4, 4, generator=g)
    feats = sample_local_features(maps, per_image=5, generator=g)
    assert feats.shape == (15, 8)
    np.testing.assert_allclose(feats.norm(dim=1).numpy(), 1.0, atol=1e-6)
    # all positions when the map is smaller than per_image
    assert sample_local_features(maps, per_image=100).shape == (48, 8)
    rng = np.random.default_rng(0)
    pts = np.concatenate([rng.normal(size=(40, 2)) * 0.01 + m for m in ([0, 0], [5, 5], [-5, 5])])
    cent = kmeans_centroids(pts, 3, niter=20)
    assert cent.shape == (3, 2)
    # a k-means fixed point: every centroid is the mean of the points nearest to it
    owner = ((pts[:, None] - cent[None]) ** 2).sum(-1).argmin(1)
    for k in range(3):
        np.testing.assert_allclose(cent[k], pts[owner == k].mean(0), atol=1e-4)
    with pytest.raises(TrainingDataError, match="at least 64"):
        kmeans_centroids(pts[:10], 64)
