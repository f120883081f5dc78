"""The learning effect on held-out synthetic routes (slow: ~10 min wall on 2 cores; ``-m slow``).

Runs :func:`baselines.training.demo.run_demo` with its defaults (scene and triplet stages on seeds 0-5,
validation seeds 100-102, every figure on test seeds 200-205) and checks what each stage must gain.
"""

from __future__ import annotations

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.weights]


@pytest.fixture(scope="module")
def figures(tmp_path_factory):
    from baselines.training.demo import DemoConfig, run_demo
    from baselines.unified.weights import find_torchvision_weights
    from placebench.errors import WeightsNotFoundError

    try:
        find_torchvision_weights("mobilenet_v2")
    except WeightsNotFoundError as exc:
        pytest.skip(f"no torchvision MobileNetV2 ImageNet weights here: {exc}")
    cfg = DemoConfig(progress=False, device="cpu")  # the demo's defaults: the configuration of the note
    return run_demo(tmp_path_factory.mktemp("demo"), cfg)


def test_scene_branch_well_above_chance_on_held_out_routes(figures):
    s = figures["scene"]
    chance = max(s["chance_top1"].values())
    assert s["test_after"]["val_top1"] >= chance + 0.2
    assert s["test_after"]["val_top1"] >= s["test_before"]["val_top1"] + 0.2


def test_triplet_training_raises_recall_at_1_over_cluster_init(figures):
    """Measured 2026-12-15 from the demo's clusters with mining seeds 0, 1, 2: joint test Recall@1 0.379 ->
    0.490, 0.503, 0.475 (R@5 0.667 -> 0.763, 0.778, 0.765). Asserted: +0.05 on the six test routes together,
    R@5 not lower, and no test route losing more than 0.1 (the worst measured was +0.0)."""
    before, after = figures["clusters"]["test"], figures["netvlad"]["test"]
    assert after["joint"]["recall_at_1"] >= before["joint"]["recall_at_1"] + 0.05
    assert after["joint"]["recall_at_5"] >= before["joint"]["recall_at_5"]
    for b, a in zip(before["per_route"], after["per_route"]):
        assert a["recall_at_1"] >= b["recall_at_1"] - 0.1


def test_trained_checkpoint_beats_untrained_unified_localizer(figures):
    loc = figures["localizer"]
    assert loc["trained_checkpoint"]["max_f1"] > loc["untrained_random"]["max_f1"]
    assert loc["trained_checkpoint"]["recall_at_1_with_positive"] > loc["untrained_random"]["recall_at_1_with_positive"]
    # and the untrained network the localizer uses by default (ImageNet weights, clusters fitted on each test
    # database itself): the fixture skips without those weights
    for key in ("max_f1", "recall_at_1_with_positive"):
        assert loc["trained_checkpoint"][key] > loc["untrained_imagenet"][key]
