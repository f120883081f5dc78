"""Glue between the training recipes and :class:`baselines.unified.UnifiedNet` (issue 6's network).

The loops in this package train plain modules; this module cuts the unified network into the parts each
recipe trains (sharing the parameters, so training a part trains the network) and handles checkpoints:

- scene branch: ``image -> base -> scene_branch -> mean pool -> scene_head``;
- description branch: ``base`` frozen, ``place_branch -> netvlad`` trained;
- cluster initialisation: ``image -> base -> place_branch`` (MobileNetV2 ``features[0..17]``);
- PCA: the NetVLAD vector (``whiten=False``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from placebench.errors import CheckpointError

INITS = ("imagenet", "random")


class SceneNet(nn.Module):
    """``x -> logits`` through BaseNet and Branch-1 of a UnifiedNet (parameters shared with it)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.base, self.scene_branch, self.scene_head = net.base, net.scene_branch, net.scene_head

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.scene_head(self.scene_branch(self.base(x)).mean(dim=(2, 3)))


class PlaceHead(nn.Module):
    """``BaseNet features -> NetVLAD vector`` (Branch-2 + NetVLAD, parameters shared with the UnifiedNet)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.place_branch, self.netvlad = net.place_branch, net.netvlad

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.netvlad(self.place_branch(f))


class PlaceEncoder(nn.Module):
    """``x -> Branch-2 feature map`` (what NetVLAD's clusters are fitted on)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.base, self.place_branch = net.base, net.place_branch

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.place_branch(self.base(x))


class NetVLADVector(nn.Module):
    """``x -> L2-normalised NetVLAD vector`` without PCA (what the PCA is fitted on)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x, scenes=False, whiten=False).descriptor


def build(*, backbone: str = "mobilenet_v2", volume: int = 11, num_clusters: int = 64, pca_dim: int | None = None,
          classes: Sequence[str] | None = None, num_classes: int | None = None, init: str = "imagenet",
          input_size: int = 224, whitening: str = "code") -> nn.Module:
    """A fresh UnifiedNet: torchvision ImageNet weights from the local cache (``init="imagenet"``, the paper's
    starting point, §3.1) or random weights (``init="random"``, only when asked for).

    No PCA layer by default: the ``pca`` stage adds a fitted one (:func:`with_pca_dim`); an unfitted layer
    would announce a dimension the network cannot produce. ``net.provenance`` records ``init`` and no stage.
    """
    from baselines.unified import UnifiedNet
    from baselines.unified.checkpoint import Provenance

    if init not in INITS:
        raise ValueError(f"init must be one of {INITS}, got {init!r}")
    n = num_classes if num_classes is not None else (len(classes) if classes else 365)
    net = UnifiedNet(backbone, volume, num_clusters, pca_dim, n, None if classes is None else tuple(classes),
                     "IMAGENET1K_V1" if init == "imagenet" else None, whitening=whitening, input_size=input_size)
    net.provenance = Provenance(init)
    return net


def load(path: str | os.PathLike[str], *, expect_backbone: str | None = None) -> nn.Module:
    """A UnifiedNet from a checkpoint (``net.provenance`` read or inferred, see
    :func:`baselines.unified.checkpoint.checkpoint_provenance`); :class:`CheckpointError` when
    ``expect_backbone`` is given and differs."""
    from baselines.unified import load_checkpoint

    net = load_checkpoint(path)
    if expect_backbone is not None and net.config.backbone != expect_backbone:
        raise CheckpointError(f"checkpoint {str(path)!r} holds a {net.config.backbone} network (volume "
                              f"{net.config.volume}), but --backbone {expect_backbone} was asked for")
    return net


def provenance(net: nn.Module) -> Any:
    """The network's :class:`~baselines.unified.checkpoint.Provenance` (unknown weights, no stage, inferred,
    for a network that came neither from :func:`build` nor from a checkpoint)."""
    from baselines.unified.checkpoint import Provenance

    return getattr(net, "provenance", None) or Provenance(None, (), inferred=True)


def save(net: nn.Module, path: str | os.PathLike[str], *, meta: dict[str, Any] | None = None,
         stage: str | None = None) -> Path:
    """Write a unified checkpoint. With ``stage``, the record of what the network went through
    (:class:`~baselines.unified.checkpoint.Provenance`: weights, stages so far + ``stage``, init) goes into
    its meta, and ``net.provenance`` is *not* advanced (the caller's stage may save several times)."""
    from baselines.unified import save_checkpoint

    meta = dict(meta or {})
    if stage is not None:
        meta.update(provenance(net).then(stage).to_meta())
        meta["stage"] = stage
    return save_checkpoint(net, path, meta=meta)


def drop_pca(net: nn.Module, *, stage: str) -> nn.Module:
    """``net`` without its PCA-whitening layer, for a stage that changes the NetVLAD vector (the fit would be
    stale); the same ``net`` when it has none. Says so on stderr when a layer is dropped."""
    if getattr(net, "pca", None) is None:
        return net
    import sys

    print(f"note: the {stage} stage changes the NetVLAD vector; the checkpoint's PCA-whitening layer "
          f"({net.config.pca_dim}-d) no longer fits it and is dropped (run `placebench train pca` again)",
          file=sys.stderr, flush=True)
    out = with_pca_dim(net, None)
    out.provenance = provenance(net)
    out.checkpoint_meta = dict(getattr(net, "checkpoint_meta", {}) or {})
    return out


@torch.no_grad()
def sync_place_branch(net: nn.Module) -> None:
    """Copy Branch-1's blocks into Branch-2, so the place branch starts from the scene-trained weights (§1.3:
    "Branch-2 and NetVLAD are initialised from the Places365 checkpoint")."""
    blocks = list(net.scene_branch)[: len(net.place_branch)]
    for src, dst in zip(blocks, net.place_branch):
        dst.load_state_dict(src.state_dict())


def with_pca_dim(net: nn.Module, dim: int | None, whitening: str | None = None) -> nn.Module:
    """The same network with an (unfitted) PCA layer of ``dim`` outputs, or none for ``dim=None`` (all other
    weights copied; ``provenance`` carried over)."""
    from baselines.unified import UnifiedNet

    cfg = net.config.to_dict()
    cfg["pca_dim"] = None if dim is None else int(dim)
    if whitening is not None:
        cfg["whitening"] = whitening
    out = UnifiedNet(**cfg, weights=None)
    state = {k: v for k, v in net.state_dict().items() if not k.startswith("pca.")}
    missing, unexpected = out.load_state_dict(state, strict=False)
    if unexpected or any(not k.startswith("pca.") for k in missing):
        raise CheckpointError(f"cannot carry weights over to pca_dim={dim}: missing {missing[:5]}, "
                              f"unexpected {unexpected[:5]}")
    out.provenance = provenance(net)
    return out


def describe_config(net: nn.Module) -> dict[str, Any]:
    """The architecture fields a resumed run must share with the run it continues."""
    c = net.config
    return {"backbone": c.backbone, "volume": c.volume, "num_clusters": c.num_clusters,
            "num_classes": c.num_classes}
