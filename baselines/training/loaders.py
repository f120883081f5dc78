"""torch glue: preprocessing transforms and Datasets over placebench traverses.

Normalisation is ImageNet's (docs/algorithms.md section 1.3). Scene training uses ``RandomResizedCrop`` + flip and
validation ``Resize(s * 256 / 224)`` + ``CenterCrop(s)`` (§3.1); the description branch, clustering and PCA
feed the images at their own resolution (§1.3: full-resolution Pittsburgh), optionally resized.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset
from torchvision import transforms as T

from placebench import Traverse

MEAN = (0.485, 0.456, 0.406)
STD = (0.229, 0.224, 0.225)


def scene_train_transform(size: int) -> T.Compose:
    return T.Compose([T.RandomResizedCrop(size), T.RandomHorizontalFlip(), T.ToTensor(), T.Normalize(MEAN, STD)])


def scene_val_transform(size: int) -> T.Compose:
    return T.Compose([T.Resize(round(size * 256 / 224)), T.CenterCrop(size), T.ToTensor(), T.Normalize(MEAN, STD)])


def plain_transform(size: tuple[int, int] | None = None) -> T.Compose:
    """ToTensor + Normalize, after an exact resize to ``size = (H, W)`` when given."""
    steps = [T.Resize(tuple(size))] if size is not None else []
    return T.Compose([*steps, T.ToTensor(), T.Normalize(MEAN, STD)])


class ImageDataset(Dataset):
    """``(tensor, label)`` pairs from a traverse (``label`` = -1 without labels)."""

    def __init__(self, images: Traverse, transform: T.Compose, labels: np.ndarray | None = None) -> None:
        self.images, self.transform = images, transform
        self.labels = None if labels is None else np.asarray(labels, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.images)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, int]:
        img = Image.fromarray(self.images[int(i)])
        return self.transform(img), (-1 if self.labels is None else int(self.labels[i]))


def load_batch(images: Traverse, indices: Sequence[int], transform: T.Compose) -> torch.Tensor:
    """Stack ``transform(images[i])`` for ``indices`` into ``[B, 3, H, W]``."""
    return torch.stack([transform(Image.fromarray(images[int(i)])) for i in indices])


def resolve_device(device: str | torch.device | None) -> torch.device:
    """``"auto"``/``None`` -> CUDA when available, else CPU; anything else as given (checked)."""
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        from placebench.errors import PlacebenchError

        raise PlacebenchError(f"device {str(device)!r} requested but CUDA is not available on this machine")
    return dev
