"""Same seed, same inputs -> byte-identical metrics CSVs and identical checkpoints, for every training stage
and the demo (CPU). Issue 13 item 8: the network used to be built before the seed was set."""

from __future__ import annotations

import json

import pytest
import torch

from placebench.cli.main import main

pytest.importorskip("baselines.unified.localizer")

DATA = ["--synthetic", "easy", "--seeds", "0", "--num-frames", "16", "--image-size", "64,64", "--no-progress",
        "--no-plot"]
RADII = ["--positive-radius", "4", "--negative-radius", "8"]


def _tensors(path):
    from baselines.unified.checkpoint import read_checkpoint

    return read_checkpoint(path)["state_dict"]


def _same_tensors(a, b):
    ta, tb = _tensors(a), _tensors(b)
    assert sorted(ta) == sorted(tb)
    for k in ta:
        assert torch.equal(ta[k], tb[k]), k


def _scene(out, seed="3"):
    assert main(["train", "scene", *DATA, "--val-seeds", "100", "--init", "random", "--input-size", "64",
                 "--epochs", "2", "--batch-size", "16", "--seed", seed, "--out", str(out)]) == 0


def test_two_seeded_scene_runs_identical(tmp_path, capsys):
    _scene(tmp_path / "a")
    _scene(tmp_path / "b")
    capsys.readouterr()
    csv_a = (tmp_path / "a" / "scene_metrics.csv").read_bytes()
    assert csv_a == (tmp_path / "b" / "scene_metrics.csv").read_bytes()
    assert b"seconds" not in csv_a  # wall-clock times go to their own file, never into the metrics
    assert (tmp_path / "a" / "scene_timing.csv").is_file()
    _same_tensors(tmp_path / "a" / "scene.pt", tmp_path / "b" / "scene.pt")
    # and another seed gives another run (the seed is used at all)
    _scene(tmp_path / "c", seed="4")
    assert (tmp_path / "c" / "scene_metrics.csv").read_bytes() != csv_a


# a random network trained briefly on a 16-frame route has near-identical features: the cluster stage says so
@pytest.mark.filterwarnings("ignore:NetVLAD.init_from_clusters. alpha:RuntimeWarning")
def test_two_seeded_clusters_netvlad_pca_runs_identical(tmp_path, capsys):
    for run in ("a", "b"):
        d = tmp_path / run
        # clusters from a fresh network: the network is built from the seed too
        assert main(["train", "clusters", "--init", "random", "--input-size", "64", *DATA,
                     "--images", "16", "--niter", "5", "--seed", "5", "--out", str(d / "clusters.pt")]) == 0
        assert main(["train", "netvlad", "--checkpoint", str(d / "clusters.pt"), *DATA, *RADII, "--val-seeds",
                     "100", "--epochs", "2", "--n-neg", "2", "--n-sample", "20", "--seed", "5",
                     "--out", str(d / "nv")]) == 0
        assert main(["train", "pca", "--checkpoint", str(d / "nv" / "netvlad.pt"), *DATA, "--samples", "40",
                     "--dim", "8", "--seed", "5", "--out", str(d / "unified.pt")]) == 0
    capsys.readouterr()
    a, b = tmp_path / "a", tmp_path / "b"
    _same_tensors(a / "clusters.pt", b / "clusters.pt")
    csv = (a / "nv" / "netvlad_metrics.csv").read_bytes()
    assert csv == (b / "nv" / "netvlad_metrics.csv").read_bytes() and b"seconds" not in csv
    _same_tensors(a / "nv" / "netvlad.pt", b / "nv" / "netvlad.pt")
    _same_tensors(a / "unified.pt", b / "unified.pt")


@pytest.mark.filterwarnings("ignore:NetVLAD.init_from_clusters. alpha:RuntimeWarning")
def test_two_seeded_demo_runs_identical(tmp_path):
    from baselines.training.demo import DemoConfig, run_demo

    cfg = dict(preset="easy", num_frames=16, image_size=48, train_seeds=(0,), scene_seeds=(0,), val_seeds=(100,),
               test_seeds=(200,), init="random", scene_epochs=1, scene_batch=16, cluster_images=16,
               netvlad_epochs=1, n_neg=2, n_sample=20, tuples="ground_truth", pca_dim=8, pca_samples=30,
               localizer_eval=False, seed=2, device="cpu", progress=False)
    figs = [run_demo(tmp_path / run, DemoConfig(**cfg)) for run in ("a", "b")]
    for f in figs:  # every wall-clock figure is under "timing", and only there
        assert f.pop("timing")["total_s"] > 0 and "seconds" not in json.dumps(f)
    assert json.dumps(figs[0], sort_keys=True) == json.dumps(figs[1], sort_keys=True)
    for name in ("scene/scene_metrics.csv", "netvlad/netvlad_metrics.csv"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    for name in ("clusters.pt", "netvlad.pt", "unified.pt"):
        _same_tensors(tmp_path / "a" / name, tmp_path / "b" / name)
