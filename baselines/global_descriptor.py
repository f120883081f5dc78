"""Global-descriptor methods on the descriptor pipeline: one ImageNet CNN descriptor per image (``alexnet-fc6``,
``gem-lite0``).

:class:`GlobalDescriptorLocalizer` is the method half those two share; the pipeline
(:class:`baselines.descriptor_localizer.DescriptorLocalizer`) does the rest. Its preprocessing is
:func:`to_network_input` (smaller-edge resize, centre crop, mean/std); a subclass implements :meth:`describe`
(a batch tensor -> ``[B, D]``, any scale), which the pipeline runs under ``precision`` and L2-normalises. So the
cosine similarity to database image ``j`` is ``c_j = <q, d_j>``, and each query is answered

- by **single-image nearest neighbour** (the default): the match is ``argmax_j c_j`` (first index on ties), the
  confidence that best cosine (docs/algorithms.md, off-the-shelf CNN baselines); or
- by **online cone sequence matching** (``sequence=True``): the top ``top_k`` hits get ``1 / ||q - d_x||``
  (``||q - d_x||^2 = 2 - 2 c_x``) and feed the shared cone matcher (:mod:`baselines.decision`), which counts
  each frame's top ``cone_hits`` hits (default 1).

Weights are never downloaded: :func:`find_checkpoint` looks in the local torch hub cache and otherwise
raises :class:`~placebench.errors.WeightsNotFoundError` saying how to get the file.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from baselines.descriptor_localizer import DescriptorLocalizer
from placebench.arguments import check_int
from placebench.errors import InvalidActionError, WeightsNotFoundError

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)


def to_network_input(images: Sequence[np.ndarray], *, resize: int | None = 224, crop: int | None = 224,
                     mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD) -> torch.Tensor:
    """RGB uint8 frames -> a normalised float batch ``[B, 3, H, W]`` (docs/algorithms.md, preprocessing).

    Each frame is resized so that its *smaller* edge is ``resize`` (bilinear, antialiased, aspect kept),
    centre-cropped to ``crop x crop``, scaled to [0, 1] and normalised with ``mean``/``std``. ``None``
    skips the resize or the crop (all frames must then share a size).
    """
    from torchvision.transforms.v2 import functional as tvf

    out = []
    for img in images:
        arr = np.asarray(img)
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise InvalidActionError(f"expected an RGB frame of shape H x W x 3, got {arr.shape}")
        t = torch.from_numpy(np.array(arr, dtype=np.uint8, copy=True)).permute(2, 0, 1).float().div_(255.0)
        if resize is not None:
            t = tvf.resize(t, [int(resize)], interpolation=tvf.InterpolationMode.BILINEAR, antialias=True)
        if crop is not None:
            t = tvf.center_crop(t, [int(crop), int(crop)])
        out.append(t)
    batch = torch.stack(out)
    m = torch.tensor(mean, dtype=batch.dtype).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=batch.dtype).view(1, 3, 1, 1)
    return (batch - m) / s


def find_checkpoint(filename: str, *, what: str, how_to_get: str) -> Path:
    """The path of ``filename`` in the local torch hub cache (``$TORCH_HOME/hub/checkpoints``).

    Raises :class:`WeightsNotFoundError` naming the directory searched and ``how_to_get`` when it is absent.
    """
    directory = Path(torch.hub.get_dir()) / "checkpoints"
    path = directory / filename
    if not path.is_file():
        raise WeightsNotFoundError(
            f"{what}: weights file {filename!r} not found in {str(directory)!r} (the torch hub cache; set "
            f"TORCH_HOME to move it). {how_to_get} Or pass weights=PATH, or random_init=True for an "
            f"untrained network (only meaningful for tests).")
    return path


def load_state_dict(path: str | os.PathLike[str], *, what: str) -> dict[str, torch.Tensor]:
    """``torch.load`` a state dict on the CPU (``weights_only``), with a clear error for a missing file."""
    p = Path(path)
    if not p.is_file():
        raise WeightsNotFoundError(f"{what}: weights file {str(p)!r} does not exist")
    from baselines.torch_files import load_torch_file

    state = load_torch_file(p, what=f"{what}: weights file")
    if isinstance(state, Mapping) and "state_dict" in state and isinstance(state["state_dict"], Mapping):
        state = state["state_dict"]
    return dict(state)


class GlobalDescriptorLocalizer(DescriptorLocalizer):
    """Base of the global-descriptor methods: subclasses implement :meth:`describe` (``[B, 3, H, W]`` normalised
    images -> ``[B, D]``) and may set ``net`` (an ``nn.Module``: its weights' digest keys the cache),
    ``mean``/``std`` and :meth:`network_config`.

    Args:
        resize, crop: preprocessing (:func:`to_network_input`); ``None`` keeps the frame size.
        **options: the pipeline's (:class:`~baselines.descriptor_localizer.DescriptorLocalizer`): ``batch_size``,
            ``device``, ``ranking_k``, ``index``/``index_params`` (default ``None``: an exact cosine scan),
            ``sequence`` (default off) with ``top_k``, ``n_q``, ``v_min``, ``v_max``, ``window``, ``mu``,
            ``cone_hits`` (default 1: the cone counts each frame's top hit; ``None``: all ``top_k``),
            ``cache`` (default off) and ``cache_dir``, ``precision``, ``threads``, ``progress``.
    """

    mean: Sequence[float] = IMAGENET_MEAN
    std: Sequence[float] = IMAGENET_STD
    l2_normalize: ClassVar[bool] = True

    def __init__(self, *, resize: int | None = 224, crop: int | None = 224, **options: Any) -> None:
        super().__init__(**options)
        self.resize = None if resize is None else check_int(resize, "resize", minimum=1, who=self.name)
        self.crop = None if crop is None else check_int(crop, "crop", minimum=1, who=self.name)

    def network_config(self) -> dict[str, Any]:
        """The subclass's own parameters for :meth:`config`."""
        return {}

    def preprocess(self, images: Sequence[np.ndarray]) -> torch.Tensor:
        return to_network_input(images, resize=self.resize, crop=self.crop, mean=self.mean, std=self.std)

    def descriptor_key(self) -> dict[str, Any]:
        from baselines.descriptor_cache import module_digest

        net = getattr(self, "net", None)
        return {"network": self.network_config(), "resize": self.resize, "crop": self.crop, "mean": list(self.mean),
                "std": list(self.std), "weights": module_digest(net) if isinstance(net, torch.nn.Module) else None}

    def config(self) -> dict[str, Any]:
        cfg: dict[str, Any] = {**self.network_config(), "resize": self.resize, "crop": self.crop,
                               "ranking_k": self.decision.ranking_k, "sequence": self.decision.sequence,
                               "precision": self.precision}
        if self.index is not None:
            cfg.update(index=self.index, index_params=self.index_params)
        return {**cfg, **self.decision.config()}
