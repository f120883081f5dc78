"""The page's figures, one pair per comparable group: the PR curves (:func:`placebench.plots.draw_pr_curves`)
and accuracy against latency (:func:`placebench.plots.draw_accuracy_latency`: a metric against the median
step latency, ``step_ms_p50``), as in ``placebench leaderboard --plot``.

Curves and points are labelled ``"#<rank> <label>"`` (points marked ``#<rank>``), the rank being the row's
in the page's first order, so a reader finds a curve's row in the table; a row of several runs draws each
run's curve, its legend giving the row's means. Every text is drawn literally (:func:`placebench.plots.plain_text`:
no mathtext, no TeX; a ``$`` in a localizer's name shows as ``$``); a log axis labels its ticks as plain
numbers. A run without the plotted numbers is not drawn and the caption says which runs are missing; when no
run has them the figure is absent and the page says why.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from placebench.atomic import atomic_path
from placebench.plots import plain_text
from placebench.report import Report

__all__ = ["FigureFile", "accuracy_latency_figure", "group_figures", "pr_figure"]

DPI = 100
LATENCY_COLUMN = "step_ms_p50"


@dataclass(frozen=True)
class FigureFile:
    """A figure written for the page: its file (relative to the site folder), alt text and caption;
    ``missing`` explains why it is absent (``file`` is then ``None``)."""

    title: str
    file: str | None
    alt: str
    caption: str = ""
    missing: str = ""
    width: int = 0
    height: int = 0


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Any, path: Path) -> dict[str, int]:
    """Write ``fig`` as a PNG (atomically); its pixel size (no tight bounding box: figsize x DPI exactly)."""
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    width, height = fig.get_size_inches() * DPI
    return {"width": round(width), "height": round(height)}


@plain_text
def pr_figure(members: Sequence[tuple[str, Sequence[Report]]], *, title: str, colors: Mapping[str, str],
              recall: str = "standard", stats: Mapping[str, tuple[float, float]] | None = None) -> Any:
    """The PR curves of one group's rows (``(label, reports)``), legend to the right
    (:func:`placebench.plots.draw_pr_curves`): a row of several runs draws each run's curve in its colour,
    the first labelled, with the row's mean ``(max F1, AUPRC)`` from ``stats``."""
    from placebench.plots import _text_size, draw_pr_curves, legend_entries

    first = [(label, reports[0]) for label, reports in members]
    lines = _text_size(legend_entries(first, recall=recall, stats=stats))[1]
    fig = _figure(7.5, max(3.8, 0.19 * lines + 1.0))
    draw_pr_curves(fig.add_subplot(), first, recall=recall, title=title, colors=colors, legend="right",
                   stats=stats, more={label: reports[1:] for label, reports in members if len(reports) > 1})
    return fig


@plain_text
def accuracy_latency_figure(rows: pd.DataFrame, labels: Sequence[str], *, metric: str, title: str,
                            colors: Mapping[str, str]) -> Any:
    """``metric`` against the median step latency of one group's rows
    (:func:`placebench.plots.draw_accuracy_latency`: the 95% interval as an error bar where the table has
    one, the Pareto front dashed, each point marked with its rank), with a legend naming the rows."""
    from matplotlib.lines import Line2D

    from placebench.plots import draw_accuracy_latency, fit_labels

    fig = _figure(7.5, max(3.6, 0.19 * len(labels) + 1.2))
    ax = fig.add_subplot()
    draw_accuracy_latency(ax, rows, list(labels), metric=metric, colors=colors, title=title,
                          marks=[f"#{r}" for r in rows["rank"]])
    handles = [Line2D([], [], marker="o", linestyle="", color=colors.get(label)) for label in labels]
    legend = ax.legend(handles, fit_labels(list(labels)), loc="upper left", bbox_to_anchor=(1.02, 1.0),
                       fontsize="small", frameon=False, borderaxespad=0.0)
    for text in legend.get_texts():
        text.set_parse_math(False)
    return fig


def _number(value: Any) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(number) else number


def _metric_for(table: pd.DataFrame, sort: str) -> str | None:
    from placebench.metrics import METRICS

    if sort in METRICS and sort in table.columns:
        return sort
    return "max_f1" if "max_f1" in table.columns else None


@plain_text
def group_figures(table: pd.DataFrame, runs: Sequence[tuple[Path | str, Report]], folder: Path, *,
                  group: str, stem: str, sort: str, recall: str = "standard") -> list[FigureFile]:
    """Write the PR and accuracy-vs-latency PNGs of ``group`` into ``folder`` (as ``<stem>-pr.png`` and
    ``<stem>-latency.png``); returns what the page shows for each (file relative to ``folder.parent``)."""
    import matplotlib

    from placebench.leaderboard_table import row_members
    from placebench.plots import run_labels

    by_dir = {str(d): r for d, r in runs}
    counts = table["runs"] if "runs" in table.columns else [1] * len(table)
    names = [label if n <= 1 else f"{label} ({n} runs)" for label, n in zip(run_labels(table), counts)]
    rows = table.assign(plot_label=[f"#{r} {label}" for r, label in zip(table["rank"], names)])
    rows = rows[rows["group"] == group]
    cycle = list(matplotlib.rcParams["axes.prop_cycle"].by_key()["color"])
    labels = list(rows["plot_label"])
    colors = {label: cycle[k % len(cycle)] for k, label in enumerate(labels)}
    first = rows.iloc[0]
    title = f"{group}: {first['ground_truth']}, protocol {first['protocol']}"
    out: list[FigureFile] = []

    members, without, stats = [], [], {}
    for label, (i, r) in zip(labels, rows.iterrows()):
        reports = [by_dir[m] for m in row_members(table, str(r["run"])) if m in by_dir]
        if not reports:
            without.append(label)
            continue
        members.append((label, reports))
        if len(reports) > 1:  # the legend shows the row's means, not its first run's numbers
            pair = ("max_f1", "auprc") if recall == "standard" else ("max_f1_paper", "auprc_paper")
            stats[label] = tuple(float(table.at[i, n]) if n in table.columns else math.nan for n in pair)
    name = f"{stem}-pr.png"
    if members:
        size = _save(pr_figure(members, title=title, colors=colors, recall=recall, stats=stats), folder / name)
        out.append(FigureFile(title="Precision-recall curves", file=f"{folder.name}/{name}",
                              alt=f"Precision-recall curves of the {len(members)} rows of group {group}",
                              caption=("Not drawn (no loaded report): " + ", ".join(without)) if without else "",
                              **size))
    else:
        out.append(FigureFile(title="Precision-recall curves", file=None, alt="",
                              missing="no row of this group names a loaded report"))

    metric = _metric_for(table, sort)
    name = f"{stem}-latency.png"
    title_l = f"{metric} against latency" if metric else "accuracy against latency"
    if metric is None or LATENCY_COLUMN not in table.columns:
        out.append(FigureFile(title=title_l, file=None, alt="",
                              missing=f"the table has no {'metric' if metric is None else LATENCY_COLUMN} column"))
        return out
    skipped = []
    for label, (_, r) in zip(labels, rows.iterrows()):
        if _number(r[LATENCY_COLUMN]) is None:
            skipped.append(f"{label} (no step latency recorded)")
        elif _number(r[metric]) is None:
            skipped.append(f"{label} ({metric} undefined)")
    if len(skipped) == len(rows):
        out.append(FigureFile(title=title_l, file=None, alt="",
                              missing=f"no run of this group has both {metric} and a recorded step latency"))
        return out
    fig = accuracy_latency_figure(rows, labels, metric=metric, title=f"{group}: ", colors=colors)
    size = _save(fig, folder / name)
    out.append(FigureFile(title=title_l, file=f"{folder.name}/{name}",
                          alt=f"{metric} against median step latency of the rows of group {group}",
                          caption=("Not plotted: " + "; ".join(skipped)) if skipped else "", **size))
    return out
    low, high = f"{metric}_ci95_low", f"{metric}_ci95_high"
    points, skipped = [], []
    for label, (_, r) in zip(labels, rows.iterrows()):
        x, y = _number(r[LATENCY_COLUMN]), _number(r[metric])
        if x is None or y is None:
            skipped.append(f"{label} ({'no step latency recorded' if x is None else metric + ' undefined'})")
            continue
        bounds = (_number(r[low]), _number(r[high])) if low in rows.columns and high in rows.columns else None
        points.append((label, x, y, bounds if bounds and None not in bounds else None))
    if not points:
        out.append(FigureFile(title=title_l, file=None, alt="",
                              missing=f"no run of this group has both {metric} and a recorded step latency"))
        return out
    size = _save(accuracy_latency_figure(points, metric=metric, title=title, colors=colors), folder / name)
    out.append(FigureFile(title=title_l, file=f"{folder.name}/{name}",
                          alt=f"{metric} against median step latency of the {len(points)} runs of group {group}",
                          caption=("Not plotted: " + "; ".join(skipped)) if skipped else "", **size))
    return out
