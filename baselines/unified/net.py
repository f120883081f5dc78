"""The unified network (docs/algorithms.md section 1): one BaseNet, a scene branch and a place branch.

::

    image -> BaseNet -+-> Branch-1 (last ``volume`` blocks + head conv) -> mean pool -> classifier -> scene logits
                      +-> Branch-2 (a second copy of those blocks) -> NetVLAD -> [PCA-whitening] -> descriptor

``volume`` n is the number of trailing backbone blocks that are duplicated:

* MobileNetV2 (``features[0..17]`` are the 18 blocks, ``features[18]`` the 1x1 head conv of the scene
  head): BaseNet = ``features[0 .. 17-n]``, Branch-2 = ``features[18-n .. 17]`` (D = 320), Branch-1 =
  ``features[18-n .. 18]`` then mean pool, ``Dropout(0.2)``, ``Linear(1280 -> classes)``. n = 11 gives a
  28x28x32 BaseNet output at 224 input.
* ShuffleNetV2 x1.0 (16 blocks: stage2 4, stage3 8, stage4 4): BaseNet = ``conv1``, ``maxpool`` (kept, unlike
  the authors' code, docs/algorithms.md section 12) and the first 16-n blocks; Branch-2 = the last n blocks (D = 464);
  Branch-1 = those blocks, ``conv5``, mean pool, ``fc``.

One :meth:`UnifiedNet.forward` computes BaseNet once and returns both outputs. The backbones are data
(:data:`BACKBONES`); adding one means adding a :class:`BackboneSpec`.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import torch
from torch import nn
from torchvision import models

from baselines.unified.netvlad import NetVLAD
from baselines.unified.pca import WHITENING_VARIANTS, PCAWhitening
from baselines.unified.weights import load_cached_state_dict
from placebench.errors import CheckpointError, UnknownNameError
from placebench.scene_names import canonical_scene_names

__all__ = ["BACKBONES", "BackboneSpec", "UnifiedConfig", "UnifiedNet", "UnifiedOutput"]


class _Split(NamedTuple):
    base: list[nn.Module]
    blocks: list[nn.Module]  # the trailing `volume` blocks (Branch-2; Branch-1 gets a copy)
    head_conv: nn.Module  # Branch-1's extra conv (MobileNetV2 features[18], ShuffleNet conv5)
    classifier: nn.Module  # after the mean pool


@dataclass(frozen=True)
class BackboneSpec:
    """How to build and split one torchvision backbone."""

    builder: Callable[..., nn.Module]
    num_blocks: int  # splittable blocks; volume must lie in [1, num_blocks - 1]
    descriptor_channels: int  # D of the Branch-2 output
    split: Callable[[nn.Module, int], _Split]


def _split_mobilenet_v2(model: nn.Module, volume: int) -> _Split:
    feats = list(model.features)
    return _Split(base=feats[:18 - volume], blocks=feats[18 - volume:18], head_conv=feats[18],
                  classifier=model.classifier)


def _split_shufflenet_v2(model: nn.Module, volume: int) -> _Split:
    blocks = [*model.stage2, *model.stage3, *model.stage4]
    return _Split(base=[model.conv1, model.maxpool, *blocks[:16 - volume]], blocks=blocks[16 - volume:],
                  head_conv=model.conv5, classifier=model.fc)


#: Registered backbones (data, not branches in code).
BACKBONES: dict[str, BackboneSpec] = {
    "mobilenet_v2": BackboneSpec(models.mobilenet_v2, 18, 320, _split_mobilenet_v2),
    "shufflenet_v2_x1_0": BackboneSpec(models.shufflenet_v2_x1_0, 16, 464, _split_shufflenet_v2),
}


@dataclass
class UnifiedConfig:
    """Everything that defines the architecture (stored in checkpoints)."""

    backbone: str = "mobilenet_v2"
    volume: int = 11
    num_clusters: int = 64
    pca_dim: int | None = 2560
    num_classes: int = 365
    class_names: tuple[str, ...] | None = None
    input_size: int = 224
    whitening: str = "code"
    extra: dict[str, Any] = field(default_factory=dict)  # free-form provenance (training recipe, data)

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise UnknownNameError("backbone", self.backbone, list(BACKBONES))
        spec = BACKBONES[self.backbone]
        if not 1 <= int(self.volume) <= spec.num_blocks - 1:
            raise ValueError(f"{self.backbone}: volume must lie in [1, {spec.num_blocks - 1}], got {self.volume}")
        if int(self.num_clusters) < 1 or int(self.num_classes) < 1 or int(self.input_size) < 16:
            raise ValueError(f"bad UnifiedConfig: num_clusters={self.num_clusters}, num_classes={self.num_classes},"
                             f" input_size={self.input_size}")
        if self.pca_dim is not None and not 1 <= int(self.pca_dim) <= self.netvlad_dim:
            raise ValueError(f"pca_dim must be None or in [1, {self.netvlad_dim}], got {self.pca_dim}")
        if self.whitening not in WHITENING_VARIANTS:
            raise ValueError(f"whitening must be one of {WHITENING_VARIANTS}, got {self.whitening!r}")
        if self.class_names is not None:
            # the canonical spelling (Places365's "/a/airfield" -> "airfield"), the one datasets' labels use;
            # old checkpoints that stored the raw names load into it too
            self.class_names = canonical_scene_names(self.class_names, where="UnifiedConfig.class_names")
            if len(self.class_names) != int(self.num_classes):
                raise ValueError(f"{len(self.class_names)} class names for num_classes={self.num_classes}")
        self.volume, self.num_clusters, self.num_classes = int(self.volume), int(self.num_clusters), \
            int(self.num_classes)
        self.input_size = int(self.input_size)
        self.pca_dim = None if self.pca_dim is None else int(self.pca_dim)

    @property
    def descriptor_channels(self) -> int:
        return BACKBONES[self.backbone].descriptor_channels

    @property
    def netvlad_dim(self) -> int:
        return int(self.num_clusters) * self.descriptor_channels

    @property
    def descriptor_dim(self) -> int:
        return self.pca_dim if self.pca_dim is not None else self.netvlad_dim

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["class_names"] = None if self.class_names is None else list(self.class_names)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> UnifiedConfig:
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(data) - known)
        if unknown:
            raise CheckpointError(f"unknown UnifiedConfig fields {unknown}; known: {sorted(known)}")
        return cls(**data)


class UnifiedOutput(NamedTuple):
    """``logits`` ``[B, classes]`` (``None`` when not asked for) and the place ``descriptor`` ``[B, dim]``."""

    logits: torch.Tensor | None
    descriptor: torch.Tensor


class UnifiedNet(nn.Module):
    """The unified scene + place network (see the module docstring).

    Args:
        backbone: ``"mobilenet_v2"`` or ``"shufflenet_v2_x1_0"``.
        volume: trailing blocks in each branch (default 11).
        num_clusters: NetVLAD K (64).
        pca_dim: PCA-whitening output size (2560), or ``None`` for the raw K*D NetVLAD vector. The layer
            starts unfitted (see :class:`PCAWhitening`).
        num_classes, class_names: the scene vocabulary (365 Places classes by default; names optional).
        weights: ``None`` or ``"random"`` = random initialisation (torchvision's convention), or a torchvision
            weight name such as ``"IMAGENET1K_V1"`` read from the local torch hub cache or the offline wheel
            (:func:`~baselines.unified.weights.find_torchvision_weights`; never downloaded);
            both branches start from the same backbone weights, the scene classifier is re-initialised when
            the class count differs from ImageNet's 1000.
        whitening: ``"code"`` or ``"standard"`` (docs/algorithms.md section 4), the variant a PCA fit is turned into.
        input_size: the square crop preprocessing produces (recorded for the localizer).
    """

    def __init__(self, backbone: str = "mobilenet_v2", volume: int = 11, num_clusters: int = 64,
                 pca_dim: int | None = 2560, num_classes: int = 365, class_names: Sequence[str] | None = None,
                 weights: str | None = None, *, whitening: str = "code", input_size: int = 224,
                 extra: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.config = UnifiedConfig(backbone, volume, num_clusters, pca_dim, num_classes,
                                    None if class_names is None else tuple(class_names), input_size, whitening,
                                    dict(extra or {}))
        spec = BACKBONES[backbone]
        if weights == "random":
            weights = None
        if weights is None:
            model = spec.builder(weights=None, num_classes=num_classes)
        else:
            model = spec.builder(weights=None, num_classes=1000)
            model.load_state_dict(load_cached_state_dict(backbone, weights))
        parts = spec.split(model, self.config.volume)
        self.base = nn.Sequential(*parts.base)
        self.scene_branch = nn.Sequential(*copy.deepcopy(parts.blocks), parts.head_conv)
        classifier = parts.classifier
        if weights is not None and num_classes != 1000:
            classifier = _replace_last_linear(classifier, num_classes)
        self.scene_head = classifier
        self.place_branch = nn.Sequential(*parts.blocks)
        self.netvlad = NetVLAD(num_clusters, spec.descriptor_channels)
        self.pca = None if pca_dim is None else PCAWhitening(self.config.netvlad_dim, pca_dim, variant=whitening)
        self.weights = weights
        self._base_frozen = False

    # --- properties ---------------------------------------------------------------------------------
    @property
    def descriptor_dim(self) -> int:
        return self.config.descriptor_dim

    @property
    def netvlad_dim(self) -> int:
        return self.config.netvlad_dim

    @property
    def class_names(self) -> tuple[str, ...] | None:
        return self.config.class_names

    # --- training helpers ---------------------------------------------------------------------------
    def freeze_base(self, frozen: bool = True) -> UnifiedNet:
        """Freeze BaseNet: no gradients and eval-mode batch norm even under ``train()`` (docs/algorithms.md 3.2)."""
        self._base_frozen = bool(frozen)
        self.base.requires_grad_(not frozen)
        if frozen:
            self.base.eval()
        return self

    def train(self, mode: bool = True) -> UnifiedNet:
        super().train(mode)
        if self._base_frozen:
            self.base.eval()
        return self

    # --- forward ------------------------------------------------------------------------------------
    def forward(self, x: torch.Tensor, *, scenes: bool = True, whiten: bool | None = None) -> UnifiedOutput:
        """``x`` ``[B, 3, H, W]`` (normalised) -> :class:`UnifiedOutput` (BaseNet runs once).

        ``whiten``: apply the PCA-whitening layer (default: whenever the network has one; it raises
        ``ModelStateError`` when unfitted). ``scenes=False`` skips Branch-1.
        """
        features = self.base(x)
        descriptor = self.describe_features(features, whiten=whiten)
        logits = self.classify_features(features) if scenes else None
        return UnifiedOutput(logits, descriptor)

    def describe_features(self, features: torch.Tensor, *, whiten: bool | None = None) -> torch.Tensor:
        """Branch-2 + NetVLAD (+ PCA-whitening) on a BaseNet output."""
        descriptor = self.netvlad(self.place_branch(features))
        if whiten is None:
            whiten = self.pca is not None
        if whiten:
            if self.pca is None:
                raise CheckpointError("whiten=True but this network has no PCA-whitening layer (pca_dim=None)")
            descriptor = self.pca(descriptor)
        return descriptor

    def classify_features(self, features: torch.Tensor) -> torch.Tensor:
        """Branch-1 on a BaseNet output: scene logits ``[B, classes]``."""
        return self.scene_head(self.scene_branch(features).mean(dim=(2, 3)))

    def place_features(self, x: torch.Tensor) -> torch.Tensor:
        """The Branch-2 feature map ``[B, D, h, w]`` fed to NetVLAD (cluster initialisation uses it)."""
        return self.place_branch(self.base(x))


def _replace_last_linear(head: nn.Module, num_classes: int) -> nn.Module:
    """A copy of ``head`` whose final ``nn.Linear`` has ``num_classes`` outputs (freshly initialised)."""
    if isinstance(head, nn.Linear):
        return nn.Linear(head.in_features, num_classes)
    if isinstance(head, nn.Sequential) and isinstance(head[-1], nn.Linear):
        layers = list(head)
        layers[-1] = nn.Linear(layers[-1].in_features, num_classes)
        return nn.Sequential(*layers)
    raise TypeError(f"cannot find the final Linear layer of {type(head).__name__}")
