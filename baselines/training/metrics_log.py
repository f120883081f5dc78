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


def write_csv(history: Sequence[dict[str, float]], path: str | os.PathLike[str]) -> Path:
    """Write one row per epoch (columns in first-seen order) to ``path`` via a temp file + rename."""
    path = Path(path)
    frame = pd.DataFrame(list(history))
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")
    return path


def plot_curves(history: Sequence[dict[str, float]], path: str | os.PathLike[str], *, title: str,
                left: Sequence[str], right: Sequence[str] = ()) -> Path:
    """Plot ``left`` columns (e.g. losses) and ``right`` columns (e.g. accuracies) against the epoch."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    frame = pd.DataFrame(list(history))
    path = Path(path)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    x = frame["epoch"] if "epoch" in frame else range(len(frame))
    for col in left:
        if col in frame:
            ax.plot(x, frame[col], marker="o", label=col)
    from matplotlib.ticker import MaxNLocator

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
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return path
