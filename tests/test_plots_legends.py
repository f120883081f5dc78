"""The leaderboard and sweep figures keep every legend inside the image and off every plot, however long the
labels."""

from __future__ import annotations

import numpy as np
import pytest

from placebench import leaderboard as LB
from placebench.plots import build_leaderboard_figure, fit_label, fit_labels, leaderboard_figure
from placebench.report import Report

N = 30


def _runs(root, n_groups: int, n_runs: int, long: bool):
    dirs = []
    for g in range(n_groups):
        for k in range(n_runs):
            rng = np.random.default_rng(k + 10 * g)
            recs = []
            for i in range(N):
                right = rng.random() > 0.08 * k
                answer = i if right else (i + N // 2) % N
                recs.append({"episode": 0, "query": i, "answer": answer, "confidence": float(rng.random() + right),
                             "ranking": [answer], "positives": [i]})
            name = (f"{'WIDE-LOCALIZER-NAME-IN-CAPITALS' if k % 2 else 'my-long-localizer-name-with-a-checkpoint'}"
                    f"-description-variant-{k:02d}") if long else f"loc{k}"
            dataset = f"a-dataset-with-a-long-descriptive-name-number-{g}" if long else f"ds{g}"
            md = {"localizer": {"name": name}, "dataset": {"name": dataset, "fingerprint": f"fp{g}"},
                  "protocol": {"name": "full"}}
            d = root / f"g{g}-r{k}"
            Report.from_records(recs, n_db=N, metadata=md).save(d)
            dirs.append(d)
    runs = LB.load_runs(dirs)
    return runs, LB.build_table(runs)


def _parts(ax, renderer):
    """The panel itself, its two axes (ticks, tick labels, axis label) and its title."""
    boxes = [ax.get_window_extent(renderer), ax.title.get_window_extent(renderer)]
    boxes += [b for b in (ax.xaxis.get_tightbbox(renderer), ax.yaxis.get_tightbbox(renderer)) if b is not None]
    return boxes


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 - 0.5 and b.x0 < a.x1 - 0.5 and a.y0 < b.y1 - 0.5 and b.y0 < a.y1 - 0.5


def _sweep_figure(runs, table):
    from placebench.sweep.plot import build_sweep_figure

    labels = {d.name: f"{r.localizer} seed={k} preset=some-long-preset-name-{k}" for k, (d, r) in enumerate(runs)}
    return build_sweep_figure(runs, table, labels)


@pytest.mark.parametrize("build", [build_leaderboard_figure, _sweep_figure], ids=["leaderboard", "sweep"])
@pytest.mark.parametrize(("n_groups", "n_runs", "long"), [(1, 10, True), (2, 10, True), (3, 10, True),
                                                          (1, 2, False), (2, 6, False)])
def test_legends_lie_inside_the_figure_and_cover_no_plot(tmp_path, n_groups, n_runs, long, build):
    runs, table = _runs(tmp_path, n_groups, n_runs, long)
    fig = build(runs, table)
    renderer = fig.canvas.get_renderer()
    fig.draw(renderer)  # the constrained layout is computed on draw
    page = fig.bbox
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    plots = [ax for ax in fig.axes if ax.axison]
    panels_per_group = 2 if build is build_leaderboard_figure else 1  # PR curves (+ accuracy vs latency)
    assert len(legends) == n_groups and len(plots) == panels_per_group * n_groups + 1
    for legend in legends:
        box = legend.get_window_extent(renderer)
        assert page.x0 <= box.x0 and box.x1 <= page.x1 and page.y0 <= box.y0 and box.y1 <= page.y1, (box, page)
        for ax in plots:  # not over any panel, nor over its tick labels, axis labels and title
            assert not any(_overlap(box, part) for part in _parts(ax, renderer)), (box, ax.get_title())
        texts = [t.get_text() for t in legend.get_texts()]
        assert len(set(texts)) == len(texts) and all(max(map(len, t.split("\n"))) <= 40 for t in texts)
    for a in plots:  # the panels do not overlap each other either
        for b in plots:
            if a is not b:
                assert not _overlap(a.get_window_extent(renderer), b.get_window_extent(renderer))
    if build is build_leaderboard_figure:
        png = leaderboard_figure(runs, table, tmp_path / "lb.png")
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_long_labels_are_wrapped_then_shortened_in_the_middle_and_stay_distinct():
    text = "another-localizer-variant-07-trained-on-pitts30k-with-pca-whitening-4096-dims-and-more-words-here"
    fitted = fit_label(text, width=30, max_lines=3)
    lines = fitted.split("\n")
    assert len(lines) == 3 and all(len(line) <= 30 for line in lines)
    assert lines[0].startswith("another-localizer") and lines[-1].startswith("\u2026") and text.endswith(lines[-1][1:])
    assert fit_label("pixel-nn") == "pixel-nn"
    a, b = text + "-run-1-of-the-same-family-x", text[:-10] + "ZZ" + text[-8:] + "-run-1-of-the-same-family-x"
    assert fit_label(a, 30, 3) == fit_label(b, 30, 3)  # the same start and end ...
    fa, fb = fit_labels([a, b], 30, 3)
    assert fa != fb and "\u2026" not in fa and "\u2026" not in fb  # ... so both are shown in full
