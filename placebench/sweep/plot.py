"""The sweep's figure: a PR-curve panel per comparable group and a bar chart of ``max_f1``, one column.

It is :func:`placebench.plots.draw_pr_curves` and :func:`placebench.plots.draw_metric_bars` laid out for a
sweep: curves are labelled by what distinguishes the cells (the localizer and the values of the spec's
axes, ``pixel-nn seed=1``) instead of by their long directory names, and panels are stacked one above the
other, wide enough for the legend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from placebench.report import Report
from placebench.sweep.cells import Cell

__all__ = ["cell_labels", "sweep_figure"]


def _value(cell: Cell, key: str) -> Any:
    head, _, field = key.partition(".")
    value = getattr(cell, head)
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


def sweep_figure(runs: Sequence[tuple[Path, Report]], table: pd.DataFrame, labels: Mapping[str, str],
                 path: str | Path, *, metric: str = "max_f1") -> Path:
    """Write the figure (atomically) to ``path``; ``labels`` maps a run directory's name to its curve label."""
    import matplotlib
    from matplotlib.figure import Figure

    from placebench.atomic import atomic_path
    from placebench.plots import draw_metric_bars, draw_pr_curves

    by_dir = {str(d): r for d, r in runs}
    groups = list(dict.fromkeys(table["group"]))
    names = [labels.get(Path(str(r)).name, Path(str(r)).name) for r in table["run"]]
    cycle = list(matplotlib.rcParams["axes.prop_cycle"].by_key()["color"])
    colours = {name: cycle[k % len(cycle)] for k, name in enumerate(dict.fromkeys(names))}
    heights = [4.2] * len(groups) + [max(2.5, 0.32 * len(table) + 1.2)]
    fig = Figure(figsize=(9.5, sum(heights)))
    axes = fig.subplots(len(heights), 1, squeeze=False, gridspec_kw={"height_ratios": heights})[:, 0]
    for ax, group in zip(axes, groups):
        rows = [(name, by_dir[str(run)]) for name, run, g in zip(names, table["run"], table["group"]) if g == group]
        first = table[table["group"] == group].iloc[0]
        draw_pr_curves(ax, rows, colors=colours, title=f"{group}: {first['ground_truth']}, protocol "
                                                         f"{first['protocol']}")
        if len(rows) <= 4:  # a short legend fits beside the curves
            ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize="small", frameon=False)
    draw_metric_bars(axes[-1], table.assign(localizer=names, run=table["run"]), metric)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:  # a bare Figure renders with Agg; no pyplot state
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    return Path(path)
