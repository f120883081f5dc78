"""Figures for saved runs: PR curves overlaid per comparable group, and a bar chart of one metric.

Figures are bare ``matplotlib.figure.Figure`` objects rendered by the non-interactive Agg canvas (no display,
no pyplot global state); PNG files are written atomically (temporary file + ``os.replace``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from placebench.atomic import atomic_path
from placebench.errors import ReportError
from placebench.metrics import get_metric
from placebench.report import Report

LEGEND_INSIDE_MAX = 4  # more runs than this in one PR panel: the legend goes below it

_RECALLS = {"standard": ("recall", "recall (TP / queries with a positive)"),
            "paper": ("recall_paper", "paper recall (TP / (TP + FN))")}


def draw_pr_curves(ax: Any, runs: Sequence[tuple[str, Report]], *, recall: str = "standard",
                   title: str = "", colors: Mapping[str, str] | None = None) -> None:
    """Draw each run's PR curve (anchor included) on ``ax``; the legend shows max-F1 and AUPRC.

    ``colors`` maps labels to matplotlib colours (the leaderboard figure gives a localizer the same colour
    in every panel); unlisted labels take the axes' colour cycle.
    """
    if recall not in _RECALLS:
        raise ReportError(f"recall must be one of {sorted(_RECALLS)}, got {recall!r}")
    attr, xlabel = _RECALLS[recall]
    for label, report in runs:
        curve = report.pr_curve()
        s = report.summary
        f1, area = (s["max_f1"], s["auprc"]) if recall == "standard" else (s["max_f1_paper"], s["auprc_paper"])
        style = {"color": colors[label]} if colors and label in colors else {}
        ax.plot(getattr(curve, attr), curve.precision, marker="." if len(curve) < 60 else None, linewidth=1.5,
                label=f"{label} (max F1 {f1:.2f}, AUPRC {area:.2f})", **style)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("precision")
    ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize="medium")
    if len(runs) > LEGEND_INSIDE_MAX:  # below the panel, so it never hides the curves' top-left corner
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize="small", frameon=False)
    elif runs:
        ax.legend(loc="best", fontsize="small")


def _colour_cycle() -> list[str]:
    """The colours of matplotlib's default property cycle (what unstyled lines get, in order)."""
    import matplotlib

    return list(matplotlib.rcParams["axes.prop_cycle"].by_key()["color"])


def run_labels(table: pd.DataFrame) -> list[str]:
    """A label per leaderboard row: the localizer's name, plus the run folder's name where the same
    localizer appears more than once in a group (two ``unified`` runs with different checkpoints)."""
    counts = table.groupby(["group", "localizer"])["run"].transform("size") if len(table) else []
    return [f"{r.localizer} ({Path(str(r.run)).name})" if n > 1 else str(r.localizer)
            for r, n in zip(table.itertuples(), counts)]


def draw_metric_bars(ax: Any, table: pd.DataFrame, metric: str) -> None:
    """Horizontal bars of ``metric`` per row of a leaderboard table, one colour per comparable group."""
    get_metric(metric)
    if metric not in table.columns:
        raise ReportError(f"metric {metric!r} is not a column of the leaderboard; columns: {list(table.columns)}")
    colours = _colour_cycle()
    groups = list(dict.fromkeys(table["group"]))
    names = run_labels(table)
    labels = [f"{name} [{r.group}]" for name, r in zip(names, table.itertuples())]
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
    table = table.assign(plot_label=run_labels(table))
    groups = list(dict.fromkeys(table["group"]))
    cycle = _colour_cycle()
    colors = {label: cycle[k % len(cycle)] for k, label in enumerate(dict.fromkeys(table["plot_label"]))}
    n = len(groups) + 1
    cols = min(n, max(2, math.ceil(math.sqrt(n))))
    rows = math.ceil(n / cols)
    most = int(table["group"].value_counts().max()) if len(table) else 0
    legend_h = 0.19 * most + 0.4 if most > LEGEND_INSIDE_MAX else 0.0
    fig = Figure(figsize=(5.2 * cols, (4.4 + legend_h) * rows))  # a bare Figure renders with Agg; no pyplot
    axes = fig.subplots(rows, cols, squeeze=False)
    flat = list(axes.ravel())
    for ax, group in zip(flat, groups):
        sub = table[table["group"] == group]
        first = sub.iloc[0]
        draw_pr_curves(ax, [(r.plot_label, by_dir[r.run]) for r in sub.itertuples()], recall=recall, colors=colors,
                       title=f"{group}\n{first['ground_truth']}, protocol {first['protocol']}")
    draw_metric_bars(flat[len(groups)], table, metric)
    for ax in flat[n:]:
        ax.set_visible(False)
    fig.tight_layout()
    return _save(fig, path)


__all__ = ["draw_metric_bars", "draw_pr_curves", "leaderboard_figure", "run_labels"]
