"""``hog``: VPR-Bench's HOG technique, one whole-image OpenCV HOG descriptor and cosine similarity.

After VPR-Bench (Zaffar et al., "VPR-Bench: An open-source visual place recognition evaluation framework
with quantifiable viewpoint and appearance change", IJCV 2021; its ``VPR_Techniques/HOG_VPR.py``), in our
own code:

1. **Preprocess.** The frame as decoded (3 channels; a grey frame stays 1 channel) is resized to 512 x 512
   with ``cv2.resize`` (bilinear, OpenCV's default ``INTER_LINEAR``).
2. **Descriptor.** ``cv2.HOGDescriptor(winSize=(512, 512), blockSize=(16, 16), blockStride=(8, 8),
   cellSize=(16, 16), nbins=9)`` with OpenCV's defaults otherwise (unsigned gradients, L2-Hys block
   normalisation at 0.2, no gamma correction, OpenCV's default Gaussian block weighting ``winSigma=-1``);
   on a colour image OpenCV takes, per pixel, the gradient of the channel with the largest
   magnitude, so RGB (placebench's frames) and BGR (VPR-Bench's ``cv2.imread``) give the same descriptor.
   The block is one 16 x 16 cell, so the descriptor is 63 x 63 blocks x 9 bins = 35,721 values.
3. **Score.** ``score[j] = <q, d_j> / (||q|| ||d_j||)``, the cosine similarity (HOG values are >= 0, so it
   lies in [0, 1]); the answer is the best score, the ranking the next best (:mod:`baselines.classics.base`).

**Quirks kept from the reference:** the 512 x 512 resize whatever the aspect ratio (the frame is stretched);
a block of one cell (each 16 x 16 block is L2-Hys-normalised on its own 9 bins; blocks start every 8 pixels,
so neighbours overlap by half); the colour frame handed to HOG as it is (no grey conversion).

**Differences:** the descriptors are normalised once at build (unit rows) and the database is scored with
one float32 matrix-vector product instead of a float64 dot per image (scores agree to about 1e-6); a frame
whose descriptor is all zero (a flat image) has cosine 0 with everything instead of the reference's 0/0 = NaN.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from baselines.classics.base import ClassicLocalizer

__all__ = ["HOG_PARAMS", "HOGLocalizer", "hog_descriptor"]

#: VPR-Bench's HOG parameters: window, block, block stride, cell (pixels, width x height), bins
HOG_PARAMS: dict[str, Any] = {"win_size": (512, 512), "block_size": (16, 16), "block_stride": (8, 8),
                              "cell_size": (16, 16), "nbins": 9}


def _hog() -> cv2.HOGDescriptor:
    p = HOG_PARAMS
    return cv2.HOGDescriptor(p["win_size"], p["block_size"], p["block_stride"], p["cell_size"], p["nbins"])


def hog_descriptor(image: np.ndarray, hog: cv2.HOGDescriptor | None = None) -> np.ndarray:
    """OpenCV's HOG of a 512 x 512 uint8 image as a flat float32 vector (35,721 values)."""
    return np.asarray((hog or _hog()).compute(image), dtype=np.float32).ravel()


def _unit(v: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(v.astype(np.float64)))
    return (v / norm).astype(np.float32) if norm > 0 else np.zeros_like(v, dtype=np.float32)


class HOGLocalizer(ClassicLocalizer):
    """VPR-Bench's HOG (module docstring). Arguments: those of :class:`baselines.classics.base.ClassicLocalizer`
    (``ranking_k``, ``sequence``, ``top_k``, ``n_q``, ``v_min``, ``v_max``, ``window``, ``mu``, ``cache``,
    ``cache_dir``)."""

    name: ClassVar[str] = "hog"
    version: ClassVar[str] = "1"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._hog = _hog()

    def preprocess(self, image: np.ndarray) -> np.ndarray:
        return cv2.resize(image, HOG_PARAMS["win_size"])

    def describe_query(self, image: np.ndarray) -> np.ndarray:
        return _unit(hog_descriptor(image, self._hog))

    def describe_database(self, image: np.ndarray) -> np.ndarray:
        return _unit(hog_descriptor(image, self._hog))

    def scores(self, database: np.ndarray, query: np.ndarray) -> np.ndarray:
        return (database @ query).astype(np.float64)

    def descriptor_config(self) -> dict[str, Any]:
        """HOG's parameters and the OpenCV version that computes it (the cache key: another OpenCV may
        round differently)."""
        return {**{key: list(v) if isinstance(v, tuple) else v for key, v in HOG_PARAMS.items()},
                "opencv": cv2.__version__}

    def __getstate__(self) -> dict[str, Any]:  # cv2.HOGDescriptor does not pickle (vector envs deep-copy)
        state = dict(self.__dict__)
        state.pop("_hog", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._hog = _hog()
