"""The leaderboard figure's accuracy-vs-latency panels: a point per row with its interval, the Pareto front,
plain-text labels."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placebench import leaderboard as LB
from placebench.plots import build_leaderboard_figure, leaderboard_figure, pareto_front
from placebench.report import Report

N = 40


def _save(root, name: str, *, seed: int, accuracy: float, p50: float | None, dataset: str = "toy"):
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(N):
        right = rng.random() < accuracy
        recs.append({"episode": 0, "query": i, "answer": i if right else (i + N // 2) % N,
                     "confidence": float(rng.random() + right), "positives": [i]})
    md = {"localizer": {"name": name}, "dataset": {"name": dataset, "fingerprint": f"fp-{dataset}"},
          "protocol": {"name": "full"}}
    if p50 is not None:
        md["timings"] = {"step_latency_ms": {"p50": p50}}
    Report.from_records(recs, n_db=N, metadata=md).save(root / f"{dataset}-{name}")


def test_pareto_front_keeps_the_rows_no_other_beats_on_both_axes():
    latency = [1.0, 2.0, 3.0, 0.5, math.nan, 2.0]
    accuracy = [0.5, 0.7, 0.6, 0.2, 0.99, 0.7]
    assert pareto_front(latency, accuracy) == [3, 0, 1]  # 2 is slower and worse than 1; 5 ties 1; NaN never
    assert pareto_front([], []) == []


def test_each_group_gets_a_latency_panel_with_points_intervals_and_plain_labels(tmp_path):
    _save(tmp_path, "fast $cheap$", seed=1, accuracy=0.4, p50=0.5)
    _save(tmp_path, "slow-good", seed=2, accuracy=0.9, p50=20.0)
    _save(tmp_path, "slow-bad", seed=3, accuracy=0.3, p50=30.0)
    _save(tmp_path, "untimed", seed=4, accuracy=0.6, p50=None)
    _save(tmp_path, "other", seed=5, accuracy=0.6, p50=2.0, dataset="second")
    runs = LB.load_runs([tmp_path])
    table = LB.build_table(runs, metrics=["max_f1", "auprc"])
    fig = build_leaderboard_figure(runs, table)
    panels = [ax for ax in fig.axes if ax.get_xlabel() == "step latency p50 (ms)"]
    assert len(panels) == 2
    toy = next(ax for ax in panels if ax.get_title().startswith("toy"))
    assert "1 row(s) without a latency or max_f1: not shown" in toy.get_title()
    assert toy.get_xscale() == "log"  # 0.5 .. 30 ms
    fig.canvas.draw()
    ticks = [t.get_text() for t in toy.get_xticklabels() if t.get_text()]
    assert ticks and not any("$" in t for t in ticks)  # plain numbers, not mathtext drawn raw
    marks = sorted(t.get_text() for t in toy.texts)
    ranks = dict(zip(table["localizer"], table["rank"]))
    assert marks == sorted(f"#{ranks[n]}" for n in ("fast $cheap$", "slow-good", "slow-bad"))
    front = [line for line in toy.get_lines() if line.get_linestyle() == "--"]
    assert len(front) == 1  # the Pareto front: the fast one, then the slow good one
    rows = table[table["group"] == "toy"].set_index("localizer")
    assert list(front[0].get_xdata()) == [0.5, 20.0]
    assert list(front[0].get_ydata()) == [rows.at["fast $cheap$", "max_f1"], rows.at["slow-good", "max_f1"]]
    # the error bars are the rows' 95% intervals
    segments = [seg for c in toy.collections for seg in c.get_segments()]
    lo, hi = rows.at["slow-good", "max_f1_ci95_low"], rows.at["slow-good", "max_f1_ci95_high"]
    assert any(np.allclose(seg, [[20.0, lo], [20.0, hi]]) for seg in segments)
    # names with "$" are drawn as typed (no mathtext) in every legend, tick label and mark
    texts = [t for ax in fig.axes for t in (*ax.texts, *ax.get_yticklabels(),
                                             *(ax.get_legend().get_texts() if ax.get_legend() else []))]
    dollars = [t for t in texts if "$" in t.get_text()]
    assert dollars and not any(t.get_parse_math() for t in dollars)
    png = leaderboard_figure(runs, table, tmp_path / "lb.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("bootstrap", [0, 1000])
def test_the_figure_works_with_and_without_intervals(tmp_path, bootstrap):
    _save(tmp_path, "a", seed=1, accuracy=0.4, p50=1.0)
    _save(tmp_path, "b", seed=2, accuracy=0.8, p50=2.0)
    runs = LB.load_runs([tmp_path])
    table = LB.build_table(runs, bootstrap=bootstrap)
    fig = build_leaderboard_figure(runs, table)
    panel = next(ax for ax in fig.axes if ax.get_xlabel() == "step latency p50 (ms)")
    assert panel.get_xscale() == "linear" and len(panel.texts) == 2
