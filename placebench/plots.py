"""Figures for saved runs: PR curves overlaid per comparable group, and a bar chart of one metric.

Figures are bare ``matplotlib.figure.Figure`` objects rendered by the non-interactive Agg canvas (no display,
no pyplot global state); PNG files are written atomically (temporary file + ``os.replace``).
"""

from __future__ import annotations

import functools
import math
import os
from collections.abc import Callable, Mapping, Sequence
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


#: characters per line of a legend entry or a bar label, and lines per label, before a label is shortened
LABEL_WIDTH, LABEL_LINES = 40, 3
_ELLIPSIS = "\u2026"


def fit_label(text: str, width: int = LABEL_WIDTH, max_lines: int = LABEL_LINES) -> str:
    """``text`` wrapped to lines of at most ``width`` characters (breaking at spaces and after hyphens);
    when that takes more than ``max_lines`` lines, the middle is left out: the first ``max_lines - 1``
    lines, then an ellipsis and the end of the text, which is where runs of one family differ
    (``...-checkpoint-07``)."""
    import textwrap

    lines = textwrap.wrap(text, width, break_on_hyphens=True, break_long_words=True) or [""]
    if len(lines) <= max_lines:
        return "\n".join(lines)
    tail = text[-(width - 1):].lstrip()
    return "\n".join([*lines[:max_lines - 1], _ELLIPSIS + tail])


def fit_labels(texts: Sequence[str], width: int = LABEL_WIDTH, max_lines: int = LABEL_LINES) -> list[str]:
    """:func:`fit_label` of each text, kept distinct: texts that would shorten to the same label are
    wrapped in full instead (every line kept), so no two runs share a legend entry."""
    fitted = [fit_label(t, width, max_lines) for t in texts]
    clash = {f for f in fitted if sum(1 for g in fitted if g == f) > 1}
    return [fit_label(t, width, 10**6) if f in clash else f for t, f in zip(texts, fitted)]


def _text_size(labels: Sequence[str]) -> tuple[int, int]:
    """(longest line in characters, total lines) of ``labels``."""
    lines = [line for label in labels for line in label.split("\n")]
    return max((len(line) for line in lines), default=0), len(lines)


def legend_entries(runs: Sequence[tuple[str, Report]], *, recall: str = "standard") -> list[str]:
    """The legend text of each run of :func:`draw_pr_curves`: its label fitted (:func:`fit_labels`) and
    ``(max F1 .., AUPRC ..)``, on the label's last line when it fits there, else on a line of its own."""
    if recall not in _RECALLS:
        raise ReportError(f"recall must be one of {sorted(_RECALLS)}, got {recall!r}")
    out = []
    for label, (_, report) in zip(fit_labels([label for label, _ in runs]), runs):
        s = report.summary
        f1, area = (s["max_f1"], s["auprc"]) if recall == "standard" else (s["max_f1_paper"], s["auprc_paper"])
        stats = f"(max F1 {f1:.2f}, AUPRC {area:.2f})"
        last = label.rsplit("\n", 1)[-1]
        out.append(f"{label} {stats}" if len(last) + 1 + len(stats) <= LABEL_WIDTH else f"{label}\n{stats}")
    return out


def draw_pr_curves(ax: Any, runs: Sequence[tuple[str, Report]], *, recall: str = "standard",
                   title: str = "", colors: Mapping[str, str] | None = None, legend: str = "auto") -> None:
    """Draw each run's PR curve (anchor included) on ``ax``; the legend shows max-F1 and AUPRC.

    ``colors`` maps labels to matplotlib colours (the leaderboard figure gives a localizer the same colour
    in every panel); unlisted labels take the axes' colour cycle. Long labels are wrapped and, beyond
    :data:`LABEL_LINES` lines, shortened in the middle (:func:`fit_label`). ``legend``: ``"right"`` puts it
    outside the panel, to its right (a constrained-layout figure makes room for it, so it covers nothing);
    ``"auto"`` inside the panel, or below it for more than :data:`LEGEND_INSIDE_MAX` runs.
    """
    if legend not in ("auto", "right"):
        raise ReportError(f"legend must be 'auto' or 'right', got {legend!r}")
    entries = legend_entries(runs, recall=recall)
    attr, xlabel = _RECALLS[recall]
    for (label, report), entry in zip(runs, entries):
        curve = report.pr_curve()
        style = {"color": colors[label]} if colors and label in colors else {}
        ax.plot(getattr(curve, attr), curve.precision, marker="." if len(curve) < 60 else None, linewidth=1.5,
                label=entry, **style)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("precision")
    ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize="medium")
    if legend == "right":
        if runs:
            ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small", frameon=False, borderaxespad=0.0)
    elif len(runs) > LEGEND_INSIDE_MAX:  # below the panel, so it never hides the curves' top-left corner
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
    labels = fit_labels([f"{name} [{r.group}]" for name, r in zip(names, table.itertuples())])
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


#: inches per character of a "small" legend / tick label (DejaVu Sans at 8.33 pt, generous), per line, and
#: the legend handle's width
_CHAR_IN, _LINE_IN, _HANDLE_IN = 0.072, 0.19, 0.75


def plain_text(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Run ``fn`` (which builds or saves a figure) under :data:`placebench.display.PLAIN_TEXT`: every label
    it creates is drawn as the literal text, so a ``$...$`` in a dataset or localizer name is neither parsed
    as mathtext (a malformed expression would crash the plot) nor rendered as maths."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        import matplotlib

        from placebench.display import PLAIN_TEXT

        with matplotlib.rc_context(PLAIN_TEXT):
            return fn(*args, **kwargs)

    return wrapper


@plain_text
def build_leaderboard_figure(runs: Sequence[tuple[Path, Report]], table: pd.DataFrame, *, metric: str = "max_f1",
                             recall: str = "standard") -> Any:
    """The figure of :func:`leaderboard_figure`, not saved (a ``matplotlib.figure.Figure``).

    Layout (constrained, so the space of every legend, tick label and title is measured, not guessed): a
    PR panel per comparable group, two per row, each with its legend to its right (entries wrapped and
    shortened by :func:`fit_label`); the bar chart of ``metric`` spans the bottom row, as tall as its
    (wrapped) labels need. However long the localizer and dataset names, no legend runs off the figure or
    covers a plot.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    by_dir = {str(d): r for d, r in runs}
    table = table.assign(plot_label=run_labels(table))
    groups = list(dict.fromkeys(table["group"]))
    cycle = _colour_cycle()
    colors = {label: cycle[k % len(cycle)] for k, label in enumerate(dict.fromkeys(table["plot_label"]))}
    members = {g: [(r.plot_label, by_dir[r.run]) for r in table[table["group"] == g].itertuples()] for g in groups}
    sizes = {g: _text_size(legend_entries(members[g], recall=recall)) for g in groups}
    cols = 1 if len(groups) <= 1 else 2
    rows = math.ceil(len(groups) / cols) if groups else 0
    legend_w = _CHAR_IN * max((w for w, _ in sizes.values()), default=0) + _HANDLE_IN
    row_h = [max(4.4, _LINE_IN * max(sizes[g][1] for g in groups[r * cols:(r + 1) * cols]) + 1.0)
             for r in range(rows)]
    bar_w, bar_lines = _text_size(fit_labels([f"{name} [{g}]" for name, g in zip(run_labels(table), table["group"])]))
    bar_h = max(2.6, _LINE_IN * bar_lines + 0.12 * len(table) + 1.3)
    width = max(cols * (5.6 + legend_w), _CHAR_IN * bar_w + 6.0)
    fig = Figure(figsize=(width, sum(row_h) + bar_h), layout="constrained")  # a bare Figure renders with Agg
    grid = fig.add_gridspec(rows + 1, cols, height_ratios=[*row_h, bar_h])
    for k, group in enumerate(groups):
        r, c = divmod(k, cols)
        first = table[table["group"] == group].iloc[0]
        draw_pr_curves(fig.add_subplot(grid[r, c]), members[group], recall=recall, colors=colors, legend="right",
                       title=f"{group}\n{first['ground_truth']}, protocol {first['protocol']}")
    draw_metric_bars(fig.add_subplot(grid[rows, :]), table, metric)
    FigureCanvasAgg(fig)  # fig.canvas.get_renderer() works (no pyplot, no display)
    return fig


@plain_text
def leaderboard_figure(runs: Sequence[tuple[Path, Report]], table: pd.DataFrame, path: str | os.PathLike[str], *,
                       metric: str = "max_f1", recall: str = "standard") -> Path:
    """One PNG: a PR-curve panel per comparable group (runs overlaid) and a bar chart of ``metric``
    (:func:`build_leaderboard_figure`).

    ``runs`` are the ``(directory, Report)`` pairs the leaderboard ``table`` was built from (its ``run``
    column names the directories). Returns the written path.
    """
    return _save(build_leaderboard_figure(runs, table, metric=metric, recall=recall), path)


__all__ = ["build_leaderboard_figure", "draw_metric_bars", "draw_pr_curves", "fit_label", "fit_labels",
           "leaderboard_figure", "legend_entries", "plain_text", "run_labels"]
