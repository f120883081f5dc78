"""The sweep's figure: a PR-curve panel per comparable group and a bar chart of ``max_f1``, one column.

It is :func:`placebench.plots.draw_pr_curves` and :func:`placebench.plots.draw_metric_bars` laid out for a
sweep: curves are labelled by what distinguishes the cells (the localizer and the values of the spec's
axes, ``pixel-nn seed=1``) instead of by their long directory names, and panels are stacked one above the
other, each with its legend to its right (a constrained layout makes room for it).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from placebench.plots import plain_text
from placebench.report import Report
from placebench.sweep.cells import Cell

__all__ = ["build_sweep_figure", "cell_labels", "sweep_figure"]


def _value(cell: Cell, key: str) -> Any:
    head, _, field = key.partition(".")
    value = getattr(cell, "reset_seed" if head == "seed" else head)  # "seed": reset_seed's deprecated spelling
    return value.get(field) if field else value


def cell_labels(cells: Sequence[Cell], axes: Sequence[str]) -> dict[str, str]:
    """Cell id -> ``"<localizer> key=value ..."`` over the axes other than ``localizer`` (unique per cell)."""
    out = {}
    for cell in cells:
        parts = [cell.localizer.rsplit(":", 1)[-1]]
        parts += [f"{k.rsplit('.', 1)[-1]}={_value(cell, k)}" for k in axes if k != "localizer"]
        out[cell.id] = " ".join(parts)
    if len(set(out.values())) < len(out):  # axes that do not tell cells apart: fall back to the ids
        out = {c.id: f"{c.localizer.rsplit(':', 1)[-1]} ({c.id})" for c in cells}
    return out


@plain_text
def build_sweep_figure(runs: Sequence[tuple[Path, Report]], table: pd.DataFrame, labels: Mapping[str, str], *,
                       metric: str = "max_f1") -> Any:
    """The figure of :func:`sweep_figure`, not saved: one column, a PR panel per comparable group with its
    legend to its right (long labels wrapped, :func:`placebench.plots.fit_label`), the bar chart below; a
    constrained layout makes room for every legend and label, so none covers a plot or leaves the figure."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from placebench.plots import _text_size, draw_metric_bars, draw_pr_curves, fit_labels, legend_entries

    by_dir = {str(d): r for d, r in runs}
    groups = list(dict.fromkeys(table["group"]))
    names = [labels.get(Path(str(r)).name, Path(str(r)).name) for r in table["run"]]
    cycle = list(matplotlib.rcParams["axes.prop_cycle"].by_key()["color"])
    colours = {name: cycle[k % len(cycle)] for k, name in enumerate(dict.fromkeys(names))}
    members = {group: [(name, by_dir[str(run)]) for name, run, g in zip(names, table["run"], table["group"])
                       if g == group] for group in groups}
    heights = [max(4.2, 0.19 * _text_size(legend_entries(members[g]))[1] + 1.0) for g in groups]
    bar_lines = _text_size(fit_labels([f"{n} [{g}]" for n, g in zip(names, table["group"])]))[1]
    heights.append(max(2.5, 0.19 * bar_lines + 0.12 * len(table) + 1.3))
    fig = Figure(figsize=(13.0, sum(heights)), layout="constrained")  # a bare Figure renders with Agg
    axes = fig.subplots(len(heights), 1, squeeze=False, gridspec_kw={"height_ratios": heights})[:, 0]
    for ax, group in zip(axes, groups):
        rows = members[group]
        first = table[table["group"] == group].iloc[0]
        draw_pr_curves(ax, rows, colors=colours, legend="right",
                       title=f"{group}: {first['ground_truth']}, protocol {first['protocol']}")
    draw_metric_bars(axes[-1], table.assign(localizer=names, run=table["run"]), metric)
    FigureCanvasAgg(fig)  # fig.canvas.get_renderer() works (no pyplot, no display)
    return fig


@plain_text
def sweep_figure(runs: Sequence[tuple[Path, Report]], table: pd.DataFrame, labels: Mapping[str, str],
                 path: str | Path, *, metric: str = "max_f1") -> Path:
    """Write the figure (:func:`build_sweep_figure`, atomically) to ``path``; ``labels`` maps a run
    directory's name to its curve label."""
    from placebench.atomic import atomic_path

    fig = build_sweep_figure(runs, table, labels, metric=metric)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    return Path(path)
