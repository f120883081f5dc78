"""Per-epoch metrics: a CSV rewritten atomically after each epoch, and a plotted training curve.

(Named ``metrics_log`` rather than ``logging`` so that running a script from this folder never shadows the
standard library's ``logging``.)
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from placebench.atomic import atomic_path

#: wall-clock columns of a history row: written beside the metrics (:func:`timing_path`), never into them, so
#: that two runs with the same seed and inputs give byte-identical metrics CSVs
TIMING_COLUMNS = ("seconds",)


def timing_path(path: str | os.PathLike[str]) -> Path:
    """Where :func:`write_csv` puts the wall-clock columns of ``path``: ``scene_metrics.csv`` ->
    ``scene_timing.csv`` (any other name: ``<stem>_timing.csv``)."""
    path = Path(path)
    stem = path.stem[: -len("_metrics")] if path.stem.endswith("_metrics") else path.stem
    return path.with_name(f"{stem}_timing.csv")


def split_timing(history: Sequence[dict[str, float]]) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
    """``(metrics, timing)``: each row without the :data:`TIMING_COLUMNS`, and each row's epoch with them."""
    metrics = [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in history]
    timing = [{k: v for k, v in row.items() if k in TIMING_COLUMNS or k == "epoch"} for row in history]
    return metrics, timing


def write_csv(history: Sequence[dict[str, float]], path: str | os.PathLike[str]) -> Path:
    """Write one row per epoch (columns in first-seen order) to ``path`` via a temp file + rename.

    The metrics go to ``path`` without the :data:`TIMING_COLUMNS`; those (with the epoch) go to
    :func:`timing_path`, so the metrics file depends only on the seed and the inputs.
    """
    path = Path(path)
    frame = pd.DataFrame(list(history))
    timing = [c for c in TIMING_COLUMNS if c in frame]
    with atomic_path(path) as tmp:
        frame.drop(columns=timing).to_csv(tmp, index=False, float_format="%.6g")
    if timing:
        keep = (["epoch"] if "epoch" in frame else []) + timing
        with atomic_path(timing_path(path)) as tmp:
            frame[keep].to_csv(tmp, index=False, float_format="%.6g")
    return path


def _draw_panel(ax, history: Sequence[dict[str, float]], *, title: str, left: Sequence[str],
                right: Sequence[str]) -> None:
    """One stage's curves on ``ax``: ``left`` columns on its axis, ``right`` ones (fractions) on a twin axis."""
    from matplotlib.ticker import MaxNLocator

    frame = pd.DataFrame(list(history))
    x = frame["epoch"] if "epoch" in frame else range(len(frame))
    for col in left:
        if col in frame:
            ax.plot(x, frame[col], marker="o", label=col)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("epoch")
    ax.set_ylabel(", ".join(c for c in left if c in frame))
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if any(c in frame for c in right):
        ax2 = ax.twinx()
        for k, col in enumerate(c for c in right if c in frame):
            ax2.plot(x, frame[col], marker="s", linestyle="--", color=f"C{k + len(left)}", label=col)
        ax2.set_ylim(0, 1.02)
        ax2.set_ylabel("fraction")
        h2, l2 = ax2.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    ax.legend(handles, labels, loc="best", fontsize=8)
    ax.set_title(title)


def plot_panels(panels: Sequence[dict], path: str | os.PathLike[str]) -> Path:
    """Side-by-side curves, one panel per ``dict(history=..., title=..., left=[...], right=[...])``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, axes = plt.subplots(1, len(panels), figsize=(7 * len(panels), 4), dpi=110, squeeze=False)
    try:
        for ax, panel in zip(axes[0], panels):
            _draw_panel(ax, panel["history"], title=panel["title"], left=panel["left"], right=panel.get("right", ()))
        fig.tight_layout()
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return path


def plot_curves(history: Sequence[dict[str, float]], path: str | os.PathLike[str], *, title: str,
                left: Sequence[str], right: Sequence[str] = ()) -> Path:
    """Plot ``left`` columns (e.g. losses) and ``right`` columns (e.g. accuracies) against the epoch."""
    return plot_panels([{"history": history, "title": title, "left": left, "right": right}], path)
