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

**What a checkpoint is** (:class:`Provenance`: ``meta["weights"]``, ``meta["stages"]``, ``meta["init"]``): the
training stages record the weights the fresh network was built from (``imagenet`` or ``random``) and every
stage the network went through, in order (``scene``, ``clusters``, ``netvlad``, ``pca``); ``init`` is what the
description branch started from: ``places`` once the scene stage ran (Table 6's MbV2), else the weights
(``imagenet``: MbV2*). ``placebench reproduce`` labels its rows from this record, never from the
architecture alone. Checkpoints written before the record existed are *inferred* from what they hold
(:func:`checkpoint_provenance`, ``inferred=True``; ``init`` is ``None`` when nothing in the file tells).

**No unfitted PCA.** A PCA-whitening layer that was never fitted holds no information (older versions of
the training stages wrote one from ``scene`` on, announced as 2560-d, and the first forward failed): such a
layer is dropped when the checkpoint loads, so the network is the NetVLAD network it is (``pca_dim=None``,
K x D dimensions), and :func:`save_checkpoint` refuses to write one.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from baselines.unified.net import UnifiedConfig, UnifiedNet
from placebench.atomic import atomic_path
from placebench.errors import CheckpointError, WeightsNotFoundError

__all__ = ["CHECKPOINT_FORMAT", "INITS", "STAGES", "WEIGHTS", "CheckpointInfo", "Provenance", "checkpoint_provenance",
           "describe_checkpoint", "load_checkpoint", "model_fingerprint", "read_checkpoint", "save_checkpoint"]

CHECKPOINT_FORMAT = "placebench.unified"
FORMAT_VERSION = 1
_MAX_LISTED = 8

#: the training stages, in the recipe's order (ALGORITHMS 3.1, 2, 3.2, 4)
STAGES = ("scene", "clusters", "netvlad", "pca")
#: what a fresh network is built from
WEIGHTS = ("imagenet", "random")
#: what the description branch starts from: the scene-trained network, ImageNet weights, random weights
INITS = ("places", "imagenet", "random")
_PCA_FITTED_KEY = "pca.fitted"


@dataclass(frozen=True)
class Provenance:
    """What a checkpoint went through: ``weights`` (``imagenet``/``random``, ``None`` if unknown) and the
    ``stages`` in order; ``inferred`` when read from a checkpoint that predates the record."""

    weights: str | None
    stages: tuple[str, ...] = ()
    inferred: bool = False

    @property
    def init(self) -> str | None:
        """``places`` after the scene stage (the paper's MbV2), else the weights (``imagenet``: MbV2*)."""
        return "places" if "scene" in self.stages else self.weights

    @property
    def whitened(self) -> bool:
        """The last stage fitted the PCA-whitening layer (the descriptor is the PCA's output)."""
        return bool(self.stages) and self.stages[-1] == "pca"

    def then(self, stage: str) -> Provenance:
        """The record after ``stage`` ran; any stage but ``pca`` changes the NetVLAD vector, so it drops an
        earlier ``pca`` (the training stages drop the stale layer too)."""
        if stage not in STAGES:
            raise CheckpointError(f"unknown training stage {stage!r}; known: {', '.join(STAGES)}")
        kept = self.stages if stage == "pca" else tuple(s for s in self.stages if s != "pca")
        return Provenance(self.weights, (*kept, stage), self.inferred)

    def to_meta(self) -> dict[str, Any]:
        """The checkpoint ``meta`` entries of the record."""
        out: dict[str, Any] = {"weights": self.weights, "stages": list(self.stages), "init": self.init}
        if self.inferred:
            out["provenance_inferred"] = True
        return out

    def describe(self) -> str:
        """e.g. ``"init=places, stages=scene>clusters>netvlad>pca"`` (``inferred`` said so)."""
        text = f"init={self.init or 'unknown'}, stages={'>'.join(self.stages) or 'none'}"
        return text + (" (inferred: the checkpoint predates the record)" if self.inferred else "")


def checkpoint_provenance(meta: Mapping[str, Any] | None, *, pca_fitted: bool, path: str = "checkpoint",
                          ) -> Provenance:
    """The :class:`Provenance` recorded in ``meta``, or inferred for a checkpoint without the record.

    Recorded (``meta["stages"]``): checked (known stages and weights; ``pca`` last exactly when the layer is
    fitted; a stated ``init`` consistent with them), else :class:`CheckpointError` naming the field.
    Inferred (older checkpoints): ``scene`` when ``meta["stage"] == "scene"`` or the scene stage's
    ``val_top1`` was carried along, ``clusters`` when ``meta["clusters"]`` exists, ``netvlad`` when
    ``meta["stage"]`` is ``netvlad`` (or ``pca`` with triplet training's Recall@K carried along), ``pca`` when
    the layer is fitted; the weights from ``meta["init"]`` (``imagenet``/``random``) when given, else unknown.
    """
    meta = dict(meta or {})
    if "stages" in meta:
        recorded, weights = meta["stages"], meta.get("weights")
        if not isinstance(recorded, (list, tuple)) or any(s not in STAGES for s in recorded):
            raise CheckpointError(f"{path}: meta['stages'] must list stages from {STAGES}, got {recorded!r}")
        if weights is not None and weights not in WEIGHTS:
            raise CheckpointError(f"{path}: meta['weights'] must be one of {WEIGHTS} or null, got {weights!r}")
        prov = Provenance(weights, tuple(recorded), bool(meta.get("provenance_inferred", False)))
        if prov.whitened != bool(pca_fitted):
            raise CheckpointError(f"{path}: meta['stages'] = {list(recorded)} but the PCA-whitening layer is "
                                  f"{'fitted' if pca_fitted else 'absent or unfitted'}; the record does not "
                                  "describe this network")
        if "init" in meta and meta["init"] != prov.init:
            raise CheckpointError(f"{path}: meta['init'] = {meta['init']!r} contradicts stages {list(recorded)} "
                                  f"and weights {weights!r} (expected {prov.init!r})")
        return prov
    stage = meta.get("stage")
    stages: list[str] = []
    if stage == "scene" or "val_top1" in meta:
        stages.append("scene")
    if "clusters" in meta or stage == "clusters":
        stages.append("clusters")
    if stage == "netvlad" or (stage == "pca" and any(str(k).startswith("recall_at_") for k in meta)):
        stages.append("netvlad")
    if pca_fitted:
        stages.append("pca")
    weights = meta.get("init") if meta.get("init") in WEIGHTS else None
    return Provenance(weights, tuple(stages), inferred=True)


@dataclass(frozen=True)
class CheckpointInfo:
    """What :func:`describe_checkpoint` reads from a file without building the network."""

    path: str
    config: dict[str, Any]
    meta: dict[str, Any]
    provenance: Provenance
    pca_fitted: bool

    @property
    def netvlad_dim(self) -> int:
        return UnifiedConfig.from_dict({**self.config, "pca_dim": None}).netvlad_dim

    @property
    def descriptor_dim(self) -> int:
        """The dimension the network outputs: the PCA's when fitted, else K x D (NetVLAD)."""
        return int(self.config["pca_dim"]) if self.pca_fitted and self.config.get("pca_dim") else self.netvlad_dim


def _pca_fitted(state: Mapping[str, Any]) -> bool:
    flag = state.get(_PCA_FITTED_KEY)
    return bool(flag.item()) if isinstance(flag, torch.Tensor) and flag.numel() == 1 else False


def describe_checkpoint(path: str | os.PathLike[str]) -> CheckpointInfo:
    """Config, meta and :class:`Provenance` of a checkpoint file (errors as :func:`read_checkpoint`)."""
    payload = read_checkpoint(path)
    try:
        UnifiedConfig.from_dict(dict(payload["config"]))
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(f"{path}: invalid config {payload['config']!r}: {exc}") from exc
    fitted = _pca_fitted(payload["state_dict"])
    meta = dict(payload.get("meta") or {})
    return CheckpointInfo(str(path), dict(payload["config"]), meta,
                          checkpoint_provenance(meta, pca_fitted=fitted, path=str(path)), fitted)


def save_checkpoint(net: UnifiedNet, path: str | os.PathLike[str], *, meta: dict[str, Any] | None = None) -> Path:
    """Write ``net`` (config + full state) to ``path`` atomically; returns the path."""
    path = Path(path)
    if net.pca is not None and not net.pca.is_fitted:
        raise CheckpointError(f"{path}: refusing to save a network with an unfitted PCA-whitening layer "
                              f"({net.config.netvlad_dim} -> {net.config.pca_dim}); fit it (placebench train pca) "
                              "or build the network with pca_dim=None")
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
    from baselines.torch_files import load_torch_file

    payload = load_torch_file(path, what="unified checkpoint")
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
    found = dict(payload["state_dict"])
    fitted = _pca_fitted(found)
    if cfg["pca_dim"] is not None and not fitted and _PCA_FITTED_KEY in found:
        # an unfitted PCA layer holds nothing: the network is the NetVLAD network (module docstring)
        cfg["pca_dim"] = None
        found = {k: v for k, v in found.items() if not k.startswith("pca.")}
        config = UnifiedConfig.from_dict(dict(cfg))
    net = UnifiedNet(**cfg, weights=None)
    expected = net.state_dict()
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
    net.provenance = checkpoint_provenance(net.checkpoint_meta, pca_fitted=fitted, path=str(path))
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
