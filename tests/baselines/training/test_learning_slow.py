"""The learning effect on held-out synthetic routes (slow: ~12 CPU-min, ~16 min wall on 2 shared cores; ``-m slow``).

Runs :func:`baselines.training.demo.run_demo` with its defaults (scene stage on seeds 0-3, triplet stage on
seeds 0,1, validation seed 100, every figure on test seeds 200,201) and checks what each stage must gain.
"""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.weights]


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    from baselines.training.demo import DemoConfig, run_demo
    from baselines.unified.weights import cached_weights_path

    if not cached_weights_path("mobilenet_v2").is_file():
        pytest.skip("torchvision MobileNetV2 ImageNet weights are not in the local torch hub cache (see README)")
    cfg = DemoConfig(progress=False, device="cpu")  # the demo's defaults: the configuration of the note
    return run_demo(tmp_path_factory.mktemp("demo"), cfg)


def test_scene_branch_well_above_chance_on_held_out_routes(figures):
    s = figures["scene"]
    chance = max(s["chance_top1"].values())
    assert s["test_after"]["val_top1"] >= chance + 0.2
    assert s["test_after"]["val_top1"] >= s["test_before"]["val_top1"] + 0.2


@pytest.mark.xfail(strict=True, reason="measured 2026-12-15: with the scene-trained BaseNet (best val epoch, "
                   "4 scene routes) the cluster-initialised Branch-2 already reaches test R@1 0.50 and 3 triplet "
                   "epochs on 185 tuples give 0.46; with the weaker BaseNet of 2 scene routes it was 0.10 -> 0.39. "
                   "Follow-up (notes/issue-7.md): eval-mode Branch-2 BN, 6 training routes, 8 epochs, lr 1e-4, "
                   "n_neg 10, 3 validation routes: R@1 -0.04..+0.13 by mining seed; no setting gains for every seed")
def test_triplet_training_raises_recall_at_1_over_cluster_init(figures):
    before = figures["clusters"]["test"]["joint"]["recall_at_1"]
    after = figures["netvlad"]["test"]["joint"]["recall_at_1"]
    assert after >= before + 0.05


def test_trained_checkpoint_beats_untrained_unified_localizer(figures):
    loc = figures["localizer"]
    assert loc["trained_checkpoint"]["max_f1"] > loc["untrained_random"]["max_f1"]
    assert loc["trained_checkpoint"]["recall_at_1_with_positive"] > loc["untrained_random"]["recall_at_1_with_positive"]
