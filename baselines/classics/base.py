"""What the training-free classics share: one descriptor per image, a score per database image, an answer.

:class:`ClassicLocalizer` describes every database image at :meth:`~ClassicLocalizer.build` (optionally
through the descriptor store, :mod:`baselines.descriptor_store`) and answers each query in four
timed parts, the part names the leaderboard reads (``placebench.leaderboard.LATENCY_PARTS``):

- ``preprocess``: the frame checked, converted to uint8 and resized as the technique wants;
- ``network``: the query's descriptor (no network here: HOG / CoHOG features; the name is the column's);
- ``search``: the score of every database image (``score[j]``, higher = more alike);
- ``matching``: the answer.

**Single-image answer** (the default, VPR-Bench's): the match is ``argmax_j score[j]`` (the first index on
ties), the confidence that best score, the ranking the ``ranking_k`` best scores, best first (ties: the lower
index first).

**Sequence matching** (``sequence=True``, off by default as in VPR-Bench): the ``top_k`` best database
images of each frame go to the shared online cone decision of every descriptor localizer
(:class:`baselines.decision.Decision`, :class:`baselines.sequence.ConeMatcher`, ``cone_hits`` of them counted) with the
similarity ``1 / max(sqrt(2 - 2 score), 1e-12)``, the inverse distance of two unit vectors whose cosine is
the score (the transform the other localizers use; both scores here lie in ``[0, 1]``); the match is the
cone's best index, the confidence its uniqueness ratio, and with ``mu`` set the localizer abstains when the
ratio is ``<= mu``, naming the cone's best index as its candidate (``Answer.candidate``; none when nothing
scored). The ranking stays the single-image one. A query that cannot be scored at all (CoHOG without a good
region) abstains with confidence 0 and no candidate.
"""

from __future__ import annotations

import abc
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np

from baselines.cosine_scan import top_k_indices
from baselines.decision import Decision
from baselines.descriptor_store import DescriptorStore, StoreEntry
from baselines.image_input import check_image
from placebench.errors import LocalizerArgumentError, LocalizerError, LocalizerInputError
from placebench.localizer import Answer, Localizer
from placebench.traverse import Traverse

__all__ = ["ClassicLocalizer", "as_uint8", "top_scores"]


def as_uint8(image: Any, who: str, what: str) -> np.ndarray:
    """The frame as uint8 ``H x W x 3`` or ``H x W`` (an ``H x W x 1`` frame loses its axis).

    Checked by :func:`baselines.image_input.check_image`; an integer or float frame outside ``[0, 255]`` is
    refused (never clipped), a float frame inside it is rounded to the nearest integer.
    """
    arr = check_image(image, who, what)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.dtype == np.uint8:
        return np.ascontiguousarray(arr)
    lo, hi = arr.min(), arr.max()
    if lo < 0 or hi > 255:
        raise LocalizerInputError(f"{who}: {what} has pixel values in [{lo}, {hi}]; expected 0..255 (uint8)")
    return np.ascontiguousarray(np.rint(arr).astype(np.uint8))


#: indices of the ``k`` highest scores, best first (ties: the lower index first), int64: the baselines' one
#: top-k selection (:func:`baselines.cosine_scan.top_k_indices`)
top_scores = top_k_indices


class _PartTimer:
    """Wall seconds of the named parts of one step (``with timer.part("search"): ...``)."""

    def __init__(self) -> None:
        self.last: dict[str, float] = {}

    def start(self) -> None:
        self.last = {}

    @contextmanager
    def part(self, name: str) -> Iterator[None]:
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.last[name] = time.perf_counter() - t0


class ClassicLocalizer(Localizer):
    """Base class of ``hog`` and ``cohog`` (module docstring).

    Subclasses implement :meth:`preprocess` (a checked uint8 frame -> the technique's input image),
    :meth:`describe_query`, :meth:`describe_database` (one image -> one float32 row of the database matrix),
    :meth:`scores` and :meth:`descriptor_config` (what the database rows depend on: the cache key).

    Args:
        ranking_k: length of the ranked candidate list in each answer (Recall@K).
        sequence: online cone sequence matching instead of the single-image answer.
        top_k, n_q, v_min, v_max, window, mu, cone_hits: the cone matcher's parameters
            (:mod:`baselines.sequence`; ``cone_hits``: the strongest hits of a frame it counts, default 1, the
            authors' counting); ``mu=None`` always answers (the PR sweep thresholds the ratio).
        cache: keep the database descriptors on disk (off by default) in the descriptor store every descriptor
            localizer uses (:mod:`baselines.descriptor_store`: one format, every read checked), keyed by the
            class, its version, :meth:`descriptor_config` and the database (fingerprint + sample images); a
            second build on the same database describes no image (:attr:`extracted` counts what the last
            build described).
        cache_dir: the store's folder (default ``$PLACEBENCH_CACHE/descriptors``, else
            ``~/.cache/placebench/descriptors``).
    """

    def __init__(self, *, ranking_k: int = 20, sequence: bool = False, top_k: int = 5, n_q: int = 10,
                 v_min: float = 0.4, v_max: float = 2.5, window: int = 10, mu: float | None = None,
                 cone_hits: int | None = 1, cache: bool = False,
                 cache_dir: str | os.PathLike[str] | None = None) -> None:
        who = self.name
        # the answer: the shared top-1 / cone decision of every descriptor localizer (its options checked now)
        self.decision = Decision(ranking_k=ranking_k, top_k=top_k, sequence=sequence, n_q=n_q, v_min=v_min,
                                 v_max=v_max, window=window, mu=mu, cone_hits=cone_hits, confidence="cosine",
                                 who=who)
        self.ranking_k, self.sequence = self.decision.ranking_k, self.decision.sequence
        if not isinstance(cache, (bool, np.bool_)):
            raise LocalizerArgumentError(f"{who}: cache must be true or false, got {type(cache).__name__} {cache!r}")
        self.cache = bool(cache)
        self.store = DescriptorStore(cache_dir)
        self.cache_dir = self.store.folder
        self._db: np.ndarray | None = None
        self._timer = _PartTimer()
        self.extracted = 0  # database images described by the last build()

    # --- to implement -------------------------------------------------------------------------------
    @abc.abstractmethod
    def preprocess(self, image: np.ndarray) -> np.ndarray:
        """A checked uint8 frame (:func:`as_uint8`) -> the technique's input image."""

    @abc.abstractmethod
    def describe_query(self, image: np.ndarray) -> Any:
        """The preprocessed query -> whatever :meth:`scores` takes."""

    @abc.abstractmethod
    def describe_database(self, image: np.ndarray) -> np.ndarray:
        """A preprocessed database image -> its float32 row of the database matrix (1-D)."""

    @abc.abstractmethod
    def scores(self, database: np.ndarray, query: Any) -> np.ndarray | None:
        """``score[j]`` of every database row for the described query (float64 ``[N]``, higher = better), or
        ``None`` when the query cannot be scored at all (then the localizer abstains)."""

    @abc.abstractmethod
    def descriptor_config(self) -> dict[str, Any]:
        """The parameters the database rows depend on (part of the cache key and of :meth:`config`)."""

    # --- build ----------------------------------------------------------------------------------------
    def _prep(self, image: Any, what: str) -> np.ndarray:
        return self.preprocess(as_uint8(image, self.name, what))

    def _extract(self, database: Traverse) -> np.ndarray:
        from tqdm.auto import tqdm

        from placebench.progress import show_progress

        rows = []
        for i in tqdm(range(len(database)), desc=f"{self.name}: database", leave=False,
                      disable=len(database) < 200 or not show_progress()):
            rows.append(self.describe_database(self._prep(database[i], f"database image {i}")))
            self.extracted += 1
        return np.stack(rows).astype(np.float32, copy=False)

    def _entry(self, database: Traverse) -> StoreEntry | None:
        """The descriptor store's entry of this technique's rows of ``database`` (``None``: no cache, or a
        database without a fingerprint): keyed by the class, its version and :meth:`descriptor_config`."""
        if not self.cache:
            return None
        config = {"class": f"{type(self).__module__}.{type(self).__qualname__}", "version": self.version,
                  **self.descriptor_config()}
        return self.store.entry(self.name, config, database)

    def build(self, database: Traverse) -> None:
        self.extracted = 0
        n = len(database)
        if n == 0:
            raise LocalizerError(f"{self.name}: the database is empty")
        entry = self._entry(database)
        if entry is None:
            self._db = self._extract(database)
        else:  # checked on every read (baselines/descriptor_store.py): a foreign or damaged entry is recomputed
            self._db, _ = self.store.load_or_compute(entry, n, lambda: [self._extract(database)])
        self.decision.build(n)

    def reset(self) -> None:
        self.decision.reset()

    # --- one query ------------------------------------------------------------------------------------
    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        if self._db is None:
            raise LocalizerError(f"{self.name}: localize() called before build(database)")
        timer = self._timer
        timer.start()
        with timer.part("preprocess"):
            image = self._prep(observation["image"], "the query image")
        with timer.part("network"):
            query = self.describe_query(image)
        with timer.part("search"):
            scores = self.scores(self._db, query)
        with timer.part("matching"):
            return self._answer(scores)

    def _answer(self, scores: np.ndarray | None) -> Answer:
        """The decision (:class:`baselines.decision.Decision`) over the best-scoring rows, with ``d = sqrt(2 - 2
        score)`` (their distance as unit vectors whose cosine is the score) and the score as the top-1
        confidence. A query that cannot be scored at all abstains with confidence 0 and no candidate; with
        sequence matching the frame still ages the cone's window."""
        if scores is None:  # nothing to score the query by (CoHOG: no good region)
            self.decision.decide(np.zeros(0, dtype=np.int64), np.zeros(0))
            return Answer.abstain(0.0, ranking=np.zeros(0, dtype=np.int64))
        rows = top_scores(scores, self.decision.rows_needed)
        best = scores[rows]
        return self.decision.decide(rows, np.sqrt(np.maximum(2.0 - 2.0 * best, 0.0)), best)

    def last_timings(self) -> Mapping[str, float]:
        """Wall seconds of the last ``localize()``'s parts: preprocess, network, search, matching."""
        return dict(self._timer.last)

    def config(self) -> dict[str, Any]:
        return {**self.descriptor_config(), "ranking_k": self.ranking_k, "sequence": self.sequence,
                **self.decision.config()}
