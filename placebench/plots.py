"""Figures for saved runs: PR curves overlaid per comparable group, accuracy against latency per group, and a
bar chart of one metric.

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


def legend_entries(runs: Sequence[tuple[str, Report]], *, recall: str = "standard",
                   stats: Mapping[str, tuple[float, float]] | None = None) -> list[str]:
    """The legend text of each run of :func:`draw_pr_curves`: its label fitted (:func:`fit_labels`) and
    ``(max F1 .., AUPRC ..)``, on the label's last line when it fits there, else on a line of its own.
    ``stats`` maps a label to the ``(max F1, AUPRC)`` to show instead of its report's (a leaderboard row's
    means over several runs)."""
    if recall not in _RECALLS:
        raise ReportError(f"recall must be one of {sorted(_RECALLS)}, got {recall!r}")
    out = []
    for label, (raw, report) in zip(fit_labels([label for label, _ in runs]), runs):
        s = report.summary
        f1, area = (s["max_f1"], s["auprc"]) if recall == "standard" else (s["max_f1_paper"], s["auprc_paper"])
        if stats and raw in stats:
            f1, area = stats[raw]
        numbers = f"(max F1 {f1:.2f}, AUPRC {area:.2f})"
        last = label.rsplit("\n", 1)[-1]
        out.append(f"{label} {numbers}" if len(last) + 1 + len(numbers) <= LABEL_WIDTH else f"{label}\n{numbers}")
    return out


def draw_pr_curves(ax: Any, runs: Sequence[tuple[str, Report]], *, recall: str = "standard",
                   title: str = "", colors: Mapping[str, str] | None = None, legend: str = "auto",
                   stats: Mapping[str, tuple[float, float]] | None = None,
                   more: Mapping[str, Sequence[Report]] | None = None) -> None:
    """Draw each run's PR curve (anchor included) on ``ax``; the legend shows max-F1 and AUPRC.

    ``colors`` maps labels to matplotlib colours (the leaderboard figure gives a localizer the same colour
    in every panel); unlisted labels take the axes' colour cycle. Long labels are wrapped and, beyond
    :data:`LABEL_LINES` lines, shortened in the middle (:func:`fit_label`). ``legend``: ``"right"`` puts it
    outside the panel, to its right (a constrained-layout figure makes room for it, so it covers nothing);
    ``"auto"`` inside the panel, or below it for more than :data:`LEGEND_INSIDE_MAX` runs. ``stats``: see
    :func:`legend_entries`; ``more`` maps a label to further runs drawn in its colour, thinner and without a
    legend entry of their own (the other routes of a leaderboard row). Every label is plain text.
    """
    if legend not in ("auto", "right"):
        raise ReportError(f"legend must be 'auto' or 'right', got {legend!r}")
    entries = legend_entries(runs, recall=recall, stats=stats)
    attr, xlabel = _RECALLS[recall]
    for (label, report), entry in zip(runs, entries):
        curve = report.pr_curve()
        style = {"color": colors[label]} if colors and label in colors else {}
        (line,) = ax.plot(getattr(curve, attr), curve.precision, marker="." if len(curve) < 60 else None,
                          linewidth=1.5, label=entry, **style)
        for other in (more or {}).get(label, ()):
            extra = other.pr_curve()
            ax.plot(getattr(extra, attr), extra.precision, color=line.get_color(), linewidth=0.7, alpha=0.5)
    ax.set_xlim(-0.02, 1.02)
    ax.set_ylim(-0.02, 1.05)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("precision")
    ax.grid(True, alpha=0.3)
    ax.set_title(title, fontsize="medium", parse_math=False)
    if legend == "right":
        if runs:
            ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize="small", frameon=False, borderaxespad=0.0)
    elif len(runs) > LEGEND_INSIDE_MAX:  # below the panel, so it never hides the curves' top-left corner
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), fontsize="small", frameon=False)
    elif runs:
        ax.legend(loc="best", fontsize="small")
    if ax.get_legend() is not None:
        _plain(ax.get_legend().get_texts())


def _plain(texts: Any) -> None:
    """Draw these matplotlib texts as typed: a ``$`` in a localizer or dataset name is not mathtext."""
    for text in texts:
        text.set_parse_math(False)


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
    lows, highs = table.get(f"{metric}_ci95_low"), table.get(f"{metric}_ci95_high")
    if lows is not None and highs is not None:  # a leaderboard row's 95% interval as an error bar
        have = [i for i, (lo, hi) in enumerate(zip(lows, highs)) if not (math.isnan(lo) or math.isnan(hi))]
        if have:
            ax.errorbar([values[i] for i in have], have, fmt="none", ecolor="black", elinewidth=1, capsize=3,
                        xerr=[[values[i] - lows.iloc[i] for i in have], [highs.iloc[i] - values[i] for i in have]])
    ends = list(values)
    if lows is not None and highs is not None:
        ends = [v if math.isnan(hi) else max(v, float(hi)) for v, hi in zip(values, highs)]
    for bar, v, end in zip(bars, table[metric], ends):
        text = "n/a" if isinstance(v, float) and math.isnan(v) else f"{float(v):.3f}"
        ax.text(end, bar.get_y() + bar.get_height() / 2, f" {text}", va="center", fontsize="small")
    ax.set_yticks(range(len(table)), labels, fontsize="small")
    _plain(ax.get_yticklabels())
    ax.invert_yaxis()
    ax.set_xlabel(metric)
    top = max([1.0, *ends]) if all(0 <= v <= 1 for v in ends) else max(ends or [1.0])
    ax.set_xlim(0, top * 1.15)
    ax.set_title(f"{metric} (colour = comparable group)")
    ax.grid(True, axis="x", alpha=0.3)


def pareto_front(latency: Sequence[float], accuracy: Sequence[float]) -> list[int]:
    """Indices of the points no other point beats on both axes (lower latency and higher accuracy, one of
    them strictly), by increasing latency; points with a NaN coordinate are never on it."""
    points = sorted((x, -y, i) for i, (x, y) in enumerate(zip(latency, accuracy))
                    if not (math.isnan(x) or math.isnan(y)))
    front, best = [], -math.inf
    for _x, neg_y, i in points:
        if -neg_y > best:
            front.append(i)
            best = -neg_y
    return front


def draw_accuracy_latency(ax: Any, rows: pd.DataFrame, labels: Sequence[str], *, metric: str = "max_f1",
                          colors: Mapping[str, str] | None = None, title: str = "",
                          marks: Sequence[str] | None = None) -> None:
    """Each leaderboard row of one group as a point: ``metric`` (its mean; the 95% interval as an error bar
    when the table has ``metric_ci95_low``/``_high``) against ``step_ms_p50`` (the median latency of one
    ``localize()`` step, ms), the Pareto front (no other row both faster and better) as a dashed staircase.
    ``labels`` name the rows (their colours in ``colors``); each point is marked with ``marks`` (e.g. the
    rank, which a legend beside it names) or else its label shortened to its end, as plain text. Rows
    without a latency or a value are counted in the title, not drawn. A log latency axis when the
    latencies span more than 20x."""
    get_metric(metric)
    x = [float(v) for v in rows["step_ms_p50"]]
    y = [float(v) for v in rows[metric]]
    lows = rows.get(f"{metric}_ci95_low")
    highs = rows.get(f"{metric}_ci95_high")
    shown = [i for i in range(len(rows)) if not (math.isnan(x[i]) or math.isnan(y[i]))]
    for k, i in enumerate(shown):
        colour = (colors or {}).get(labels[i])
        lo = float(lows.iloc[i]) if lows is not None else math.nan
        hi = float(highs.iloc[i]) if highs is not None else math.nan
        err = None if math.isnan(lo) or math.isnan(hi) else [[y[i] - lo], [hi - y[i]]]
        ax.errorbar([x[i]], [y[i]], yerr=err, fmt="o", color=colour, ecolor=colour, capsize=3, markersize=5)
        mark = marks[i] if marks is not None else fit_label(labels[i], 24, 1)
        note = ax.annotate(mark, (x[i], y[i]), xytext=(4, 4 if k % 2 == 0 else -11), textcoords="offset points",
                           fontsize="x-small", color=colour)  # alternate above / below: close points stay apart
        note.set_parse_math(False)
    front = pareto_front(x, y)
    if front:
        ax.plot([x[i] for i in front], [y[i] for i in front], drawstyle="steps-post", linestyle="--",
                color="0.4", linewidth=1, zorder=0)
    finite = [x[i] for i in shown if x[i] > 0]
    if finite and max(finite) > 20 * min(finite):
        from matplotlib.ticker import FuncFormatter, NullFormatter

        ax.set_xscale("log")
        # plain numbers (0.1, 1, 10): the log axis's own labels are mathtext, drawn raw under plain text
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
        ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("step latency p50 (ms)")
    ax.set_ylabel(f"{metric} (95% interval)" if lows is not None else metric)
    if all(0 <= v <= 1 for v in (y[i] for i in shown)):
        ax.set_ylim(-0.02, 1.05)
    ax.grid(True, alpha=0.3)
    missing = len(rows) - len(shown)
    extra = f"\n{missing} row(s) without a latency or {metric}: not shown" if missing else ""
    ax.set_title(f"{title}{metric} vs latency (dashed: Pareto front){extra}", fontsize="medium", parse_math=False)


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
    row per comparable group: its PR panel, with its legend to its right (entries wrapped and shortened by
    :func:`fit_label`), and its accuracy-vs-latency panel (:func:`draw_accuracy_latency`: max-F1 against the
    step's p50, the table's metric when max-F1 is not shown); the bar chart of ``metric`` spans the bottom
    row, as tall as its (wrapped) labels need. A row of several runs draws each run's curve (the row's
    first run labelled, with the row's mean max-F1 and AUPRC); however long the names, no legend runs off
    the figure or covers a plot, and every name is drawn as plain text.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from placebench.leaderboard import row_members

    by_dir = {str(d): r for d, r in runs}
    counts = table["runs"] if "runs" in table else [1] * len(table)
    base = [label if n <= 1 else f"{label} ({n} runs)" for label, n in zip(run_labels(table), counts)]
    cycle = _colour_cycle()
    colour_of = {label: cycle[k % len(cycle)] for k, label in enumerate(dict.fromkeys(base))}
    # "#rank label": the latency panel marks each point with its rank, which the PR legend beside it names
    table = table.assign(plot_label=[f"#{r} {label}" for r, label in zip(table["rank"], base)])
    colors = {label: colour_of[b] for label, b in zip(table["plot_label"], base)}
    groups = list(dict.fromkeys(table["group"]))
    members = {g: [(r.plot_label, by_dir[r.run]) for r in table[table["group"] == g].itertuples()] for g in groups}
    stats: dict[str, dict[str, tuple[float, float]]] = {g: {} for g in groups}
    more: dict[str, dict[str, list[Report]]] = {g: {} for g in groups}
    for r in table.itertuples():
        folded = [by_dir[d] for d in row_members(table, r.run) if d in by_dir and d != r.run]
        if folded:
            more[r.group][r.plot_label] = folded
            stats[r.group][r.plot_label] = _row_stats(table, r.Index, recall)
    sizes = {g: _text_size(legend_entries(members[g], recall=recall, stats=stats[g])) for g in groups}
    accuracy = "max_f1" if "max_f1" in table.columns else metric
    legend_w = _CHAR_IN * max((w for w, _ in sizes.values()), default=0) + _HANDLE_IN
    row_h = [max(4.4, _LINE_IN * sizes[g][1] + 1.0) for g in groups]
    bar_w, bar_lines = _text_size(fit_labels([f"{name} [{g}]" for name, g in zip(run_labels(table), table["group"])]))
    bar_h = max(2.6, _LINE_IN * bar_lines + 0.12 * len(table) + 1.3)
    width = max(5.6 + legend_w + 5.6, _CHAR_IN * bar_w + 6.0)
    fig = Figure(figsize=(width, sum(row_h) + bar_h), layout="constrained")  # a bare Figure renders with Agg
    grid = fig.add_gridspec(len(groups) + 1, 2, height_ratios=[*row_h, bar_h],
                            width_ratios=[5.6 + legend_w, 5.6])
    for k, group in enumerate(groups):
        rows = table[table["group"] == group]
        first = rows.iloc[0]
        title = f"{group}\n{first['ground_truth']}, protocol {first['protocol']}"
        draw_pr_curves(fig.add_subplot(grid[k, 0]), members[group], recall=recall, colors=colors, legend="right",
                       title=title, stats=stats[group], more=more[group])
        draw_accuracy_latency(fig.add_subplot(grid[k, 1]), rows, list(rows["plot_label"]), metric=accuracy,
                              colors=colors, title=f"{group}: ", marks=[f"#{r}" for r in rows["rank"]])
    draw_metric_bars(fig.add_subplot(grid[len(groups), :]), table, metric)
    FigureCanvasAgg(fig)  # fig.canvas.get_renderer() works (no pyplot, no display)
    return fig


def _row_stats(table: pd.DataFrame, i: int, recall: str) -> tuple[float, float]:
    """A leaderboard row's mean (max F1, AUPRC) for the PR legend (NaN where the table does not show it)."""
    names = ("max_f1", "auprc") if recall == "standard" else ("max_f1_paper", "auprc_paper")
    return tuple(float(table.at[i, n]) if n in table.columns else math.nan for n in names)  # type: ignore[return-value]


@plain_text
def leaderboard_figure(runs: Sequence[tuple[Path, Report]], table: pd.DataFrame, path: str | os.PathLike[str], *,
                       metric: str = "max_f1", recall: str = "standard") -> Path:
    """One PNG: a PR-curve panel per comparable group (runs overlaid) and a bar chart of ``metric``
    (:func:`build_leaderboard_figure`).

    ``runs`` are the ``(directory, Report)`` pairs the leaderboard ``table`` was built from (its ``run``
    column names the directories). Returns the written path.
    """
    return _save(build_leaderboard_figure(runs, table, metric=metric, recall=recall), path)


__all__ = ["build_leaderboard_figure", "draw_accuracy_latency", "draw_metric_bars", "draw_pr_curves", "fit_label",
           "fit_labels", "leaderboard_figure", "legend_entries", "pareto_front", "plain_text", "run_labels"]
