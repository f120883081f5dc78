"""The check every pixel-based baseline makes of an image before reading it (a query or a database image).

numpy and Pillow accept far more than a localizer can use: an ``H x W x 4`` (RGBA) frame would be averaged
with its alpha channel, a complex or object array fails deep inside numpy, NaN pixels turn the descriptor
into NaN and an empty frame is resized into zeros. :func:`check_image` refuses all of these up front with
a :class:`~placebench.errors.LocalizerInputError` naming the localizer, the image and what is expected.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from placebench.errors import LocalizerInputError

__all__ = ["check_image"]

_EXPECTED = "an H x W x 3 (RGB), H x W x 1 or H x W (grey) array of real numbers (uint8 0..255)"


def check_image(image: Any, who: str, what: str = "image") -> np.ndarray:
    """``np.asarray(image)`` when it is ``H x W``, ``H x W x 1`` or ``H x W x 3`` with ``H, W >= 1``, of an
    integer or float dtype (not bool, complex, strings or objects) and, for floats, finite everywhere
    (also once in float32, the precision the descriptors use); else :class:`LocalizerInputError`
    ``"WHO: WHAT is ...; expected ..."``."""
    try:
        arr = np.asarray(image)
    except (TypeError, ValueError) as exc:  # a ragged nested list
        raise LocalizerInputError(f"{who}: {what} is not an array ({exc}); expected {_EXPECTED}") from None
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] not in (1, 3)):
        hint = " (drop the alpha channel: image[..., :3])" if arr.ndim == 3 and arr.shape[2] == 4 else ""
        raise LocalizerInputError(f"{who}: {what} has shape {arr.shape}{hint}; expected {_EXPECTED}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise LocalizerInputError(f"{who}: {what} is empty (shape {arr.shape}); expected {_EXPECTED}")
    if arr.dtype.kind not in "uif":
        raise LocalizerInputError(f"{who}: {what} has dtype {arr.dtype}; expected {_EXPECTED}")
    if arr.dtype.kind == "f":
        finite = np.isfinite(arr) & (np.abs(arr) <= np.finfo(np.float32).max)
        if not finite.all():
            y, x = (int(v) for v in np.argwhere(~finite)[0][:2])
            raise LocalizerInputError(f"{who}: {what} has a NaN, infinite or float32-overflowing pixel (first at "
                                      f"row {y}, column {x}: {arr[y, x].tolist()}); expected finite pixel values")
    return arr
