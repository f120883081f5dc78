"""Saved reports for the leaderboard-site tests: small, generated here, with the metadata a real run records."""

from __future__ import annotations

from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from placebench.report import Report

N = 30


def save_run(root: Path, name: str, *, error_rate: float, seed: int, tolerance: int = 2, dataset: str = "toyset",
             fingerprint: str = "fp-1", ranking_k: int = 20, latency_ms: float | None = 1.5,
             folder: str | None = None) -> Path:
    """A report of ``name`` on a toy dataset: wrong answers at ``error_rate``, a ranking of ``ranking_k``
    (under 10: Recall@10 is undefined), ``latency_ms`` as the median step latency (``None``: no timings)."""
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(N):
        right = rng.random() > error_rate
        answer = i if right else (i + N // 2) % N
        recs.append({"episode": 0, "query": i, "answer": answer,
                     "confidence": float(rng.random() + (1.0 if right else 0.0)),
                     "ranking": [answer, *((answer + j) % N for j in range(7, 7 + ranking_k - 1))],
                     "positives": list(range(max(0, i - tolerance), min(N, i + tolerance + 1))), "centre": i})
    timings = {} if latency_ms is None else {
        "step_latency_ms": {"p50": latency_ms, "p90": latency_ms * 1.5, "mean": latency_ms * 1.1},
        "steps_ms": {"network": {"p50": latency_ms * 0.6, "p90": latency_ms * 0.8},
                     "search": {"p50": latency_ms * 0.3, "p90": latency_ms * 0.4}}}
    md = {"localizer": {"name": name, "config": {"k": seed, "note": "<b>config</b>"}, "version": "1"},
          "env": {"id": "placebench/Synthetic-v0", "kwargs": {"num_frames": N}},
          "dataset": {"name": dataset, "fingerprint": fingerprint}, "protocol": {"name": "full"},
          "placebench_version": "0.1.0", "timings": timings,
          "machine": {"cpu": "x86_64", "python": "3.11.7", "libraries": {"numpy": "2.0"}}}
    report = Report.from_records(recs, n_db=N, metadata=md, tolerance=tolerance)
    path = root / (folder or f"run-{seed}")
    report.save(path)
    return path


@pytest.fixture
def runs_dir(tmp_path: Path) -> Path:
    """Four runs: three ranked in group toyset#1 (``good``; ``bad``, whose 5-long rankings leave Recall@10
    undefined; a hostile name without recorded latency) and ``good`` again on another ground truth (group
    toyset#2)."""
    root = tmp_path / "runs"
    save_run(root, "good", error_rate=0.05, seed=1, latency_ms=4.0)
    save_run(root, "bad", error_rate=0.6, seed=2, latency_ms=0.5, ranking_k=5)
    save_run(root, "<script>alert(1)</script>", error_rate=0.3, seed=3, latency_ms=None)
    save_run(root, "good", error_rate=0.2, seed=4, latency_ms=2.0, tolerance=5)
    return root


class TableParser(HTMLParser):
    """The leaderboard tables of a page as ``{group id: {"columns": [...], "rows": [[attrs of each cell]]}}``
    (each cell: its attributes plus ``"text"``), and every ``src``/``href`` the page refers to."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, dict] = {}
        self.links: list[str] = []
        self._table: dict | None = None
        self._cell: dict | None = None
        self._in_main = False
        self._depth = 0
        self._nested = 0  # tables inside a leaderboard table (the latency parts in the details)

    def handle_starttag(self, tag: str, attrs: list) -> None:
        a = dict(attrs)
        for key in ("src", "href"):
            if key in a:
                self.links.append(a[key])
        if tag == "table" and "leaderboard" in (a.get("class") or "").split():
            self._table = self.tables.setdefault(a["id"].removesuffix("-table"), {"columns": [], "rows": []})
        elif self._table is None:
            return
        elif tag == "table":
            self._nested += 1
        elif tag == "th" and "data-column" in a:
            self._table["columns"].append(a["data-column"])
        elif tag == "tr" and a.get("class") == "main":
            self._in_main = True
            self._table["rows"].append([])
        elif tag in ("td", "th") and self._in_main and self._cell is None:
            self._cell = {**a, "text": ""}
            self._depth = 0
        elif self._cell is not None:
            self._depth += 1

    def handle_endtag(self, tag: str) -> None:
        if self._table is None:
            return
        if tag == "table" and self._nested:
            self._nested -= 1
            return
        if self._cell is not None and tag in ("td", "th") and self._depth == 0:
            self._table["rows"][-1].append(self._cell)
            self._cell = None
        elif self._cell is not None and self._depth:
            self._depth -= 1
        elif tag == "tr":
            self._in_main = False
        elif tag == "table":
            self._table = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell["text"] += data


def _parse_page(path: Path) -> TableParser:
    parser = TableParser()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


@pytest.fixture(scope="session")
def make_run():
    """:func:`save_run`."""
    return save_run


@pytest.fixture
def parse_page():
    """``parse_page(index.html) -> TableParser``: the page's leaderboard tables and links."""
    return _parse_page
