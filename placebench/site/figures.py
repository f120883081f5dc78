"""The page's figures, one pair per comparable group: the PR curves (:func:`placebench.plots.draw_pr_curves`)
and accuracy against latency (a metric against the median step latency, ``step_ms_p50``).

Curves and points are labelled ``"<rank>. <label>"``, the rank being the row's in the page's first order, so
a reader finds a curve's row in the table. Every text is drawn literally (:func:`placebench.plots.plain_text`:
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
              recall: str = "standard") -> Any:
    """The PR curves of one group's rows (``(label, reports)``), legend to the right.

    Rows of one run each: :func:`placebench.plots.draw_pr_curves` (the legend gives each run's max F1 and
    AUPRC). A row that averages several runs draws each of its runs' curves in the row's colour, one legend
    entry saying how many (a mean has no PR curve of its own; its numbers are in the table).
    """
    from placebench.plots import _RECALLS, _text_size, draw_pr_curves, fit_labels, legend_entries

    if all(len(reports) == 1 for _, reports in members):
        single = [(label, reports[0]) for label, reports in members]
        lines = _text_size(legend_entries(single, recall=recall))[1]
        fig = _figure(7.5, max(3.8, 0.19 * lines + 1.0))
        ax = fig.add_subplot()
        draw_pr_curves(ax, single, recall=recall, title=title, colors=colors, legend="right")
        return fig
    attr, xlabel = _RECALLS[recall]
    entries = [f"{shown} ({len(reports)} runs)" if len(reports) > 1 else shown
               for shown, (_, reports) in zip(fit_labels([label for label, _ in members]), members)]
    fig = _figure(7.5, max(3.8, 0.19 * _text_size(entries)[1] + 1.0))
    ax = fig.add_subplot()
    for (label, reports), entry in zip(members, entries):
        for j, report in enumerate(reports):
            curve = report.pr_curve()
            ax.plot(getattr(curve, attr), curve.precision, linewidth=1.3, alpha=1.0 if len(reports) == 1 else 0.6,
                    label=entry if j == 0 else "_nolegend_", **({"color": colors[label]} if label in colors else {}))
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("precision")
    ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize="medium")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small", frameon=False, borderaxespad=0.0)
    return fig


@plain_text
def accuracy_latency_figure(points: Sequence[tuple[str, float, float, tuple[float, float] | None]], *,
                            metric: str, title: str, colors: Mapping[str, str]) -> Any:
    """``metric`` (y) against the median step latency in ms (x, log scale when it spans more than 20x) of
    one group's runs: ``(label, latency_ms, value, interval or None)``; an interval draws an error bar."""
    from placebench.plots import fit_labels

    fig = _figure(7.5, max(3.6, 0.19 * len(points) + 1.2))
    ax = fig.add_subplot()
    labels = fit_labels([p[0] for p in points])
    for (label, x, y, interval), shown in zip(points, labels):
        style = {"color": colors[label]} if label in colors else {}
        if interval is not None:
            ax.errorbar([x], [y], yerr=[[y - interval[0]], [interval[1] - y]], fmt="o", capsize=3, label=shown,
                        **style)
        else:
            ax.plot([x], [y], "o", markersize=7, label=shown, **style)
    xs = [p[1] for p in points]
    if xs and min(xs) > 0 and max(xs) / min(xs) > 20:
        from matplotlib.ticker import FuncFormatter, NullFormatter

        ax.set_xscale("log")  # ticks as plain numbers (0.1, 1, 10): under plain text, 10^k would print raw
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("median step latency (ms), lower is better")
    ax.set_ylabel(metric)
    ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize="medium")
    if points:
        ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small", frameon=False,
                  borderaxespad=0.0, numpoints=1)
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

    from placebench.plots import run_labels

    by_dir = {str(d): r for d, r in runs}
    rows = table.assign(plot_label=run_labels(table))
    rows = rows[rows["group"] == group]
    cycle = list(matplotlib.rcParams["axes.prop_cycle"].by_key()["color"])
    labels = [f"{r['rank']}. {r['plot_label']}" for _, r in rows.iterrows()]
    colors = {label: cycle[k % len(cycle)] for k, label in enumerate(labels)}
    first = rows.iloc[0]
    title = f"{group}: {first['ground_truth']}, protocol {first['protocol']}"
    out: list[FigureFile] = []

    from placebench.site.page import row_runs

    members, without = [], []
    for label, (_, r) in zip(labels, rows.iterrows()):
        reports = [by_dir[m] for m in row_runs(table, str(r["run"])) if m in by_dir]
        if reports:
            members.append((label, reports))
        else:
            without.append(label)
    name = f"{stem}-pr.png"
    if members:
        size = _save(pr_figure(members, title=title, colors=colors, recall=recall), folder / name)
        out.append(FigureFile(title="Precision-recall curves", file=f"{folder.name}/{name}",
                              alt=f"Precision-recall curves of the {len(members)} runs of group {group}",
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
