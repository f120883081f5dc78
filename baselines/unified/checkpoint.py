"""One-file checkpoints of the unified network: the config and the state of every part (PCA included).

Format (``torch.save`` of a plain dict, loadable with ``weights_only=True``)::

    {"format": "placebench.unified", "format_version": 1,
     "config": UnifiedConfig.to_dict(),        # backbone, volume, K, dims, class names, input size, whitening
     "state_dict": UnifiedNet.state_dict(),    # base, both branches, scene head, NetVLAD, PCA (+ its fitted flag)
     "meta": {...}}                             # free-form provenance (training data, epochs, metrics)

:func:`save_checkpoint` writes atomically (temporary file + rename); :func:`load_checkpoint` rebuilds the
network from the config and loads the state strictly, so a round trip is exact. A missing file raises
:class:`~placebench.errors.WeightsNotFoundError`; anything else that does not fit raises
:class:`~placebench.errors.CheckpointError` naming the expected vs found keys and shapes.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import torch

from baselines.unified.net import UnifiedConfig, UnifiedNet
from placebench.atomic import atomic_path
from placebench.errors import CheckpointError, WeightsNotFoundError

__all__ = ["CHECKPOINT_FORMAT", "load_checkpoint", "model_fingerprint", "read_checkpoint", "save_checkpoint"]

CHECKPOINT_FORMAT = "placebench.unified"
FORMAT_VERSION = 1
_MAX_LISTED = 8


def save_checkpoint(net: UnifiedNet, path: str | os.PathLike[str], *, meta: dict[str, Any] | None = None) -> Path:
    """Write ``net`` (config + full state) to ``path`` atomically; returns the path."""
    path = Path(path)
    payload = {
        "format": CHECKPOINT_FORMAT,
        "format_version": FORMAT_VERSION,
        "config": net.config.to_dict(),
        "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        "meta": dict(meta or {}),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)
    return path


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The raw checkpoint dict, validated for format (not yet against a network)."""
    path = Path(path)
    if not path.is_file():
        raise WeightsNotFoundError(f"unified checkpoint {str(path)!r} does not exist; train one "
                                   "(placebench train ...) or pass weights='IMAGENET1K_V1' / 'random'")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # truncated zip, pickle of foreign objects, not a torch file at all
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(payload, dict):
        raise CheckpointError(f"{path}: expected a dict with keys format/config/state_dict, "
                              f"found a {type(payload).__name__}")
    expected = {"format", "format_version", "config", "state_dict"}
    if payload.get("format") != CHECKPOINT_FORMAT or not expected <= set(payload):
        raise CheckpointError(f"{path}: not a {CHECKPOINT_FORMAT} checkpoint: expected keys {sorted(expected)} "
                              f"with format={CHECKPOINT_FORMAT!r}; found keys {sorted(map(str, payload))[:20]}"
                              f" and format={payload.get('format')!r}")
    if payload["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"{path}: format_version {payload['format_version']!r}, this code reads "
                              f"{FORMAT_VERSION}")
    if not isinstance(payload["config"], dict) or not isinstance(payload["state_dict"], dict):
        raise CheckpointError(f"{path}: config and state_dict must be dicts")
    return payload


def _describe(items: list[str]) -> str:
    more = f" (+{len(items) - _MAX_LISTED} more)" if len(items) > _MAX_LISTED else ""
    return ", ".join(items[:_MAX_LISTED]) + more


def load_checkpoint(path: str | os.PathLike[str], *, map_location: str | torch.device = "cpu") -> UnifiedNet:
    """Rebuild the network a checkpoint describes and load its state exactly (strict keys and shapes)."""
    payload = read_checkpoint(path)
    try:
        config = UnifiedConfig.from_dict(dict(payload["config"]))
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(f"{path}: invalid config {payload['config']!r}: {exc}") from exc
    cfg = config.to_dict()
    net = UnifiedNet(**cfg, weights=None)
    expected = net.state_dict()
    found = payload["state_dict"]
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    shape_bad = [f"{k}: expected {list(expected[k].shape)}, found {list(found[k].shape)}"
                 for k in sorted(set(expected) & set(found))
                 if not isinstance(found[k], torch.Tensor) or found[k].shape != expected[k].shape]
    if missing or unexpected or shape_bad:
        parts = [f"{path}: checkpoint does not match UnifiedNet({config.backbone}, volume={config.volume}, "
                 f"num_clusters={config.num_clusters}, pca_dim={config.pca_dim})"]
        if missing:
            parts.append(f"missing keys: {_describe(missing)}")
        if unexpected:
            parts.append(f"unexpected keys: {_describe(unexpected)}")
        if shape_bad:
            parts.append(f"shape mismatches: {_describe(shape_bad)}")
        raise CheckpointError("; ".join(parts))
    net.load_state_dict(found, strict=True)
    net.weights = f"checkpoint:{Path(path).name}"
    net.checkpoint_meta = dict(payload.get("meta") or {})
    return net.to(map_location)


def model_fingerprint(net: UnifiedNet) -> str:
    """A hex digest of the config and every tensor of the state (changes when any weight changes)."""
    h = hashlib.sha256()
    h.update(repr(sorted(net.config.to_dict().items())).encode())
    for key, value in sorted(net.state_dict().items()):
        t = value.detach().cpu().contiguous()
        h.update(f"{key}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.float().numpy().tobytes())
    return h.hexdigest()[:16]
