"""How ``unified`` frames become network input (docs/algorithms.md, preprocessing): the geometric half on uint8
(PIL bilinear resize, centre crop) per frame, then one ToTensor + ImageNet Normalize pass over the batch."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from PIL import Image
from torchvision.transforms import InterpolationMode
from torchvision.transforms import functional as TF

from placebench.errors import LocalizerError

__all__ = ["IMAGENET_MEAN", "IMAGENET_STD", "PREPROCESS_MODES", "check_preprocess", "crop_frame", "full_frame",
           "normalize_batch", "preprocess", "preprocess_batch", "preprocess_full"]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def _rgb_uint8(image: np.ndarray) -> np.ndarray:
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3 or arr.dtype != np.uint8:
        raise LocalizerError(f"unified: an image must be an RGB uint8 array H x W x 3, got shape {arr.shape} "
                             f"dtype {arr.dtype}")
    return arr


def crop_frame(image: np.ndarray, size: int = 224) -> np.ndarray:
    """The geometric half of :func:`preprocess`: ``Resize(size)`` of the smaller edge (PIL bilinear, aspect
    kept) and ``CenterCrop(size)``, still RGB uint8 (``size x size x 3``)."""
    img = TF.resize(Image.fromarray(_rgb_uint8(image)), int(size), interpolation=InterpolationMode.BILINEAR)
    return np.asarray(TF.center_crop(img, [int(size), int(size)]))


def full_frame(image: np.ndarray, resize: Sequence[int] | None = None) -> np.ndarray:
    """The geometric half of :func:`preprocess_full`: the frame, exactly resized to ``resize = (H, W)`` (PIL
    bilinear) when given, still RGB uint8."""
    arr = _rgb_uint8(image)
    if resize is None:
        return arr
    img = TF.resize(Image.fromarray(arr), [int(resize[0]), int(resize[1])], interpolation=InterpolationMode.BILINEAR)
    return np.asarray(img)


def normalize_batch(frames: np.ndarray) -> torch.Tensor:
    """``ToTensor`` + ImageNet ``Normalize`` of a batch of RGB uint8 frames ``B x H x W x 3`` in one pass (on
    torch's threads): ``(x / 255 - mean_c) / std_c`` in float32, ``B x 3 x H x W``. Element for element the same
    operations as torchvision's ``to_tensor`` then ``normalize`` of each frame, so the same bits, at a fraction
    of the cost of two passes per frame (measured at 224: 0.29 ms a frame for those two on one thread)."""
    arr = np.ascontiguousarray(frames)
    if not arr.flags.writeable:  # a PIL image's array view: torch wants memory it could write
        arr = arr.copy()
    x = torch.from_numpy(arr).permute(0, 3, 1, 2).contiguous().to(torch.float32).div(255)
    mean = torch.as_tensor(IMAGENET_MEAN, dtype=torch.float32).view(1, 3, 1, 1)
    std = torch.as_tensor(IMAGENET_STD, dtype=torch.float32).view(1, 3, 1, 1)
    return x.sub_(mean).div_(std)


def preprocess(image: np.ndarray, size: int = 224) -> torch.Tensor:
    """The crop preprocessing: ``Resize(size)`` of the smaller edge (PIL bilinear, aspect kept),
    ``CenterCrop(size)``, ``ToTensor``, ImageNet ``Normalize``.
    ``image``: RGB uint8 ``H x W x 3``; returns ``[3, size, size]``."""
    return normalize_batch(crop_frame(image, size)[None])[0]


#: the preprocessings a network may be run with (docs/algorithms.md, preprocessing): ``crop`` = Resize + CenterCrop to
#: ``input_size`` (West Lake, Gardens Point); ``full`` = the image as given, ToTensor + Normalize only (optionally
#: an exact resize to ``resize = (H, W)``): Pittsburgh, where training, clusters and PCA see full frames
PREPROCESS_MODES = ("crop", "full")


def preprocess_full(image: np.ndarray, resize: Sequence[int] | None = None) -> torch.Tensor:
    """The full-frame preprocessing (Pittsburgh): ``ToTensor`` + ImageNet ``Normalize`` of the whole frame,
    after an exact ``Resize((H, W))`` (PIL bilinear) when ``resize`` is given. ``image``: RGB uint8 ``H x W x 3``."""
    return normalize_batch(full_frame(image, resize)[None])[0]


def check_preprocess(mode: str, resize: Sequence[int] | None) -> tuple[str, tuple[int, int] | None]:
    """``(mode, (H, W) or None)``, checked: a mode of :data:`PREPROCESS_MODES`; ``resize`` only with ``"full"``."""
    if mode not in PREPROCESS_MODES:
        raise LocalizerError(f"unified: preprocess must be one of {PREPROCESS_MODES}, got {mode!r}")
    if resize is None:
        return mode, None
    if mode != "full":
        raise LocalizerError(f"unified: resize={resize!r} applies to preprocess='full' only (the crop "
                             "is input_size)")
    try:
        h, w = (int(v) for v in resize)
    except (TypeError, ValueError):
        raise LocalizerError(f"unified: resize must be (H, W), got {resize!r}") from None
    if min(h, w) < 16:
        raise LocalizerError(f"unified: resize must be at least 16 x 16, got {resize!r}")
    return mode, (h, w)


def preprocess_batch(images: Sequence[np.ndarray], mode: str, input_size: int,
                     resize: tuple[int, int] | None) -> torch.Tensor:
    """Frames as the network sees them, ``B x 3 x H x W``: each cropped (``"crop"``: to ``input_size``) or resized
    (``"full"``: to ``resize`` when given) as uint8, then normalised together (:func:`normalize_batch`)."""
    if mode == "full":
        frames = [full_frame(image, resize) for image in images]
    else:
        frames = [crop_frame(image, input_size) for image in images]
    shapes = {f.shape[:2] for f in frames}
    if len(shapes) > 1:
        raise LocalizerError(f"unified: preprocess='full' needs equally sized images, got {sorted(shapes)}; "
                             "pass resize=(H, W)")
    return normalize_batch(np.stack(frames))
