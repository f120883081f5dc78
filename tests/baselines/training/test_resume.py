"""Resumed training ends in exactly the state of an uninterrupted run (CPU, same seed)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from baselines.training.data import SceneData, TripletData
from baselines.training.description_branch import NetVLADConfig, RetrievalData, train_netvlad
from baselines.training.scene import SceneConfig, train_scene
from baselines.training.state import load_state
from placebench import Traverse
from placebench.errors import CheckpointError

pytest.importorskip("baselines.unified.netvlad")
from baselines.unified.netvlad import NetVLAD


def _route(n, seed, name, offset=0.0):
    base = np.random.default_rng(seed).integers(0, 255, size=(n // 3 + 2, 16, 16, 3))

    def frame(i):
        noise = np.random.default_rng(1000 * seed + i).integers(-20, 20, size=(16, 16, 3))
        return np.clip(base[i // 3] + noise, 0, 255).astype(np.uint8)

    return Traverse.from_function(n, frame, fingerprint_source=f"{name}{seed}", name=name,
                                  east=np.arange(n) * 4.0 + offset, north=np.zeros(n))


def _nets(seed=0):
    torch.manual_seed(seed)
    frozen = nn.Sequential(nn.Conv2d(3, 6, 3, stride=2, padding=1), nn.BatchNorm2d(6), nn.ReLU())
    trained = nn.Sequential(nn.Conv2d(6, 8, 3, padding=1), nn.BatchNorm2d(8), nn.ReLU(), NetVLAD(4, 8))
    return frozen, trained


def _netvlad_run(tmp, stop_after=None):
    frozen, trained = _nets()
    train = TripletData.from_positions(_route(12, 1, "q", 1.0), _route(12, 1, "db"), positive_radius=5,
                                       negative_radius=10)
    val = RetrievalData.from_positions(_route(9, 2, "vq", 1.0), _route(9, 2, "vdb"), radius=10)
    cfg = NetVLADConfig(epochs=3, refresh_every=5, n_sample=20, n_candidates=10, n_neg=2, cache_batch=8,
                        lr=0.05, seed=7, device="cpu", progress=False, patience=10, plot=False)
    res = train_netvlad(frozen, trained, train, val, tmp, cfg, stop_after=stop_after)
    return trained, res


def test_netvlad_resume_equals_uninterrupted(tmp_path):
    full, res_full = _netvlad_run(tmp_path / "a")
    _netvlad_run(tmp_path / "b", stop_after=1)
    assert load_state(tmp_path / "b" / "netvlad_state.pt", recipe="netvlad")["epoch"] == 1
    resumed, res = _netvlad_run(tmp_path / "b")
    assert [r["epoch"] for r in res.history] == [0, 1, 2, 3]
    assert sum(r["tuples"] for r in res.history) > 0
    for (k, a), b in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    assert [r["train_loss"] for r in res.history[1:]] == [r["train_loss"] for r in res_full.history[1:]]
    assert (tmp_path / "b" / "netvlad_metrics.csv").read_text().count("\n") == 5


def test_metrics_csv_and_curve(tmp_path):
    import pandas as pd

    from baselines.training.metrics_log import plot_curves, write_csv

    hist = [{"epoch": 0, "train_loss": float("nan"), "recall_at_1": 0.2},
            {"epoch": 1, "train_loss": 0.3, "recall_at_1": 0.4}]
    frame = pd.read_csv(write_csv(hist, tmp_path / "m.csv"))
    assert frame["recall_at_1"].tolist() == [0.2, 0.4] and frame["train_loss"].isna().tolist() == [True, False]
    png = plot_curves(hist, tmp_path / "c.png", title="t", left=["train_loss"], right=["recall_at_1"])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_stage_panels_side_by_side(tmp_path):
    """The demo's figure: one panel per stage, one image twice as wide as a single curve."""
    from PIL import Image

    from baselines.training.metrics_log import plot_curves, plot_panels

    hist = [{"epoch": 1, "train_loss": 0.5, "val_top1": 0.3}, {"epoch": 2, "train_loss": 0.4, "val_top1": 0.5}]
    one = plot_curves(hist, tmp_path / "one.png", title="a", left=["train_loss"], right=["val_top1"])
    two = plot_panels([{"history": hist, "title": "a", "left": ["train_loss"], "right": ["val_top1"]},
                       {"history": hist, "title": "b", "left": ["train_loss"]}], tmp_path / "two.png")
    w1, h1 = Image.open(one).size
    w2, h2 = Image.open(two).size
    assert (w2, h2) == (2 * w1, h1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.png", "two.png"]  # no temp file left


def _scene_data(seed, n=24):
    rng = np.random.default_rng(seed)
    labels = np.arange(n) % 3
    colours = np.array([[200, 30, 30], [30, 200, 30], [30, 30, 200]])

    def frame(i):
        return np.clip(colours[labels[i]] + rng.integers(-30, 30, size=(20, 20, 3)), 0, 255).astype(np.uint8)

    frames = [frame(i) for i in range(n)]
    trav = Traverse.from_function(n, lambda i: frames[i], fingerprint_source=f"scenes{seed}")
    return SceneData(trav, labels, ("a", "b", "c"))


def _scene_run(tmp, stop_after=None, lr=0.05):
    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(3, 4, 3, stride=2), nn.BatchNorm2d(4), nn.ReLU(), nn.AdaptiveAvgPool2d(1),
                        nn.Flatten(), nn.Dropout(0.2), nn.Linear(4, 3))
    cfg = SceneConfig(epochs=3, batch_size=8, lr=lr, input_size=16, seed=3, device="cpu", progress=False,
                      step_size=2, plot=False)
    res = train_scene(net, _scene_data(0), _scene_data(1), tmp, cfg, stop_after=stop_after)
    return net, res


def test_scene_resume_equals_uninterrupted(tmp_path):
    full, res_full = _scene_run(tmp_path / "a")
    _scene_run(tmp_path / "b", stop_after=2)
    resumed, res = _scene_run(tmp_path / "b")
    assert [r["epoch"] for r in res.history] == [1, 2, 3]
    assert [r["lr"] for r in res.history] == pytest.approx([0.05, 0.05, 0.005])
    for (k, a), b in zip(full.state_dict().items(), resumed.state_dict().values()):
        assert torch.equal(a, b), k
    assert res.history[-1]["val_top1"] == res_full.history[-1]["val_top1"]


def test_resume_refuses_changed_settings(tmp_path):
    _scene_run(tmp_path, stop_after=1)
    with pytest.raises(CheckpointError, match="settings changed"):
        _scene_run(tmp_path, lr=0.1)


def test_describe_images_with_workers_matches_in_process():
    from baselines.training.description_branch import DescriptorNet, describe_images
    from baselines.training.loaders import plain_transform

    frozen, trained = _nets()
    net = DescriptorNet(frozen, trained)
    images = _route(7, 3, "w")
    kw = dict(transform=plain_transform(None), batch_size=3, device=torch.device("cpu"))
    a = describe_images(net, images, **kw)
    b = describe_images(net, images, workers=1, **kw)
    assert a.shape == (7, 32)
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_early_stopping_after_patience_epochs_without_improvement(tmp_path):
    torch.manual_seed(0)
    frozen = nn.Sequential(nn.Conv2d(3, 6, 3, stride=2, padding=1), nn.ReLU())
    trained = nn.Sequential(nn.Conv2d(6, 8, 3, padding=1), nn.ReLU(), NetVLAD(4, 8))  # no BN: lr 0 = frozen
    train = TripletData.from_positions(_route(12, 1, "q", 1.0), _route(12, 1, "db"), positive_radius=5,
                                       negative_radius=10)
    val = RetrievalData.from_positions(_route(9, 2, "vq", 1.0), _route(9, 2, "vdb"), radius=10)
    cfg = NetVLADConfig(epochs=10, patience=1, lr=0.0, momentum=0.0, weight_decay=0.0, n_sample=10,
                        n_candidates=5, n_neg=1, seed=0, device="cpu", progress=False, plot=False)
    res = train_netvlad(frozen, trained, train, val, tmp_path, cfg)
    assert [r["epoch"] for r in res.history] == [0, 1, 2] and res.stopped_early and res.best_epoch == 0
    again = train_netvlad(frozen, trained, train, val, tmp_path, cfg)  # resuming a stopped run adds nothing
    assert len(again.history) == 3 and again.stopped_early
