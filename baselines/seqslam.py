"""``seqslam``: SeqSLAM-style sequence matching on raw, patch-normalised pixels, run online.

SeqSLAM (Milford & Wyeth, "SeqSLAM: Visual route-based navigation for sunny summer days and stormy winter
nights", ICRA 2012) matches *sequences* of tiny, contrast-normalised images instead of single frames. The
steps, restated in our own words and pinned to what this module computes (0-based indices, database
index ``j`` in ``[0, N)``, query index ``i``):

1. **Preprocessing.** Each image is converted to grey (ITU-R 601 luma), resized to ``width x height``
   (default 64 x 32, area resampling) and *patch-normalised*: the image is cut into non-overlapping
   ``patch x patch`` tiles and each tile is shifted and scaled to zero mean and unit standard deviation
   (a tile with standard deviation below ``1e-6`` becomes all zeros). This removes most of the
   illumination change between a sunny and a stormy pass.
2. **Difference vector.** ``D[j, i] = mean_p |q_i(p) - d_j(p)|``, the mean absolute pixel difference
   (sum of absolute differences divided by the pixel count) between query ``i`` and database image ``j``.
3. **Local contrast enhancement** along the database axis, per query column, with window ``R = contrast_window``:
   ``a = max(0, j - R//2)``, ``b = min(N - 1, j + R//2)``, ``Dhat[j, i] = (D[j, i] - mean(D[a..b, i])) /
   max(std(D[a..b, i]), 1e-12)`` (population standard deviation). Each column only uses its own query, so
   this step is causal. A z-score among ``c`` samples is at least ``-sqrt(c - 1)`` and a window holds at
   most ``2 * (R//2) + 1`` samples, so ``Dtil = Dhat + sqrt(2 * (R//2))`` is never negative; we use
   ``Dtil`` so that the uniqueness *ratio* below is meaningful. The offset is a data-independent
   constant: it changes no ranking and keeps every step causal.
4. **Sequence search (online).** For each database index ``j`` (the *end* of a candidate trajectory) and
   each velocity ``v`` in ``velocities`` (database frames per query frame; default 0.8, 0.9, ... 1.2), the
   trajectory visits ``x(k) = j - floor(v * (i - k) + 0.5)`` for the past queries ``k = i - L + 1 .. i``
   (``L = sequence_length``). Terms with ``k < 0`` (the episode has not been that long yet) or ``x(k) < 0``
   (the trajectory would leave the database) are dropped; the trajectory score is the **mean** of the
   remaining ``Dtil[x(k), k]``. The sequence score is ``S[j] = min_v score(j, v)`` and the match is
   ``j* = argmin_j S[j]`` (the first index on ties).
5. **Windowed uniqueness.** ``s2 = min{S[j] : |j - j*| > R_u // 2}`` with ``R_u = uniqueness_window``; the
   confidence is ``s2 / S[j*]`` (higher = surer, >= 1), ``+inf`` when ``S[j*] = 0 < s2``, and 1 when both
   are 0 or the complement of the window is empty. With ``min_uniqueness`` set, the localizer abstains
   whenever the confidence is below it (OpenSeqSLAM2's default threshold is 1.111...); by default it
   always answers and the benchmark's PR sweep thresholds the confidence.

**How this differs from the original.** OpenSeqSLAM centres the sequence on the query: it scores
trajectories through queries ``i - L/2 .. i + L/2``, i.e. it looks ``L/2`` frames into the *future*, and
reports the match at the centre of the trajectory. That is an offline method (a decision for frame ``i``
is only available ``L/2`` frames later). placebench's environment is causal, so here the trajectory ends
at the current query and only looks back; at the start of an episode the first decisions use the frames
seen so far (1, 2, ... L), which makes them noisier than the original's. The original also clips
trajectories so that they stay inside the database; we drop the out-of-range terms instead and average
the rest, so every database index can be the current place.

Cost per query: ``O(N * pixels)`` for the difference column and ``O(N * |velocities| * L)`` for the
search, all vectorised (about 25 ms per query at N = 10,000 with the defaults on one core).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np
from PIL import Image

from baselines.image_input import check_image
from placebench.arguments import check_int, check_number, check_numbers
from placebench.errors import LocalizerArgumentError, LocalizerError
from placebench.localizer import Answer, Localizer
from placebench.progress import show_progress
from placebench.traverse import Traverse

DEFAULT_VELOCITIES: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.2)


def preprocess(image: np.ndarray, *, width: int = 64, height: int = 32, patch: int = 8,
               what: str = "image") -> np.ndarray:
    """Grey, downsampled, patch-normalised image as a flat ``float32`` vector of ``height * width`` values.

    ``image`` is ``H x W x 3``, ``H x W x 1`` or ``H x W`` uint8 (any size; other shapes, dtypes and NaN
    pixels raise :class:`~placebench.errors.LocalizerInputError` naming ``what``:
    :func:`baselines.image_input.check_image`). ``width`` and ``height`` must be multiples of ``patch``.
    """
    arr = check_image(image, "seqslam", what)
    pil = Image.fromarray(arr.astype(np.uint8).squeeze(axis=2) if arr.ndim == 3 and arr.shape[2] == 1
                          else arr.astype(np.uint8))
    small = np.asarray(pil.convert("L").resize((width, height), Image.Resampling.BOX), dtype=np.float32)
    return patch_normalise(small, patch).ravel()


def patch_normalise(image: np.ndarray, patch: int) -> np.ndarray:
    """Each non-overlapping ``patch x patch`` tile shifted/scaled to zero mean, unit std (flat tiles -> 0)."""
    h, w = image.shape
    if h % patch or w % patch:
        raise ValueError(f"seqslam: image size {w}x{h} is not a multiple of the patch size {patch}")
    tiles = image.reshape(h // patch, patch, w // patch, patch).astype(np.float32)
    mean = tiles.mean(axis=(1, 3), keepdims=True)
    std = tiles.std(axis=(1, 3), keepdims=True)
    out = np.where(std > 1e-6, (tiles - mean) / np.maximum(std, 1e-6), 0.0)
    return out.reshape(h, w).astype(np.float32)


def difference_column(database: np.ndarray, query: np.ndarray, *, chunk: int = 256) -> np.ndarray:
    """``D[j] = mean_p |query(p) - database[j, p]|`` for every database row ``j`` (``float64``, length N).

    Computed in float32 in a reused cache-sized buffer (numpy's pairwise summation keeps the relative
    error near 1e-7), about 20 ms for 10,000 x 2048 on one core.
    """
    n, p = database.shape
    out = np.empty(n, dtype=np.float64)
    buf = np.empty((min(chunk, n), p), dtype=np.float32)
    q = np.asarray(query, dtype=np.float32)
    for start in range(0, n, chunk):
        block = database[start:start + chunk]
        tmp = buf[:len(block)]
        np.subtract(block, q, out=tmp)
        np.abs(tmp, out=tmp)
        out[start:start + len(block)] = tmp.sum(axis=1)
    return out / p


def enhance_contrast(column: np.ndarray, window: int) -> np.ndarray:
    """Local contrast enhancement of one difference column along the database axis (module doc, step 3).

    Window ``[max(0, j - window//2), min(N-1, j + window//2)]``, population std floored at 1e-12; the result
    is offset by ``sqrt(2 * (window//2))``, the most negative z-score possible, so it is ``>= 0``.
    Vectorised with cumulative sums (O(N)).
    """
    d = np.asarray(column, dtype=np.float64)
    n = d.size
    half = int(window) // 2
    j = np.arange(n)
    lo = np.maximum(0, j - half)
    hi = np.minimum(n - 1, j + half)
    # moments about the column mean: numerically safer than raw sums of squares for large offsets
    centred = d - d.mean()
    c1 = np.concatenate(([0.0], np.cumsum(centred)))
    c2 = np.concatenate(([0.0], np.cumsum(centred * centred)))
    count = (hi - lo + 1).astype(np.float64)
    mean_c = (c1[hi + 1] - c1[lo]) / count
    var = np.maximum((c2[hi + 1] - c2[lo]) / count - mean_c * mean_c, 0.0)
    enhanced = (centred - mean_c) / np.maximum(np.sqrt(var), 1e-12)
    return np.maximum(enhanced + np.sqrt(2.0 * half), 0.0)  # the clamp only removes rounding below 0


def sequence_scores(history: np.ndarray, velocities: Sequence[float]) -> np.ndarray:
    """Online SeqSLAM sequence score ``S[j]`` for every database index (module doc, step 4).

    ``history`` is ``[N, m]``: the enhanced difference columns of the last ``m`` queries, oldest first (the
    current query is the last column). Returns the minimum over ``velocities`` of the mean of
    ``history[x(k), k]`` over the valid trajectory terms, ``x(k) = j - floor(v * (m - 1 - k) + 0.5)``.
    """
    n, m = history.shape
    j = np.arange(n)[:, None]
    delta = (m - 1 - np.arange(m))[None, :]  # how many queries ago column k was seen
    best = np.full(n, np.inf)
    for v in velocities:
        x = j - np.floor(float(v) * delta + 0.5).astype(np.int64)  # [N, m]
        valid = x >= 0
        vals = history[np.where(valid, x, 0), np.arange(m)[None, :]]
        score = np.where(valid, vals, 0.0).sum(axis=1) / valid.sum(axis=1)  # the k = m-1 term is always valid
        np.minimum(best, score, out=best)
    return best


def uniqueness(scores: np.ndarray, window: int) -> tuple[int, float]:
    """``(j*, s2 / S[j*])`` for lower-is-better ``scores``; ``s2`` is the best score outside ``j* +- window//2``."""
    best = int(np.argmin(scores))
    s1 = float(scores[best])
    half = int(window) // 2
    outside = np.concatenate((scores[:max(0, best - half)], scores[best + half + 1:]))
    if outside.size == 0:
        return best, 1.0
    s2 = float(outside.min())
    if s1 > 0:
        return best, s2 / s1
    return best, (np.inf if s2 > 0 else 1.0)


class SeqSLAMLocalizer(Localizer):
    """Online SeqSLAM (module docstring): patch-normalised pixels, contrast enhancement, past-only search.

    Args:
        width, height, patch: the downsampled image size and the patch-normalisation tile (pixels).
        sequence_length: ``L``, the number of queries (current included) a trajectory spans.
        velocities: database frames per query frame tried by the search.
        contrast_window: ``R`` of the local contrast enhancement (database frames).
        uniqueness_window: the window around the best match excluded when taking the runner-up.
        min_uniqueness: abstain when the confidence (runner-up / best) is below this; ``None`` = always answer.
        num_candidates: length of the ranked candidate list in each answer.

    Every argument is checked here (:mod:`placebench.arguments`): an integer argument must be an integer
    (``2.5``, ``True`` or ``"3"`` are refused, never truncated), velocities finite and ``> 0``,
    ``min_uniqueness`` a finite number ``>= 0``; a bad one raises
    :class:`~placebench.errors.LocalizerArgumentError` naming it, the value and what is expected.
    """

    name: ClassVar[str] = "seqslam"
    version: ClassVar[str] = "1"

    def __init__(self, *, width: int = 64, height: int = 32, patch: int = 8, sequence_length: int = 10,
                 velocities: Sequence[float] = DEFAULT_VELOCITIES, contrast_window: int = 10,
                 uniqueness_window: int = 10, min_uniqueness: float | None = None,
                 num_candidates: int = 20) -> None:
        who = "seqslam"
        self.width = check_int(width, "width", minimum=1, who=who)
        self.height = check_int(height, "height", minimum=1, who=who)
        self.patch = check_int(patch, "patch", minimum=1, who=who)
        if self.width % self.patch or self.height % self.patch:
            raise LocalizerArgumentError(f"seqslam: width={width} and height={height} must be multiples of "
                                         f"patch={patch}")
        self.sequence_length = check_int(sequence_length, "sequence_length", minimum=1, who=who)
        self.velocities = check_numbers(velocities, "velocities", above=0, who=who)
        self.contrast_window = check_int(contrast_window, "contrast_window", minimum=1, who=who)
        self.uniqueness_window = check_int(uniqueness_window, "uniqueness_window", minimum=0, who=who)
        self.min_uniqueness = (None if min_uniqueness is None else
                               check_number(min_uniqueness, "min_uniqueness", minimum=0, who=who))
        self.num_candidates = check_int(num_candidates, "num_candidates", minimum=1, who=who)
        self._db: np.ndarray | None = None
        self._history: list[np.ndarray] = []

    def _prep(self, image: np.ndarray, what: str = "the query image") -> np.ndarray:
        return preprocess(image, width=self.width, height=self.height, patch=self.patch, what=what)

    def build(self, database: Traverse) -> None:
        from tqdm.auto import tqdm

        rows = [self._prep(img, f"database image {i}")
                for i, img in enumerate(tqdm(database, total=len(database), desc="seqslam: database", leave=False,
                                             disable=len(database) < 500 or not show_progress()))]
        self._db = np.stack(rows).astype(np.float32)
        self._history = []

    def reset(self) -> None:
        self._history = []

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        if self._db is None:
            raise LocalizerError("seqslam: localize() called before build(database)")
        column = enhance_contrast(difference_column(self._db, self._prep(observation["image"])),
                                  self.contrast_window)
        self._history.append(column)
        if len(self._history) > self.sequence_length:
            self._history.pop(0)
        scores = sequence_scores(np.stack(self._history, axis=1), self.velocities)
        best, confidence = uniqueness(scores, self.uniqueness_window)
        k = min(self.num_candidates, scores.size)
        top = np.argpartition(scores, k - 1)[:k]
        ranking = top[np.lexsort((top, scores[top]))]
        if ranking[0] != best:  # more ties at the minimum than candidates: keep the first index first
            ranking = np.concatenate(([best], ranking[ranking != best]))[:k]
        if self.min_uniqueness is not None and confidence < self.min_uniqueness:
            return Answer.abstain(confidence, ranking=ranking, candidate=int(best))
        return Answer(best, confidence, ranking=ranking)

    def config(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "patch": self.patch,
                "sequence_length": self.sequence_length, "velocities": list(self.velocities),
                "contrast_window": self.contrast_window, "uniqueness_window": self.uniqueness_window,
                "min_uniqueness": self.min_uniqueness, "num_candidates": self.num_candidates,
                "online": True}
