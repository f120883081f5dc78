"""The four `placebench train` stages chained on a tiny synthetic route; the result runs in `unified`."""

from __future__ import annotations

import json

import pytest

from placebench.cli.main import main

pytest.importorskip("baselines.unified.localizer")

DATA = ["--synthetic", "easy", "--seeds", "0", "--num-frames", "16", "--image-size", "64,64", "--no-progress",
        "--no-plot"]
RADII = ["--positive-radius", "4", "--negative-radius", "8"]  # a 16-frame route is 24 m long


# a random network trained briefly on a 16-frame route has near-identical features: the cluster stage says so
@pytest.mark.filterwarnings("ignore:NetVLAD.init_from_clusters. alpha:RuntimeWarning")
def test_train_chain_to_unified_localizer(tmp_path, capsys):
    from baselines.unified import load_checkpoint
    from baselines.unified.localizer import UnifiedLocalizer
    from placebench.datasets import synthetic
    from placebench.env.core import PlaceRecognitionEnv
    from placebench.evaluation import evaluate

    s, c, n, u = tmp_path / "scene", tmp_path / "clusters.pt", tmp_path / "nv", tmp_path / "unified.pt"
    assert main(["train", "scene", *DATA, "--val-seeds", "100", "--init", "random", "--input-size", "64",
                 "--epochs", "1", "--batch-size", "16", "--out", str(s)]) == 0
    assert json.loads(capsys.readouterr().out)["best_epoch"] == 1
    assert (s / "scene.pt").is_file() and (s / "scene_metrics.csv").is_file()
    assert main(["train", "clusters", "--checkpoint", str(s / "scene.pt"), *DATA, "--images", "16",
                 "--niter", "5", "--out", str(c)]) == 0
    assert json.loads(capsys.readouterr().out)["features"] == 16 * 4  # 2x2 Branch-2 map at 64x64
    assert main(["train", "netvlad", "--checkpoint", str(c), *DATA, *RADII, "--val-seeds", "100", "--epochs", "1",
                 "--n-neg", "2", "--n-sample", "20", "--out", str(n)]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["epoch0"]["epoch"] == 0 and res["last"]["epoch"] == 1
    # PCA to 1 dimension: how many directions a briefly trained random network's descriptors of a 16-frame
    # route span is decided by its float rounding (rank 2 on one x86-64 CPU, 6 on an AMD EPYC: issue 21), so
    # the test asks only for what any two distinct descriptors give; the rank check has its own tests
    assert main(["train", "pca", "--checkpoint", str(n / "netvlad.pt"), *DATA, "--samples", "40", "--dim", "1",
                 "--out", str(u)]) == 0
    net = load_checkpoint(u)
    assert net.config.pca_dim == 1 and net.pca.is_fitted and net.checkpoint_meta["stage"] == "pca"
    assert net.config.input_size == 64 and "clusters" in net.checkpoint_meta
    ep = synthetic(preset="easy", seed=300, num_frames=16, image_size=(64, 64))
    report = evaluate(UnifiedLocalizer(u, cache=False, progress=False), PlaceRecognitionEnv(ep), progress=False)
    assert report.summary["n_queries"] == len(ep.query)


def test_resume_with_another_checkpoint_refused(tmp_path, capsys):
    from baselines.training import model as m

    a = m.save(m.build(init="random", pca_dim=None, num_classes=3, input_size=64), tmp_path / "a.pt")
    b = m.save(m.build(init="random", pca_dim=None, num_classes=3, input_size=64, volume=7), tmp_path / "b.pt")
    args = ["train", "netvlad", *DATA, *RADII, "--val-seeds", "100", "--epochs", "1", "--n-neg", "1", "--n-sample", "5",
            "--out", str(tmp_path / "nv")]
    assert main([*args, "--checkpoint", str(a), "--epochs", "0"]) == 0  # writes the epoch-0 state
    capsys.readouterr()
    assert main([*args, "--checkpoint", str(b)]) == 2
    assert "settings changed" in capsys.readouterr().err
