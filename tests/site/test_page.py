"""The leaderboard page's content: the same rows, order and numbers as ``--format csv``, intervals, escaping,
undefined values with their reasons, and row details from the reports."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import pandas as pd
import pytest

from placebench import leaderboard_table as LB
from placebench.cli.main import main
from placebench.site.page import GROUP_COLUMNS, INTERVAL_SUFFIXES, build_groups
from placebench.site.write import render_page


def csv_records(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    header, *rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    return header, [dict(zip(header, r)) for r in rows]


def expected_text(record: dict[str, str], column: str, numeric: bool) -> str:
    """What the page shows for a CSV cell: the markdown table's text (``.3f``; ``mean [low, high]`` with
    ``.2f`` bounds for a column with a 95% interval; ``-`` when undefined; booleans yes/no; integers and text
    as written)."""
    raw = record[column]
    if raw in ("True", "False") and not numeric:  # a boolean column (curve_complete)
        return {"True": "yes", "False": "no"}[raw]
    if not numeric:
        return raw
    if raw == "":
        return "-"
    text = raw if "." not in raw and "e" not in raw.lower() and "n" not in raw.lower() else format(float(raw), ".3f")
    low, high = record.get(f"{column}_ci95_low", ""), record.get(f"{column}_ci95_high", "")
    return f"{text} [{float(low):.2f}, {float(high):.2f}]" if low != "" and high != "" else text


@pytest.mark.parametrize("sort", ["max_f1", "step_ms_p50", "localizer"])
def test_page_cells_are_the_csv_cells_in_the_csv_order(runs_dir: Path, parse_page, tmp_path: Path, sort: str,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    out, site = tmp_path / "board.csv", tmp_path / "site"
    assert main(["leaderboard", str(runs_dir), "--format", "csv", "-o", str(out), "--sort", sort,
                 "--html", str(site)]) == 0
    assert f"wrote {site / 'index.html'}" in capsys.readouterr().err
    header, records = csv_records(out)
    table_dtypes = pd.read_csv(out).dtypes
    bounds = {f"{c}{s}" for c in header for s in INTERVAL_SUFFIXES if f"{c}_ci95_low" in header
              and f"{c}_ci95_high" in header}
    page = parse_page(site / "index.html")
    groups = list(dict.fromkeys(r["group"] for r in records))
    assert len(page.tables) == len(groups) == 2
    for table, group in zip(page.tables.values(), groups):
        expected = [r for r in records if r["group"] == group]
        constant = {c for c in GROUP_COLUMNS if len({r[c] for r in expected}) == 1}  # stated above the table
        assert table["columns"] == [c for c in header if c not in constant and c not in bounds]
        assert len(table["rows"]) == len(expected)
        for cells, record in zip(table["rows"], expected):
            for column, cell in zip(table["columns"], cells):
                assert cell["data-value"] == record[column], (group, column)
                dtype = table_dtypes[column]  # booleans (curve_complete) are text: True / False
                numeric = pd.api.types.is_numeric_dtype(dtype) and not pd.api.types.is_bool_dtype(dtype)
                assert cell["text"] == expected_text(record, column, numeric), (group, column)
                if f"{column}_ci95_low" in bounds:
                    assert (cell["data-low"], cell["data-high"]) == (record[f"{column}_ci95_low"],
                                                                     record[f"{column}_ci95_high"])
    names = [cells[table["columns"].index("localizer")]["text"] for table in page.tables.values()
             for cells in table["rows"]]
    assert names == [r["localizer"] for r in records]


def test_the_groups_key_is_stated_once_above_the_table(runs_dir: Path) -> None:
    runs = LB.load_runs([runs_dir])
    groups = build_groups(LB.build_table(runs), runs, sort="max_f1")
    assert [g.name for g in groups] == ["toyset#1", "toyset#2"]
    assert dict(groups[1].key) == {"dataset": "toyset", "fingerprint": "fp-1", "ground_truth": "tolerance=5",
                                   "protocol": "full"}
    assert groups[0].row_header == "localizer" and not groups[0].ascending


def test_interval_columns_show_mean_and_bounds_in_one_cell(runs_dir: Path) -> None:
    """The leaderboard's mean, ``_ci95_low``/``_ci95_high`` and ``_std`` columns: one cell per mean,
    ``mean [low, high]`` as the markdown table prints it, the raw numbers kept for sorting; ``_std``, ``runs``
    and ``duplicates`` are columns of their own; a column without both bounds stays as it is."""
    runs = LB.load_runs([runs_dir])
    table = LB.build_table(runs, bootstrap=200)
    assert {"max_f1_ci95_low", "max_f1_ci95_high", "max_f1_std", "runs", "duplicates"} <= set(table.columns)
    table.loc[1, "max_f1_ci95_high"] = math.nan  # an undefined bound: the mean alone, never a made-up interval
    table["auprc_ci95_low_only"] = 0.1
    group = build_groups(table, runs, sort="max_f1")[0]
    names = [c.name for c in group.columns]
    assert "max_f1_ci95_low" not in names and "max_f1_ci95_high" not in names
    assert {"max_f1_std", "runs", "duplicates", "auprc_ci95_low_only"} <= set(names)
    col = names.index("max_f1")
    assert group.columns[col].interval == ("max_f1_ci95_low", "max_f1_ci95_high")
    first = group.rows[0].cells[col]
    mean, low, high = (float(table.loc[0, c]) for c in ("max_f1", "max_f1_ci95_low", "max_f1_ci95_high"))
    assert first.text == f"{mean:.3f} [{low:.2f}, {high:.2f}]" == LB.format_interval(mean, low, high)
    assert (float(first.value), float(first.low), float(first.high)) == (mean, low, high)
    second = group.rows[1].cells[col]
    assert second.high == "" and second.text == f"{float(table.loc[1, 'max_f1']):.3f}"
    html = render_page([group], {group.id: []}, runs=["r"], sources=["r"], built=pd.Timestamp("2026-01-01", tz="UTC"))
    assert f'data-value="{first.value}" data-low="{first.low}" data-high="{first.high}"' in html


def test_report_text_is_escaped(runs_dir: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    assert main(["leaderboard", str(runs_dir), "--html", str(site), "--html-title", "<i>my</i> board"]) == 0
    html = (site / "index.html").read_text(encoding="utf-8")
    assert "<script>alert" not in html and "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert "<b>config</b>" not in html and "&lt;b&gt;config&lt;/b&gt;" in html  # from the localizer config
    assert "<i>my</i>" not in html and "<title>&lt;i&gt;my&lt;/i&gt; board</title>" in html
    assert html.count("<script") == 1  # the page's own script only


def test_undefined_numbers_show_a_dash_with_their_reason(runs_dir: Path) -> None:
    runs = LB.load_runs([runs_dir])
    group = build_groups(LB.build_table(runs), runs, sort="max_f1")[0]
    names = [c.name for c in group.columns]
    bad = next(r for r in group.rows if r.label == "bad")  # ranks 5 candidates: Recall@10 undefined
    cell = bad.cells[names.index("recall_at_10_with_positive")]
    assert cell.text == "-" and cell.value == "" and cell.undefined
    report = next(r for _, r in runs if r.localizer == "bad")
    assert cell.reason == report.undefined["recall_at_10_with_positive"] and cell.reason
    no_latency = next(r for r in group.rows if r.label.startswith("<script>"))
    assert no_latency.cells[names.index("step_ms_p50")].text == "-"


def test_row_details_come_from_the_report(runs_dir: Path) -> None:
    runs = LB.load_runs([runs_dir])
    group = build_groups(LB.build_table(runs), runs, sort="max_f1")[0]
    good = next(r for r in group.rows if r.label == "good")
    details = {d.label: d for d in good.details}
    assert details["report folder"].text == "run-1"
    assert '"k": 1' in details["localizer configuration"].text
    assert "placebench/Synthetic-v0" in details["environment"].text
    assert details["placebench version"].text == "0.1.0" and '"python": "3.11.7"' in details["machine"].text
    latency = details["latency (ms)"].rows
    assert latency[0] == ("part", "p50", "p90", "p99", "mean")
    assert latency[1] == ("step", "4.000", "6.000", "-", "4.400") and latency[2][:2] == ("network", "2.400")
    without = next(r for r in group.rows if r.label.startswith("<script>"))
    assert {d.label: d.text for d in without.details}["latency (ms)"] == "not recorded"


def test_timings_beyond_the_usual_parts_are_shown(tmp_path: Path, make_run) -> None:
    """A part the localizer names itself, a null statistic, and the other timings (build time) all appear."""
    from placebench.report import Report

    path = make_run(tmp_path / "runs", "odd", error_rate=0.1, seed=1)
    report = Report.load(path)
    timings = {"steps_ms": {"decode": {"p50": 1.0, "p90": None}}, "step_latency_ms": {"p50": 2}, "build_s": 1.5}
    Report(report.queries, n_db=report.n_db, metadata={**report.metadata, "timings": timings},
           tolerance=report.tolerance).save(path)
    runs = LB.load_runs([path])
    group = build_groups(LB.build_table(runs), runs, sort="max_f1")[0]
    details = {d.label: d for d in group.rows[0].details}
    assert details["latency (ms)"].rows[1:] == (("step", "2.000", "-", "-", "-"), ("decode", "1.000", "-", "-", "-"))
    assert details["timings"].text == '{\n  "build_s": 1.5\n}'
