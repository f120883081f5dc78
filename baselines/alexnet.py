"""``alexnet-fc6``: off-the-shelf ImageNet AlexNet features + nearest neighbour (Sünderhauf et al. 2015).

Sünderhauf, Shirazi, Dayoub, Upcroft and Milford, "On the performance of ConvNet features for place
recognition" (IROS 2015): a whole image described by one layer of an ImageNet AlexNet, matched by
nearest neighbour; mid layers (conv3) are robust to appearance change, fc6 more robust to viewpoint
change. docs/algorithms.md section 9 fixes the details:

- network: torchvision's AlexNet (the "one weird trick" variant, weights ``alexnet-owt-7be5be79.pth``) at
  224 x 224, ImageNet mean/std (the original used Caffe's reference AlexNet at 227 with mean subtraction);
- descriptor: ``layer="fc6"``: the 4096-d output of ``classifier[1]`` (the first Linear, 9216 -> 4096)
  *after* its ReLU ``classifier[2]`` (the in-place ReLU means Caffe's fc6 blob holds the rectified
  values); dropout ``classifier[0]`` is inactive in eval mode. ``layer="conv3"``: ``features[6]`` after its
  ReLU ``features[7]``, 384 x 13 x 13 = 64,896 values at 224 input;
- matching: cosine nearest neighbour over the whole database, confidence = the best cosine similarity;
  optionally the shared online cone sequence matcher (``sequence=True``, not in the original paper).

Weights are never downloaded: they are read from ``weights=PATH`` or from the torch hub cache; a
random-initialised network only with ``random_init=True``.
"""

from __future__ import annotations

import os
from typing import Any, ClassVar

import torch
from torch import nn

from baselines.global_descriptor import GlobalDescriptorLocalizer, find_checkpoint, load_state_dict
from placebench.checks import check_choice
from placebench.errors import CheckpointError

ALEXNET_WEIGHTS_FILE = "alexnet-owt-7be5be79.pth"
HOW_TO_GET = (
    "On a machine with internet access run `python -c \"import torchvision; "
    "torchvision.models.alexnet(weights='IMAGENET1K_V1')\"` (it downloads "
    f"https://download.pytorch.org/models/{ALEXNET_WEIGHTS_FILE}) and copy the file into "
    "$TORCH_HOME/hub/checkpoints/ on this machine.")

#: layer name -> (the torchvision modules that end at it, the descriptor size at 224 x 224 input)
LAYERS: dict[str, tuple[str, int]] = {
    "fc6": ("features, avgpool, flatten, classifier[0:3] (Dropout, Linear 9216->4096, ReLU)", 4096),
    "conv3": ("features[0:8] (conv1..conv3 and conv3's ReLU)", 384 * 13 * 13),
}


class AlexNetTrunk(nn.Module):
    """torchvision AlexNet cut after ``layer``'s ReLU; ``forward`` returns ``[B, D]`` (not normalised)."""

    def __init__(self, alexnet: nn.Module, layer: str) -> None:
        super().__init__()
        if layer not in LAYERS:
            raise ValueError(f"alexnet: layer must be one of {sorted(LAYERS)}, got {layer!r}")
        self.layer = layer
        if layer == "conv3":
            self.body = nn.Sequential(*list(alexnet.features.children())[:8])
        else:
            self.body = nn.Sequential(alexnet.features, alexnet.avgpool, nn.Flatten(1),
                                      *list(alexnet.classifier.children())[:3])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x).flatten(1)


def build_alexnet(*, weights: str | os.PathLike[str] | None = None, random_init: bool = False) -> nn.Module:
    """torchvision AlexNet in eval mode with ImageNet weights (strictly loaded), or random if asked."""
    from torchvision.models import alexnet

    with torch.random.fork_rng(devices=[]):  # a reproducible random init that leaves the global RNG alone
        torch.manual_seed(0)
        model = alexnet(weights=None)
    if weights is not None or not random_init:
        path = weights if weights is not None else find_checkpoint(ALEXNET_WEIGHTS_FILE, what="alexnet-fc6",
                                                                      how_to_get=HOW_TO_GET)
        state = load_state_dict(path, what="alexnet-fc6")
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as exc:
            raise CheckpointError(f"alexnet-fc6: {os.fspath(path)!r} is not a torchvision AlexNet state dict: "
                                  f"{exc}") from exc
    return model.eval()


class AlexNetLocalizer(GlobalDescriptorLocalizer):
    """AlexNet fc6 (or conv3) + cosine nearest neighbour (module docstring).

    Args:
        layer: ``"fc6"`` (4096-d, post-ReLU) or ``"conv3"`` (64,896-d at 224 input, post-ReLU).
        weights: a torchvision AlexNet state dict; default: ``alexnet-owt-7be5be79.pth`` in the torch cache.
        random_init: use an untrained network when no weights are given (tests only).
        **kwargs: :class:`~baselines.global_descriptor.GlobalDescriptorLocalizer` options (``sequence``...).
    """

    name: ClassVar[str] = "alexnet-fc6"
    version: ClassVar[str] = "1"

    def __init__(self, layer: str = "fc6", *, weights: str | os.PathLike[str] | None = None,
                 random_init: bool = False, **kwargs: Any) -> None:
        self.layer = check_choice(layer, "layer", LAYERS, who="alexnet-fc6")  # before anything is built
        super().__init__(**kwargs)
        self.weights = None if weights is None else os.fspath(weights)
        self.random_init = bool(random_init) and weights is None
        self.net = AlexNetTrunk(build_alexnet(weights=weights, random_init=random_init), self.layer)
        self.net.eval().to(self.device)

    def describe(self, batch: torch.Tensor) -> torch.Tensor:
        return self.net(batch)

    def network_config(self) -> dict[str, Any]:
        return {"layer": self.layer, "weights": self.weights or ("random" if self.random_init
                                                                 else ALEXNET_WEIGHTS_FILE)}
