"""UnifiedNet's forward in a precision: fp32 as is; bf16 with its own boundaries.

bf16 runs BaseNet (but its stem, :data:`BF16_FP32_STEM` modules), Branch-2 and Branch-1 in bfloat16 and NetVLAD
and PCA in float32: NetVLAD sums residuals ``x - c_k`` of nearly equal unit vectors and intra-normalises
clusters of little mass, which amplifies rounding errors. Call under ``inference_mode``.
"""

from __future__ import annotations

from typing import Any

import torch

from baselines.precision import autocast, prepare_input
from baselines.unified.net import UnifiedNet, UnifiedOutput

__all__ = ["BF16_FP32_STEM", "forward", "place_features"]

#: BaseNet modules that stay in float32 under ``precision="bf16"`` (the stem and the first inverted residual
#: block: with them in bfloat16 the ImageNet network's descriptors had cosine 0.967 to fp32's, with them in
#: float32 0.998; measured on 16 synthetic frames at 224, 64 clusters)
BF16_FP32_STEM = 2


def _bf16_base(net: UnifiedNet, x: torch.Tensor, device_type: str) -> torch.Tensor:
    """BaseNet with its first :data:`BF16_FP32_STEM` modules in float32 and the rest in bfloat16."""
    base = net.base
    head = base[:BF16_FP32_STEM] if isinstance(base, torch.nn.Sequential) else None
    h = head(x) if head is not None else x
    with autocast("bf16", device_type):
        rest = base[BF16_FP32_STEM:] if head is not None else base
        return rest(prepare_input(h, "bf16"))


def forward(net: UnifiedNet, x: torch.Tensor, *, precision: str, device_type: str, scenes: bool) -> Any:
    """``net(x, scenes=scenes)`` in ``precision``: a :class:`UnifiedOutput` (float32 descriptor)."""
    if precision == "fp32":
        return net(x, scenes=scenes)
    features = _bf16_base(net, x, device_type)
    with autocast(precision, device_type):
        local = net.place_branch(features)
        logits = net.classify_features(features).float() if scenes else None
    descriptor = net.netvlad(local.float())
    if net.pca is not None:
        descriptor = net.pca(descriptor)
    return UnifiedOutput(logits, descriptor)


def place_features(net: UnifiedNet, x: torch.Tensor, *, precision: str, device_type: str) -> torch.Tensor:
    """Branch-2 local features of a batch (the cluster fit's input), in ``precision``."""
    if precision == "fp32":
        return net.place_features(x)
    features = _bf16_base(net, x, device_type)
    with autocast(precision, device_type):
        return net.place_branch(features).float()
