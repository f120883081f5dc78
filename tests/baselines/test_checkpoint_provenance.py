"""Checkpoints say what they are (stages, init) and ``reproduce pittsburgh30k`` labels, sizes and runs them by
that record (issue 13 items 4 and 5)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from baselines.reproduce import PAPER_TABLE6, PAPER_TABLE7, paper_pittsburgh_row, plan_pittsburgh
from baselines.training import model as m
from baselines.unified.checkpoint import (
    CHECKPOINT_FORMAT,
    Provenance,
    describe_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from placebench.cli.main import build_parser
from placebench.errors import CheckpointError, LocalizerError


def _net(**kw):
    torch.manual_seed(0)
    args = dict(init="random", num_clusters=64, classes=("a", "b", "c"), input_size=32)
    args.update(kw)
    return m.build(**args)


def _whitened(net, dim=16):
    out = m.with_pca_dim(net, dim)
    with torch.no_grad():
        out.pca.set_projection(torch.randn(dim, out.config.netvlad_dim), torch.zeros(dim))
    return out


def _old_style(path, *, pca_dim=16, meta):
    """A checkpoint as the training stages wrote them before the record: an unfitted PCA layer from the scene
    stage on (announced as pca_dim), meta with only 'stage' and the carried-along metrics."""
    from baselines.unified import UnifiedNet

    torch.manual_seed(0)
    net = UnifiedNet(num_clusters=64, pca_dim=pca_dim, num_classes=3, class_names=("a", "b", "c"), input_size=32)
    torch.save({"format": CHECKPOINT_FORMAT, "format_version": 1, "config": net.config.to_dict(),
                "state_dict": net.state_dict(), "meta": meta}, path)
    return path


def test_training_stages_record_weights_stages_and_init(tmp_path):
    net = _net()
    assert net.pca is None  # a fresh training network announces no dimension it cannot produce
    m.save(net, tmp_path / "scene.pt", stage="scene")
    info = describe_checkpoint(tmp_path / "scene.pt")
    assert info.meta["stages"] == ["scene"] and info.meta["weights"] == "random" and info.meta["init"] == "places"
    back = m.load(tmp_path / "scene.pt")
    m.save(back, tmp_path / "clusters.pt", stage="clusters")
    nv = m.load(tmp_path / "clusters.pt")
    m.save(nv, tmp_path / "netvlad.pt", stage="netvlad")
    final = _whitened(m.load(tmp_path / "netvlad.pt"))
    m.save(final, tmp_path / "unified.pt", stage="pca")
    prov = describe_checkpoint(tmp_path / "unified.pt").provenance
    assert prov == Provenance("random", ("scene", "clusters", "netvlad", "pca")) and prov.whitened
    # MbV2*: ImageNet weights straight into clusters/netvlad, no scene stage
    star = Provenance("imagenet").then("clusters").then("netvlad")
    assert star.init == "imagenet" and not star.whitened
    assert star.then("pca").then("netvlad").stages == ("clusters", "netvlad", "netvlad")  # a stale PCA is dropped


def test_an_unfitted_pca_layer_is_never_saved_and_never_run(tmp_path):
    from baselines.unified.localizer import UnifiedLocalizer

    net = m.with_pca_dim(_net(), 16)
    with pytest.raises(CheckpointError, match="unfitted PCA"):
        save_checkpoint(net, tmp_path / "x.pt")
    with pytest.raises(LocalizerError, match="not fitted"):  # at construction, not mid-run
        UnifiedLocalizer(net=net, progress=False, cache=False)


def test_a_record_that_contradicts_the_network_is_refused(tmp_path):
    net = _whitened(_net())
    save_checkpoint(net, tmp_path / "a.pt", meta={"stages": ["scene", "netvlad"], "weights": "random"})
    with pytest.raises(CheckpointError, match="does not describe this network"):
        describe_checkpoint(tmp_path / "a.pt")
    save_checkpoint(_net(), tmp_path / "b.pt", meta={"stages": ["scene"], "weights": "random", "init": "imagenet"})
    with pytest.raises(CheckpointError, match="contradicts"):
        describe_checkpoint(tmp_path / "b.pt")


def test_pre_pca_old_checkpoint_is_a_20480_d_table6_row_and_runs(tmp_path):
    """Old code: labelled 'dim=16' (the unfitted layer's) with Table 7's numbers, and the first forward crashed."""
    from baselines.unified.localizer import UnifiedLocalizer
    from placebench import Traverse

    path = _old_style(tmp_path / "netvlad.pt", meta={"stage": "netvlad", "epoch": 3, "val_top1": 0.4,
                                                      "clusters": {"alpha": 1.0}, "recall_at_5": 0.5})
    info = describe_checkpoint(path)
    assert info.provenance.inferred and info.provenance.stages == ("scene", "clusters", "netvlad")
    row = paper_pittsburgh_row(info)
    assert row.label == "MbV2 n=11 dim=20480" and row.table == "Table 6"
    assert row.values == PAPER_TABLE6[("MbV2", 11)] and "inferred" in row.note
    net = load_checkpoint(path)
    assert net.pca is None and net.descriptor_dim == 20480
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for _ in range(3)]
    db = Traverse.from_function(3, lambda i: frames[i], fingerprint_source="prov-db", name="db")
    loc = UnifiedLocalizer(path, progress=False, cache=False, sequence=False)
    loc.build(db)
    assert loc.localize({"image": frames[1]}).match == 1
    assert loc.config()["provenance"]["stages"] == ["scene", "clusters", "netvlad"]


def test_rows_are_labelled_from_the_record(tmp_path):
    base = _net()
    base.provenance = Provenance("random", ("scene", "clusters"))
    m.save(base, tmp_path / "places_nv.pt", stage="netvlad")
    assert paper_pittsburgh_row(describe_checkpoint(tmp_path / "places_nv.pt")).values == PAPER_TABLE6[("MbV2", 11)]
    white = _whitened(m.load(tmp_path / "places_nv.pt"), 320)
    m.save(white, tmp_path / "places_pca.pt", stage="pca")
    row = paper_pittsburgh_row(describe_checkpoint(tmp_path / "places_pca.pt"))
    assert (row.label, row.table, row.values) == ("MbV2 n=11 dim=320", "Table 7", PAPER_TABLE7[320])
    star = _net(volume=7)
    star.provenance = Provenance("imagenet", ("clusters",))
    m.save(star, tmp_path / "star.pt", stage="netvlad")
    row = paper_pittsburgh_row(describe_checkpoint(tmp_path / "star.pt"))
    assert row.label == "MbV2* n=7 dim=20480" and row.values == PAPER_TABLE6[("MbV2*", 7)]
    # untrained NetVLAD, unknown or random init: labelled so, no paper numbers beside it
    m.save(_net(), tmp_path / "scene.pt", stage="scene")
    assert paper_pittsburgh_row(describe_checkpoint(tmp_path / "scene.pt")).values == ()
    _old_style(tmp_path / "old.pt", meta={"stage": "netvlad"})  # from --init: weights unknown
    row = paper_pittsburgh_row(describe_checkpoint(tmp_path / "old.pt"))
    assert "init unknown" in row.label and row.values == ()
    assert paper_pittsburgh_row(describe_checkpoint(tmp_path / "old.pt"), imagenet=True).label.startswith("MbV2*")


def _pitts_args(tmp_path, monkeypatch, *checkpoints):
    import baselines.reproduce as rp

    monkeypatch.setattr(rp, "_check_dataset", lambda *a, **k: None)  # no 17k-image tree in a unit test
    argv = ["reproduce", "pittsburgh30k", "--root", str(tmp_path)]
    for c in checkpoints:
        argv += ["--checkpoint", str(c)]
    return build_parser().parse_args(argv)


def test_pittsburgh_runs_at_the_resolution_it_was_trained_and_whitened_at(tmp_path, monkeypatch):
    """Old code: every job went through the 224 centre crop (a 640x480 frame lost a quarter of its width)."""
    from baselines.unified.localizer import UnifiedLocalizer
    from baselines.unified.localizer import preprocess as crop
    from placebench import Traverse

    net = _whitened(_net())
    net.provenance = Provenance("random", ("scene", "clusters", "netvlad"))
    m.save(net, tmp_path / "native.pt", stage="pca",
           meta={"resolution": {"clusters": "native", "netvlad": "native", "pca": "native"}})
    m.save(net, tmp_path / "small.pt", stage="pca", meta={"resolution": {"netvlad": [60, 80], "pca": [48, 64]}})
    plan = plan_pittsburgh(_pitts_args(tmp_path, monkeypatch, tmp_path / "native.pt", tmp_path / "small.pt"))
    native, small = plan.jobs[0], plan.jobs[2]
    assert native["kwargs"]["preprocess"] == "full" and native["kwargs"]["resize"] is None
    assert "full resolution" in native["note"]
    assert small["kwargs"]["resize"] == [48, 64] and "48x64" in small["note"]
    # the localizer so configured sees the whole 48 x 96 frame (the crop would see its central 48 x 48)
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 255, (48, 96, 3), dtype=np.uint8) for _ in range(2)]
    db = Traverse.from_function(2, lambda i: frames[i], fingerprint_source="res-db", name="db")
    loc = UnifiedLocalizer(**{**native["kwargs"], "progress": False, "cache": False})
    loc.build(db)
    assert loc.config()["preprocess"] == "full"
    from torchvision.transforms import functional as TF

    x = TF.normalize(TF.to_tensor(frames[0]), (0.485, 0.456, 0.406), (0.229, 0.224, 0.225))
    with torch.no_grad():
        want = loc.net(x[None], scenes=False).descriptor[0].numpy()
        cropped = loc.net(crop(frames[0], 32)[None], scenes=False).descriptor[0].numpy()
    got = loc._index.search(want, 1)
    assert got[0][0] == 0 and got[1][0] < 1e-5  # database descriptor 0 is the full-frame one
    assert not np.allclose(want, cropped, atol=1e-4)
