"""The descriptor pipeline as a method sees it: its options and signature, its capabilities (protocols), the
step as four timed parts, the one top-k selection, and progress bars that honour TQDM_DISABLE."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
import torch

from baselines.cosine_scan import top_k_indices
from baselines.global_descriptor import GlobalDescriptorLocalizer
from placebench.errors import EnvStateError, LocalizerError
from placebench.localizer import EnvironmentBinding, ShardedExtraction, ThreadSettings, TimedParts
from placebench.registry import check_arguments
from placebench.traverse import Traverse


class Tiny(GlobalDescriptorLocalizer):
    name = "tiny-pipeline"

    def __init__(self, *, width: int = 8, **options) -> None:
        super().__init__(resize=None, crop=None, **options)
        torch.manual_seed(0)
        self.net = torch.nn.Conv2d(3, width, 3).eval()

    def describe(self, batch: torch.Tensor) -> torch.Tensor:
        return self.net(batch).mean(dim=(2, 3))


def traverse(n: int, seed: int = 0) -> Traverse:
    imgs = np.random.default_rng(seed).integers(0, 256, size=(n, 20, 28, 3), dtype=np.uint8)
    return Traverse.from_function(n, lambda i: imgs[i], fingerprint_source=f"pipeline-{seed}", name="db")


def test_the_signature_lists_every_option_with_the_methods_defaults() -> None:
    from baselines.unified.localizer import UnifiedLocalizer
    from baselines.unified_imagenet import UnifiedImageNetLocalizer

    tiny = inspect.signature(Tiny).parameters
    assert list(tiny)[:3] == ["width", "resize", "crop"] and tiny["sequence"].default is False
    unified = inspect.signature(UnifiedLocalizer).parameters
    assert unified["sequence"].default is True and unified["mu"].default == 1.2
    assert unified["index"].default == "float32"
    assert "checkpoint" in unified and "kwargs" not in unified and "options" not in unified
    imagenet = inspect.signature(UnifiedImageNetLocalizer).parameters
    assert imagenet["cluster_images"].default == 500 and imagenet["batch_size"].default == 16
    with pytest.raises(LocalizerError, match="does not accept the arguments"):  # --arg and sweep specs
        check_arguments("unified", UnifiedLocalizer, {"sequnce": False})
    check_arguments("unified", UnifiedLocalizer, {"sequence": False, "cluster_images": 4})


def test_capabilities_are_protocols_and_the_step_is_its_parts() -> None:
    loc = Tiny(sequence=True, ranking_k=4)
    assert isinstance(loc, ShardedExtraction) and isinstance(loc, TimedParts) and isinstance(loc, ThreadSettings)
    assert not isinstance(loc, EnvironmentBinding)
    with pytest.raises(LocalizerError, match="before build") as info:
        loc.localize({"image": np.zeros((20, 28, 3), np.uint8)})
    assert isinstance(info.value, EnvStateError)
    db = traverse(9)
    loc.build(db)
    frame = np.asarray(db[4])
    answer = loc.localize({"image": frame})
    assert set(loc.last_timings()) == {"preprocess", "network", "search", "matching"}
    loc.reset()
    value = frame
    for _, fn, _ in loc.step_parts():
        value = fn(value)
    assert value.match == answer.match and np.array_equal(value.ranking, answer.ranking)
    with pytest.raises(LocalizerError, match="no 'image'"):
        loc.localize({"frame": frame})


def test_a_deep_copy_of_a_built_localizer_steps_its_own_cone() -> None:
    """Vector envs run a deep copy per stream: the copy's steps must not move the original's matcher."""
    import copy

    db = traverse(9, 2)
    loc = Tiny(sequence=True, mu=None)
    loc.build(db)
    twin = copy.deepcopy(loc)
    for i in (2, 3, 4):
        twin.localize({"image": np.asarray(db[i])})
    assert twin.decision._matcher.steps == 3 and loc.decision._matcher.steps == 0


def test_top_k_breaks_ties_by_index_also_across_the_kth_place() -> None:
    scores = np.array([0.5, 0.9, 0.5, 0.9, 0.5, 0.1])
    assert top_k_indices(scores, 3).tolist() == [1, 3, 0]
    assert top_k_indices(scores, 4).tolist() == [1, 3, 0, 2]
    assert top_k_indices(scores, 10).tolist() == [1, 3, 0, 2, 4, 5]
    assert top_k_indices(scores, 0).tolist() == []
    rng = np.random.default_rng(0)
    for _ in range(20):
        s = rng.integers(0, 4, 30).astype(np.float32)  # many ties
        k = int(rng.integers(1, 30))
        assert top_k_indices(s, k).tolist() == np.lexsort((np.arange(30), -s))[:k].tolist()


def test_tqdm_disable_silences_the_database_bar(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setenv("TQDM_DISABLE", "1")
    Tiny(batch_size=2, progress=True).build(traverse(8, 1))
    assert "database descriptors" not in capsys.readouterr().err
    monkeypatch.setenv("TQDM_DISABLE", "0")
    Tiny(batch_size=2, progress=True).build(traverse(8, 1))
    assert "database descriptors" in capsys.readouterr().err
