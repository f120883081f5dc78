"""Plain-text tables for test failure messages: a run's metrics against thresholds, and its worst frames.

Used by :func:`placebench.testing.assert_scores`; the text is meant to be read in a CI log, so it is
aligned columns and nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from placebench.report import Report

__all__ = ["HEADLINE_METRICS", "format_positives", "metrics_table", "worst_frames", "worst_frames_table"]

#: Metrics every table shows (after the thresholded ones), when the run has them.
HEADLINE_METRICS: tuple[str, ...] = ("max_f1", "auprc", "precision", "recall", "recall_at_1_with_positive",
                                     "recall_at_5_with_positive", "n_queries", "tp", "fp", "fn", "tn")


def _columns(headers: Sequence[str], rows: Sequence[Sequence[str]], indent: str = "  ") -> str:
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]
    lines = [indent + "  ".join(h.ljust(w) for h, w in zip(headers, widths)).rstrip()]
    lines += [indent + "  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    return "\n".join(lines)


def _value(value: Any) -> str:
    if isinstance(value, float):
        return "undefined" if math.isnan(value) else f"{value:.3f}"
    return str(value)


def metrics_table(report: Report, at_least: Mapping[str, float], at_most: Mapping[str, float],
                  failed: Sequence[str]) -> str:
    """Metric, value, threshold and verdict: the thresholded metrics first, then :data:`HEADLINE_METRICS`."""
    names = [*dict.fromkeys([*at_least, *at_most, *(m for m in HEADLINE_METRICS if m in report.summary)])]
    rows = []
    for name in names:
        value = report.summary.get(name, "not measured")
        bounds = ([f">= {at_least[name]:g}"] if name in at_least else []) + \
            ([f"<= {at_most[name]:g}"] if name in at_most else [])
        threshold = ", ".join(bounds)
        verdict = ("FAIL" if name in failed else "ok") if bounds else ""
        rows.append([name, _value(value), threshold, verdict])
    return _columns(["metric", "value", "threshold", ""], rows)


def format_positives(positives: Sequence[int], limit: int = 6) -> str:
    """Database indices as runs (``10-14, 20``); ``none`` when empty; long lists end in ``...``."""
    values = sorted(int(p) for p in positives)
    if not values:
        return "none"
    runs: list[tuple[int, int]] = []
    for v in values:
        if runs and v == runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], v)
        else:
            runs.append((v, v))
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in runs]
    return ", ".join(parts[:limit]) + (", ..." if len(parts) > limit else "")


def worst_frames(report: Report, limit: int = 5) -> list[dict[str, Any]]:
    """The frames that cost the most: wrong answers (FP) by descending confidence, then missed ones (FN:
    abstained although the database shows the place), by descending confidence."""
    q = report.queries
    rows = []
    for outcome in ("FP", "FN"):
        part = q[q["outcome"] == outcome].sort_values("confidence", ascending=False, kind="stable")
        rows += part.to_dict(orient="records")
    return rows[:max(0, int(limit))]


def worst_frames_table(report: Report, limit: int = 5) -> str:
    """:func:`worst_frames` as aligned columns: episode, step, query, answer, confidence, outcome, positives."""
    frames = worst_frames(report, limit)
    if not frames:
        return "  (none: every frame was answered correctly or correctly left unanswered)"
    rows = [[str(f["episode"]), str(f["step"]), str(f["query"]), "abstain" if f["answer"] < 0 else str(f["answer"]),
             _value(float(f["confidence"])), f["outcome"], format_positives(f["positives"])] for f in frames]
    return _columns(["episode", "step", "query", "answer", "confidence", "outcome", "positives"], rows)
