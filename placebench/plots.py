"""Figures for saved runs: PR curves overlaid per comparable group, and a bar chart of one metric.

Figures are bare ``matplotlib.figure.Figure`` objects rendered by the non-interactive Agg canvas (no display,
no pyplot global state); PNG files are written atomically (temporary file + ``os.replace``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from placebench.atomic import atomic_path
from placebench.errors import ReportError
from placebench.metrics import get_metric
from placebench.report import Report

_RECALLS = {"standard": ("recall", "recall (TP / queries with a positive)"),
            "paper": ("recall_paper", "paper recall (TP / (TP + FN))")}


def draw_pr_curves(ax: Any, runs: Sequence[tuple[str, Report]], *, recall: str = "standard",
                   title: str = "") -> None:
    """Draw each run's PR curve (anchor included) on ``ax``; the legend shows max-F1 and AUPRC."""
    if recall not in _RECALLS:
        raise ReportError(f"recall must be one of {sorted(_RECALLS)}, got {recall!r}")
    attr, xlabel = _RECALLS[recall]
    for label, report in runs:
        curve = report.pr_curve()
        s = report.summary
        f1, area = (s["max_f1"], s["auprc"]) if recall == "standard" else (s["max_f1_paper"], s["auprc_paper"])
        ax.plot(getattr(curve, attr), curve.precision, marker="." if len(curve) < 60 else None, linewidth=1.5,
                label=f"{label} (max F1 {f1:.2f}, AUPRC {area:.2f})")
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("precision")
    ax.grid(True, alpha=0.3)
    ax.set_title(title)
    if runs:
        ax.legend(loc="best", fontsize="small")


def draw_metric_bars(ax: Any, table: pd.DataFrame, metric: str) -> None:
    """Horizontal bars of ``metric`` per row of a leaderboard table, one colour per comparable group."""
    get_metric(metric)
    if metric not in table.columns:
        raise ReportError(f"metric {metric!r} is not a column of the leaderboard; columns: {list(table.columns)}")
    import matplotlib

    colours = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    groups = list(dict.fromkeys(table["group"]))
    labels = [f"{r.localizer} [{r.group}]" for r in table.itertuples()]
    values = [0.0 if (v is None or (isinstance(v, float) and math.isnan(v))) else float(v) for v in table[metric]]
    bars = ax.barh(range(len(table)), values, color=[colours[groups.index(g) % len(colours)] for g in table["group"]])
    for bar, v in zip(bars, table[metric]):
        text = "n/a" if isinstance(v, float) and math.isnan(v) else f"{float(v):.3f}"
        ax.text(bar.get_width(), bar.get_y() + bar.get_height() / 2, f" {text}", va="center", fontsize="small")
    ax.set_yticks(range(len(table)), labels, fontsize="small")
    ax.invert_yaxis()
    ax.set_xlabel(metric)
    top = max([1.0, *values]) if all(0 <= v <= 1 for v in values) else max(values or [1.0])
    ax.set_xlim(0, top * 1.15)
    ax.set_title(f"{metric} (colour = comparable group)")
    ax.grid(True, axis="x", alpha=0.3)


def _save(fig: Any, path: str | os.PathLike[str]) -> Path:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    return Path(path)


def leaderboard_figure(runs: Sequence[tuple[Path, Report]], table: pd.DataFrame, path: str | os.PathLike[str], *,
                       metric: str = "max_f1", recall: str = "standard") -> Path:
    """One PNG: a PR-curve panel per comparable group (runs overlaid) and a bar chart of ``metric``.

    ``runs`` are the ``(directory, Report)`` pairs the leaderboard ``table`` was built from (its ``run``
    column names the directories). Returns the written path.
    """
    from matplotlib.figure import Figure

    by_dir = {str(d): r for d, r in runs}
    groups = list(dict.fromkeys(table["group"]))
    n = len(groups) + 1
    cols = min(n, max(2, math.ceil(math.sqrt(n))))
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(5.2 * cols, 4.4 * rows))  # a bare Figure renders with Agg; no pyplot global state
    axes = fig.subplots(rows, cols, squeeze=False)
    flat = list(axes.ravel())
    for ax, group in zip(flat, groups):
        sub = table[table["group"] == group]
        first = sub.iloc[0]
        draw_pr_curves(ax, [(r.localizer, by_dir[r.run]) for r in sub.itertuples()], recall=recall,
                       title=f"{group}: {first['ground_truth']}, protocol {first['protocol']}")
    draw_metric_bars(flat[len(groups)], table, metric)
    for ax in flat[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    return _save(fig, path)


__all__ = ["draw_metric_bars", "draw_pr_curves", "leaderboard_figure"]
