"""The paper's unified localizer: UnifiedNet (BaseNet + scene branch + NetVLAD place branch), PCA-whitening,
checkpoints, and the ``unified`` localizer (retrieval + online cone sequence matching).

Names are imported lazily (``from baselines.unified import UnifiedNet`` loads only what it needs).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "NetVLAD": "baselines.unified.netvlad",
    "kmeans_centroids": "baselines.unified.netvlad",
    "sample_local_features": "baselines.unified.netvlad",
    "PCAWhitening": "baselines.unified.pca",
    "whitening_matrix": "baselines.unified.pca",
    "BACKBONES": "baselines.unified.net",
    "UnifiedConfig": "baselines.unified.net",
    "UnifiedNet": "baselines.unified.net",
    "UnifiedOutput": "baselines.unified.net",
    "load_cached_state_dict": "baselines.unified.weights",
    "cached_weights_path": "baselines.unified.weights",
    "find_torchvision_weights": "baselines.unified.weights",
    "save_checkpoint": "baselines.unified.checkpoint",
    "load_checkpoint": "baselines.unified.checkpoint",
    "model_fingerprint": "baselines.unified.checkpoint",
    "UnifiedLocalizer": "baselines.unified.localizer",
    "preprocess": "baselines.unified.localizer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'baselines.unified' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
