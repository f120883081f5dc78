"""The decision of a descriptor localizer: from one frame's ranked database rows to its :class:`Answer`.

Given the search's ranked rows and their plain L2 distances ``d`` (best first; ``-1`` rows, which an
approximate index may return, are dropped), the answer carries the first ``ranking_k`` rows as its ranking
and is either

- **top-1** (``sequence=False``): the first row; confidence ``"cosine"``: its cosine similarity (the scan's
  own, or ``1 - d^2 / 2`` for unit vectors), or ``"1/L2"``: ``1 / max(d, 1e-12)``; no row: an abstention
  with confidence 0; or
- **online cone sequence matching** (``sequence=True``, docs/algorithms.md, cone matching): the first
  ``top_k`` rows get the sparse similarity ``1 / max(d, 1e-12)`` and are one step of the shared
  :class:`baselines.sequence.ConeMatcher`, which counts the ``cone_hits`` strongest of them (default 1, the
  authors' top-1 hit per frame; ``None``: all) (a frame with no row is a step with an empty row, so the cone stays
  aligned with the frames); the match is the cone's best index and the confidence its uniqueness ratio; with
  ``mu`` set the frame abstains when the ratio is ``<= mu``, naming the cone's best index as its
  ``candidate`` (none when nothing scored, ratio 0), so the PR curve still covers every ratio.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from baselines.sequence import ConeMatcher
from placebench.arguments import check_int, check_number
from placebench.errors import LocalizerArgumentError
from placebench.localizer import Answer

__all__ = ["CONFIDENCES", "Decision"]

#: the top-1 confidence rules
CONFIDENCES: tuple[str, ...] = ("cosine", "1/L2")


class Decision:
    """Top-1 or cone matching over a database of ``n`` rows (module docstring); options checked at once."""

    def __init__(self, *, ranking_k: int, top_k: int, sequence: bool, n_q: int, v_min: float, v_max: float,
                 window: int, mu: float | None, cone_hits: int | None, confidence: str, who: str) -> None:
        self.ranking_k = check_int(ranking_k, "ranking_k", minimum=1, who=who)
        self.top_k = check_int(top_k, "top_k", minimum=1, who=who)
        if not isinstance(sequence, (bool, np.bool_)):
            raise LocalizerArgumentError(f"{who}: sequence must be true or false, got {type(sequence).__name__} "
                                         f"{sequence!r}")
        self.sequence = bool(sequence)
        self.matcher_params: dict[str, Any] = {
            "n_q": check_int(n_q, "n_q", minimum=1, who=who),
            "v_min": check_number(v_min, "v_min", minimum=0, who=who),
            "v_max": check_number(v_max, "v_max", minimum=0, who=who),
            "window": check_int(window, "window", minimum=0, who=who),
            "cone_hits": None if cone_hits is None else check_int(cone_hits, "cone_hits", minimum=1, who=who)}
        if self.matcher_params["v_min"] > self.matcher_params["v_max"]:
            raise LocalizerArgumentError(f"{who}: speeds must satisfy v_min <= v_max, got v_min={v_min}, "
                                         f"v_max={v_max}")
        ConeMatcher(1, **self.matcher_params)  # anything else the matcher refuses, refused now
        self.mu = None if mu is None else check_number(mu, "mu", who=who)
        if confidence not in CONFIDENCES:
            raise LocalizerArgumentError(f"{who}: confidence must be one of {CONFIDENCES}, got {confidence!r}")
        self.confidence = confidence
        self._matcher: ConeMatcher | None = None

    @property
    def rows_needed(self) -> int:
        """How many ranked rows one frame's decision reads."""
        return max(self.ranking_k, self.top_k)

    def build(self, n: int) -> None:
        """Ready for a database of ``n`` rows (a fresh matcher when matching)."""
        self._matcher = ConeMatcher(n, **self.matcher_params) if self.sequence else None

    def reset(self) -> None:
        if self._matcher is not None:
            self._matcher.reset()

    def decide(self, rows: np.ndarray, distances: np.ndarray, cosines: np.ndarray | None = None, *,
               scenes: Sequence[int | str] | None = None) -> Answer:
        """The answer from the search's ranked ``rows``, their L2 ``distances`` and (an exact cosine scan's)
        ``cosines``."""
        if rows.size and rows[-1] < 0:  # an approximate index found fewer rows than asked for
            found = rows >= 0
            rows, distances = rows[found], distances[found]
            cosines = None if cosines is None else cosines[found]
        ranking = rows[: self.ranking_k]
        if self._matcher is not None:
            hits = rows[: self.top_k]
            result = self._matcher.step(hits, 1.0 / np.maximum(distances[: self.top_k], 1e-12))
            ratio = float(result.ratio)
            if self.mu is not None and not ratio > self.mu:  # the cone's best is the guess; ratio 0: none
                return Answer.abstain(ratio, ranking=ranking, scenes=scenes,
                                      candidate=int(result.best) if ratio > 0 else None)
            return Answer(int(result.best), ratio, ranking=ranking, scenes=scenes)
        if not rows.size:  # an approximate index found nothing: no answer for this frame
            return Answer.abstain(0.0, ranking=ranking, scenes=scenes)
        if self.confidence == "1/L2":
            confidence = 1.0 / max(float(distances[0]), 1e-12)
        else:
            confidence = float(cosines[0]) if cosines is not None else 1.0 - float(distances[0]) ** 2 / 2.0
        return Answer(int(rows[0]), confidence, ranking=ranking, scenes=scenes)

    def config(self) -> Mapping[str, Any]:
        """The matching parameters (``sequence`` off: none)."""
        if not self.sequence:
            return {}
        cone = {k: v for k, v in self.matcher_params.items() if k != "cone_hits"}
        return {"top_k": self.top_k, **cone, "mu": self.mu, "cone_hits": self.matcher_params["cone_hits"]}
