"""``cohog``: CoHOG (Zaffar et al., "CoHOG: A Light-Weight, Compute-Efficient, and Training-Free Visual Place
Recognition Technique for Changing Environments", IEEE RA-L 2020), as VPR-Bench's ``CoHOG_Python`` computes it.

The steps, restated in our own words from the reference implementation (VPR-Bench,
``VPR_Techniques/CoHOG_Python``: ``CoHOG.py`` and its Cython HOG ``Hog_feature/hog.pyx``):

1. **Preprocess.** Grey (``cv2.cvtColor(..., RGB2GRAY)``: ITU-R 601 luma), resized to 512 x 512 with
   ``cv2.resize`` (bilinear).
2. **HOG cells.** ``g = sqrt(I / max(I)) * 255`` (float64); Sobel 5 x 5 derivatives ``gx``, ``gy``
   (``cv2.Sobel``, float64, OpenCV's reflected border); magnitude ``m = |0.5 gx + 0.5 gy|``
   (``cv2.addWeighted``); angle ``a = cv2.phase(gx, gy)`` in degrees, [0, 360). Each pixel votes into the
   two nearest of 8 bins of 45 degrees: ``k = trunc(a / 45)``, ``r = a mod 45``, bin ``k`` gets
   ``m (1 - r / 45)`` and bin ``(k + 1) mod 8`` gets ``m r / 45``, over 32 x 32 cells of 16 x 16 pixels.
3. **Regions.** Every 2 x 2 block of cells at a one-cell stride (31 x 31 = 961 regions, row-major) is the
   concatenation of cells ``(i, j), (i, j+1), (i+1, j), (i+1, j+1)`` (8 bins each, 32 values), divided by
   its L2 norm when that is not 0; stored as float32.
4. **Region goodness** (the query only). The grey 512 x 512 image resized to 100 x 100 (bilinear), its local
   entropy (``skimage.filters.rank.entropy``, disk of radius 5, in bits) resized back to 512 x 512
   (bilinear); region ``(a, b)`` is good when ``sum(E[16a : 16a+32, 16b : 16b+32]) / 8192 >= 0.4``.
5. **Score.** ``score[j] = (1 / G) sum_{good query regions r} max_{regions s of database image j} <q_r, d_s>``
   over the ``G`` good regions; the answer is the best score, the ranking the next best
   (:mod:`baselines.classics.base`).

**Quirks of the reference, kept on purpose:**

- the magnitude is ``|gx + gy| / 2`` (``addWeighted`` with 0.5 and 0.5, then ``abs``), not
  ``sqrt(gx^2 + gy^2)``: a gradient along the anti-diagonal has magnitude 0;
- the gamma step divides by the image's own maximum, so the descriptor ignores the frame's overall
  brightness, and it runs on the resized grey image (the entropy map does not: it reads the grey image
  before the gamma step);
- orientations are signed, 8 bins over 360 degrees, and the bin weights are computed in single precision
  (the Cython code's ``float`` locals: ``k``, ``r``, ``r / 45`` and the two votes in float32, the votes summed
  into float64 cells in pixel order); an angle that rounds to exactly 360 in float32 goes wholly to bin 7
  (``k == 8`` gives bins 7 and 0 with ``r = 0``), not to bin 0;
- the cells are 16 x 16 pixels from the top-left corner and a region is 2 x 2 cells at a one-cell stride,
  normalised alone (plain L2, no clipping);
- the entropy "mean" divides the 32 x 32-pixel sum by 8192 = 8 x 1024: the mean entropy over 8 bits, so
  ``0.4`` means 3.2 bits; the entropy runs on a 100 x 100 copy, so its disk of radius 5 spans about 26
  pixels of the 512 x 512 image;
- goodness is binary (the reference's weighted variant is commented out) and only the query's regions are
  weighted; every database region takes part in the max;
- the 512 x 512 resize ignores the aspect ratio.

**Differences:** the database is scored with one float32 matrix product per block of database images (every
good query region against every region of the block, then the max per image and region) instead of a
float64 ``961 x 961`` product per image; scores agree to about 1e-6. A black frame (``max(I) = 0``), which
the reference turns into NaN, gives all-zero cells here. A query with no good region (the reference: 0/0 =
NaN for every database image) abstains with confidence 0 and an empty ranking.
"""

from __future__ import annotations

from typing import Any, ClassVar

import cv2
import numpy as np

from baselines.classics.base import ClassicLocalizer
from placebench.arguments import check_number

__all__ = ["CELL", "COHOG_SIZE", "CoHOGLocalizer", "cohog_regions", "cohog_scores", "grey_512",
           "region_goodness"]

COHOG_SIZE = 512  # the square every image is resized to
CELL = 16  # HOG cell side, pixels
BINS = 8  # orientation bins over 360 degrees
CELLS = COHOG_SIZE // CELL  # 32 cells a side
REGIONS = (CELLS - 1) ** 2  # 961 regions of 2 x 2 cells
DEPTH = 4 * BINS  # 32 values a region
ENTROPY_SIZE, ENTROPY_RADIUS = 100, 5
#: the divisor of a region's entropy sum (the reference's ``8 * (cell * 4 * cell)``)
ENTROPY_DIVISOR = 8 * (CELL * 4 * CELL)
#: bytes of the score block of one matrix product: about 8 database images at G = 961 (measured: 4 to 16 images
#: per product run at the same speed, 1 or 2 images 1.5 to 3 times slower)
SCORE_BLOCK_BYTES = 32 << 20


def grey_512(image: np.ndarray) -> np.ndarray:
    """Step 1: a uint8 RGB (or grey) frame -> grey uint8 512 x 512."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    return cv2.resize(grey, (COHOG_SIZE, COHOG_SIZE))


def cohog_regions(grey: np.ndarray) -> np.ndarray:
    """Steps 2-3: the 961 x 32 float32 region descriptors of a grey uint8 512 x 512 image."""
    peak = float(grey.max())
    img = np.sqrt(grey / peak) * 255.0 if peak > 0 else np.zeros(grey.shape, dtype=np.float64)
    gx = cv2.Sobel(img, cv2.CV_64F, 1, 0, ksize=5)
    gy = cv2.Sobel(img, cv2.CV_64F, 0, 1, ksize=5)
    magnitude = np.abs(cv2.addWeighted(gx, 0.5, gy, 0.5, 0)).astype(np.float32)
    angle = cv2.phase(gx, gy, angleInDegrees=True).astype(np.float32)
    unit = np.float32(360 // BINS)
    k = (angle / unit).astype(np.int64)  # truncation; angles are >= 0
    frac = np.fmod(angle, unit) / unit  # float32, as the reference's C floats
    lo = np.where(k == BINS, BINS - 1, k)
    hi = (k + 1) % BINS
    hi = np.where(k == BINS, 0, hi)
    cell = (np.arange(COHOG_SIZE) // CELL)
    cell_id = (cell[:, None] * CELLS + cell[None, :]) * BINS
    # per pixel the low vote then the high one, in pixel order: the reference's summation order in each cell
    index = np.stack(((cell_id + lo).ravel(), (cell_id + hi).ravel()), axis=1).ravel()
    votes = np.stack(((magnitude * (np.float32(1) - frac)).ravel(), (magnitude * frac).ravel()), axis=1).ravel()
    cells = np.bincount(index, weights=votes, minlength=CELLS * CELLS * BINS).reshape(CELLS, CELLS, BINS)
    blocks = np.concatenate((cells[:-1, :-1], cells[:-1, 1:], cells[1:, :-1], cells[1:, 1:]), axis=2)
    blocks = blocks.reshape(REGIONS, DEPTH)
    norm = np.sqrt((blocks * blocks).sum(axis=1, keepdims=True))
    blocks = np.divide(blocks, norm, out=blocks.copy(), where=norm != 0)
    return blocks.astype(np.float32)


def region_goodness(grey: np.ndarray, threshold: float = 0.4) -> np.ndarray:
    """Step 4: which of the 961 regions of a grey uint8 512 x 512 image are good (bool ``[961]``)."""
    from skimage.filters.rank import entropy
    from skimage.morphology import disk

    small = cv2.resize(grey, (ENTROPY_SIZE, ENTROPY_SIZE))
    ent = cv2.resize(entropy(small, disk(ENTROPY_RADIUS)).astype(np.float64), (COHOG_SIZE, COHOG_SIZE))
    cells = ent.reshape(CELLS, CELL, CELLS, CELL).sum(axis=(1, 3))
    blocks = cells[:-1, :-1] + cells[:-1, 1:] + cells[1:, :-1] + cells[1:, 1:]
    return (blocks / ENTROPY_DIVISOR >= threshold).ravel()


def cohog_scores(database: np.ndarray, query: np.ndarray, *, block_bytes: int = SCORE_BLOCK_BYTES) -> np.ndarray:
    """Step 5 for every database image: ``database`` ``[N, 961 * 32]`` (or ``[N, 961, 32]``) float32 region
    descriptors, ``query`` the ``[G, 32]`` good query regions (``G >= 1``); float64 ``[N]``.

    One float32 GEMM per block of database images: ``[b * 961, 32] x [32, G]``, then the max over each
    image's 961 regions and the mean over the ``G`` good query regions."""
    n = database.shape[0]
    regions = database.reshape(n, REGIONS, DEPTH)
    q = np.ascontiguousarray(np.asarray(query, dtype=np.float32).T)  # [32, G]
    g = q.shape[1]
    per = max(1, int(block_bytes) // (REGIONS * g * 4))
    out = np.empty(n, dtype=np.float64)
    buf = np.empty((min(per, n) * REGIONS, g), dtype=np.float32)
    for start in range(0, n, per):
        b = min(per, n - start)
        prod = buf[:b * REGIONS]
        np.matmul(regions[start:start + b].reshape(b * REGIONS, DEPTH), q, out=prod)
        out[start:start + b] = prod.reshape(b, REGIONS, g).max(axis=1).sum(axis=1, dtype=np.float64) / g
    return out


class CoHOGLocalizer(ClassicLocalizer):
    """CoHOG (module docstring).

    Args:
        entropy_threshold: a region is good when its mean entropy over 8 bits is ``>=`` this (the
            reference's ``ET = 0.4``), a number in ``[0, 1]``.
        the rest: :class:`baselines.classics.base.ClassicLocalizer` (``ranking_k``, ``sequence``, ``top_k``,
            ``n_q``, ``v_min``, ``v_max``, ``window``, ``mu``, ``cache``, ``cache_dir``).
    """

    name: ClassVar[str] = "cohog"
    version: ClassVar[str] = "1"

    def __init__(self, *, entropy_threshold: float = 0.4, **kwargs: Any) -> None:
        self.entropy_threshold = check_number(entropy_threshold, "entropy_threshold", minimum=0, maximum=1,
                                              who="cohog")
        super().__init__(**kwargs)

    def preprocess(self, image: np.ndarray) -> np.ndarray:
        return grey_512(image)

    def describe_query(self, image: np.ndarray) -> np.ndarray:
        """The good regions of the query, ``[G, 32]`` float32 (``G = 0``: none)."""
        return cohog_regions(image)[region_goodness(image, self.entropy_threshold)]

    def describe_database(self, image: np.ndarray) -> np.ndarray:
        return cohog_regions(image).ravel()

    def scores(self, database: np.ndarray, query: np.ndarray) -> np.ndarray | None:
        return cohog_scores(database, query) if len(query) else None

    def descriptor_config(self) -> dict[str, Any]:
        """The region grid and the OpenCV version that computes it (the cache key)."""
        return {"size": COHOG_SIZE, "cell": CELL, "bins": BINS, "opencv": cv2.__version__}

    def config(self) -> dict[str, Any]:
        return {**super().config(), "entropy_threshold": self.entropy_threshold}
