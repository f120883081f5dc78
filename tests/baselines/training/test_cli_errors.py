"""`placebench train ...`: bad input fails with a clear message before any training starts."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from placebench.cli.main import main

pytest.importorskip("baselines.unified.net")


def _tree(root, classes, n=2):
    for c in classes:
        (root / c).mkdir(parents=True)
        for i in range(n):
            Image.fromarray(np.full((12, 12, 3), 40 * i, np.uint8)).save(root / c / f"{i}.png")


def test_scene_one_class_tree_rejected_before_training(tmp_path, capsys):
    _tree(tmp_path / "train", ["forest_path"])
    _tree(tmp_path / "val", ["forest_path"])
    out = tmp_path / "run"
    rc = main(["train", "scene", "--imagefolder", str(tmp_path / "train"), "--val-imagefolder",
               str(tmp_path / "val"), "--init", "random", "--out", str(out), "--no-progress"])
    assert rc == 2
    assert "single class folder" in capsys.readouterr().err
    assert not out.exists()


def test_netvlad_without_place_data_rejected(tmp_path, capsys):
    rc = main(["train", "netvlad", "--checkpoint", str(tmp_path / "none.pt"), "--out", str(tmp_path / "r")])
    assert rc == 2
    assert "no training data" in capsys.readouterr().err


def test_checkpoint_from_another_backbone_rejected(tmp_path, capsys):
    from baselines.training import model as m

    ckpt = m.save(m.build(backbone="shufflenet_v2_x1_0", init="random", pca_dim=None, num_classes=3),
                  tmp_path / "shuffle.pt")
    with pytest.raises(Exception, match="shufflenet_v2_x1_0 network"):
        m.load(ckpt, expect_backbone="mobilenet_v2")
    _tree(tmp_path / "train", ["a", "b"])
    _tree(tmp_path / "val", ["a", "b"])
    rc = main(["train", "scene", "--imagefolder", str(tmp_path / "train"), "--val-imagefolder",
               str(tmp_path / "val"), "--checkpoint", str(ckpt), "--backbone", "mobilenet_v2",
               "--out", str(tmp_path / "run"), "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "holds a shufflenet_v2_x1_0 network" in err and "--backbone mobilenet_v2" in err
    assert not (tmp_path / "run").exists()


def test_missing_checkpoint_and_both_sources(tmp_path, capsys):
    _tree(tmp_path / "train", ["a", "b"])
    _tree(tmp_path / "val", ["a", "b"])
    args = ["train", "scene", "--imagefolder", str(tmp_path / "train"), "--val-imagefolder", str(tmp_path / "val"),
            "--out", str(tmp_path / "run"), "--no-progress"]
    assert main([*args, "--checkpoint", str(tmp_path / "x.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main([*args, "--checkpoint", str(tmp_path / "x.pt"), "--init", "random"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(args) == 2
    assert "--init" in capsys.readouterr().err


@pytest.mark.parametrize("field,value,match", [("netvlad_bn", "frozen", "netvlad_bn"),
                                               ("tuples", "nearby", "tuples")])
def test_demo_bad_setting_rejected_before_anything_runs(tmp_path, field, value, match):
    from baselines.training.demo import DemoConfig, run_demo
    from placebench.errors import TrainingDataError

    with pytest.raises(TrainingDataError, match=match):
        run_demo(tmp_path / "demo", DemoConfig(**{field: value}, progress=False, device="cpu"))
    assert not (tmp_path / "demo").exists()


def test_netvlad_cli_rejects_unknown_branch_bn(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["train", "netvlad", "--synthetic", "hard", "--branch-bn", "frozen", "--out", str(tmp_path / "r")])
    assert exc.value.code == 2
    assert "--branch-bn" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_netvlad_diverging_to_nan_says_so(tmp_path, capsys):
    """Issue 21, item 12: a learning rate that blows the network up is reported as divergence (where, at which
    learning rate, what to do), not as "rankings contain -1" from the Recall@K of NaN descriptors."""
    from baselines.training import model as m

    ckpt = m.save(m.build(init="random", pca_dim=None, num_classes=3, input_size=64), tmp_path / "a.pt")
    argv = ["train", "netvlad", "--checkpoint", str(ckpt), "--synthetic", "easy", "--seeds", "0", "--num-frames",
            "16", "--image-size", "64,64", "--no-progress", "--no-plot", "--positive-radius", "4",
            "--negative-radius", "8", "--val-seeds", "100", "--epochs", "2", "--n-neg", "1", "--n-sample", "5",
            "--lr", "1e30", "--out", str(tmp_path / "nv")]
    assert main(argv) == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if ": error: " in line]
    assert len(errors) == 1 and "diverged" in errors[0] and "lower --lr" in errors[0] and "-1" not in errors[0]


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 truncated", None], ids=["empty", "truncated", "pickle"])
def test_an_unreadable_training_state_is_one_line_naming_the_file_and_no_resume(tmp_path, capsys, content):
    """Issue 21, item 12: a damaged or foreign training state is one line naming the file and --no-resume,
    never torch's advice to load it with weights_only=False."""
    import io
    import os

    import torch

    from baselines.training import model as m

    ckpt = m.save(m.build(init="random", pca_dim=None, num_classes=3, input_size=64), tmp_path / "a.pt")
    out = tmp_path / "nv"
    out.mkdir()

    class Hostile:
        def __reduce__(self):
            return (os.system, ("true",))

    if content is None:
        buf = io.BytesIO()
        torch.save({"version": 1, "payload": Hostile()}, buf)
        content = buf.getvalue()
    state = out / "netvlad_state.pt"
    state.write_bytes(content)
    argv = ["train", "netvlad", "--checkpoint", str(ckpt), "--synthetic", "easy", "--seeds", "0", "--num-frames",
            "16", "--image-size", "64,64", "--no-progress", "--no-plot", "--positive-radius", "4",
            "--negative-radius", "8", "--val-seeds", "100", "--epochs", "1", "--n-neg", "1", "--n-sample", "5",
            "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if ": error: " in line]
    assert len(errors) == 1 and str(state) in errors[0] and "--no-resume" in errors[0]
    assert "weights_only=False" not in err and "weights_only` set to `False" not in err
