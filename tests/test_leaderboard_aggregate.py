"""Leaderboard rows as samples: runs on other routes fold into one row with a mean, a spread and a 95%
bootstrap interval checked against independent computations; byte-identical runs count once; the table is
reproducible."""

from __future__ import annotations

import math

import numpy as np
import pytest

from placebench import leaderboard as LB
from placebench.aggregate import answers_digest, environment_definition
from placebench.cli.main import main
from placebench.report import Report


def generated_md(name: str, seed: int, *, preset: str = "easy", config: dict | None = None) -> dict:
    """Metadata of a run on a generated route (as the synthetic environment records it)."""
    info = {"generator": "placebench.synthetic/3", "preset": preset, "seed": seed, "sealed": False,
            "params": {"num_frames": 100, "spacing": 1.5}, "segments": {"length_m": [10.0 + seed]}}
    return {"localizer": {"name": name, "config": config or {}, "version": "1"},
            "dataset": {"name": f"synthetic-{preset}", "fingerprint": f"{seed:04d}-route-{preset}", "info": info},
            "protocol": {"name": "full", "seed": 0}, "ground_truth": {"rule": "radius=6m"},
            "timings": {"step_latency_ms": {"p50": 2.0 + seed / 100}}}


def records(n: int, hit_rate: float, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        right = rng.random() < hit_rate
        answer = i if right else (i + n // 2) % n
        out.append({"episode": 0, "query": i, "answer": answer, "confidence": float(rng.random() + 0.5 * right),
                    "ranking": [answer, *((answer + j) % n for j in range(3, 12))], "positives": [i]})
    return out


def save(root, name: str, seed: int, *, n: int = 60, hit_rate: float = 0.7, data_seed: int | None = None, **md_kw):
    report = Report.from_records(records(n, hit_rate, seed if data_seed is None else data_seed), n_db=n,
                                 metadata=generated_md(name, seed, **md_kw))
    path = root / f"{name}-{md_kw.get('preset', 'easy')}-{seed}-{len(md_kw.get('config') or {})}"
    report.save(path)
    return path, report


def test_runs_on_other_routes_are_one_row_with_the_mean_std_and_an_interval_over_routes(tmp_path):
    reports = [save(tmp_path, "loc", seed)[1] for seed in range(30)]
    assert len({environment_definition(r) for r in reports}) == 1  # the route seed is not part of it
    table = LB.leaderboard([tmp_path], metrics=["max_f1", "recall_at_1_with_positive", "step_ms_p50"])
    assert len(table) == 1
    row = table.iloc[0]
    assert (row["runs"], row["duplicates"], row["fingerprint"]) == (30, 0, "30 routes")
    assert "mean of 30 runs over 30 route(s) (route seeds 0, 1, 10, 11" in row["note"]
    for name in ("max_f1", "recall_at_1_with_positive", "step_ms_p50"):
        values = np.array([r.summary[name] if name in r.summary else r.metadata["timings"]["step_latency_ms"]["p50"]
                           for r in reports])
        assert row[name] == pytest.approx(values.mean(), abs=1e-12)
        assert row[f"{name}_std"] == pytest.approx(values.std(ddof=1), abs=1e-12)
        # the bootstrap interval of a mean over 30 routes ~ mean -+ 1.96 * (the std of the per-route means)
        half = 1.96 * values.std(ddof=0) / math.sqrt(len(values))
        assert row[f"{name}_ci95_low"] == pytest.approx(values.mean() - half, abs=0.15 * half)
        assert row[f"{name}_ci95_high"] == pytest.approx(values.mean() + half, abs=0.15 * half)


def wilson(hits: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    p = hits / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


def test_one_run_has_a_query_bootstrap_interval_that_matches_the_binomial_one(tmp_path):
    _, report = save(tmp_path, "loc", 0, n=400, hit_rate=0.8)
    table = LB.leaderboard([tmp_path], metrics=["recall_at_1_with_positive", "max_f1", "step_ms_p50"])
    row = table.iloc[0]
    r1 = report.summary["recall_at_1_with_positive"]
    hits = round(r1 * 400)
    lo, hi = wilson(hits, 400)
    # 1,000 resamples: each percentile is within ~0.002 of the exact bootstrap one, which is within a few
    # thousandths of the Wilson interval at n = 400 (steps of 1/400 = 0.0025)
    assert row["recall_at_1_with_positive"] == r1 and row["runs"] == 1
    assert row["recall_at_1_with_positive_ci95_low"] == pytest.approx(lo, abs=0.006)
    assert row["recall_at_1_with_positive_ci95_high"] == pytest.approx(hi, abs=0.006)
    assert row["max_f1_ci95_low"] < report.summary["max_f1"] < row["max_f1_ci95_high"]
    assert math.isnan(row["max_f1_std"])  # one run: no spread across runs
    assert row["step_ms_p50"] == 2.0 and math.isnan(row["step_ms_p50_ci95_low"])  # no query resampling of latency


def test_byte_identical_runs_are_folded_into_one_and_counted_as_duplicates(tmp_path):
    a_dir, a = save(tmp_path / "a", "loc", 0)
    b_dir = tmp_path / "b" / "copy"
    Report.load(a_dir).save(b_dir)
    twin = Report(a.queries.drop(columns=["outcome"]).assign(latency_s=0.5), n_db=a.n_db, metadata=a.metadata)
    twin.save(tmp_path / "c" / "twin-with-other-timings")
    assert answers_digest(twin) == answers_digest(a)
    table = LB.leaderboard([tmp_path])
    assert len(table) == 1
    row = table.iloc[0]
    assert (row["runs"], row["duplicates"]) == (1, 2) and row["run"] == str(a_dir)
    assert "2 byte-identical duplicate run(s) folded in, not counted" in row["note"]
    assert row["max_f1"] == a.summary["max_f1"] and not math.isnan(row["max_f1_ci95_low"])  # one run: queries
    assert LB.row_members(table, row["run"]) == [str(a_dir)]


def test_other_configurations_are_other_rows_and_other_presets_other_groups(tmp_path):
    for seed in (0, 1):
        save(tmp_path, "loc", seed)
        save(tmp_path, "loc", seed, config={"k": 5}, data_seed=seed + 10)
        save(tmp_path, "loc", seed, preset="hard", data_seed=seed + 20)
    table = LB.leaderboard([tmp_path])
    assert sorted(table["group"]) == ["synthetic-easy", "synthetic-easy", "synthetic-hard"]
    easy = table[table["group"] == "synthetic-easy"]
    assert list(easy["runs"]) == [2, 2] and list(easy["rank"]) == [1, 2]
    assert all("2 rows of this localizer in this group" in note for note in easy["note"])
    assert all(len(LB.row_members(table, run)) == 2 for run in table["run"])


def test_the_table_is_identical_across_invocations_and_bootstrap_zero_turns_intervals_off(tmp_path, capsys):
    for seed in range(3):
        save(tmp_path, "many", seed)
    save(tmp_path, "single", 7, hit_rate=0.4)
    assert main(["leaderboard", str(tmp_path), "--format", "csv"]) == 0
    first = capsys.readouterr().out
    assert main(["leaderboard", str(tmp_path), "--format", "csv"]) == 0
    assert capsys.readouterr().out == first
    header = first.splitlines()[0].split(",")
    assert header[7:11] == ["precision", "precision_ci95_low", "precision_ci95_high", "precision_std"]
    assert header[-7:] == ["runs", "duplicates", "curve_complete", "n_queries", "step_ms_p50", "run", "note"]
    off = LB.leaderboard([tmp_path], bootstrap=0)
    on = LB.leaderboard([tmp_path])
    assert off["max_f1_ci95_low"].isna().all() and not on["max_f1_ci95_low"].isna().any()
    assert off["max_f1"].tolist() == on["max_f1"].tolist()
    assert not LB.leaderboard([tmp_path], bootstrap_seed=1)["max_f1_ci95_low"].equals(on["max_f1_ci95_low"])
    assert main(["leaderboard", str(tmp_path), "--bootstrap", "0", "--format", "csv"]) == 0
    assert ",,," in capsys.readouterr().out  # empty interval cells
    with pytest.raises(SystemExit) as stop:
        main(["leaderboard", str(tmp_path), "--bootstrap", "-1"])
    assert stop.value.code == 2
    assert "--bootstrap: '-1' is not a number of resamples" in capsys.readouterr().err


def test_markdown_shows_the_mean_and_its_interval_in_one_cell(tmp_path, capsys):
    for seed in range(3):
        save(tmp_path, "loc", seed)
    table = LB.leaderboard([tmp_path], metrics=["max_f1", "precision"])
    row = table.iloc[0]
    md = LB.to_markdown(table)
    header, _, line = md.splitlines()
    cells = [c.strip() for c in line.strip("|").split("|")]
    columns = [c.strip() for c in header.strip("|").split("|")]
    assert "max_f1_ci95_low" not in columns and "max_f1_std" not in columns and "runs" in columns
    assert cells[columns.index("max_f1")] == (f"{row['max_f1']:.3f} [{row['max_f1_ci95_low']:.2f}, "
                                              f"{row['max_f1_ci95_high']:.2f}]")
    assert LB.format_interval(0.8376, 0.7712, 0.9049) == "0.838 [0.77, 0.90]"
    assert LB.format_interval(0.8376, math.nan, math.nan) == "0.838" and LB.format_interval(math.nan, 0, 1) == "-"


def test_an_undefined_metric_has_no_mean_or_interval_and_the_note_says_so(tmp_path):
    save(tmp_path, "loc", 0)
    shallow = Report.from_records([{**r, "ranking": r["ranking"][:3]} for r in records(60, 0.7, 1)], n_db=60,
                                  metadata=generated_md("loc", 1))
    shallow.save(tmp_path / "shallow")
    row = LB.leaderboard([tmp_path], metrics=["recall_at_5_with_positive", "max_f1"]).iloc[0]
    assert row["runs"] == 2 and math.isnan(row["recall_at_5_with_positive"])
    assert math.isnan(row["recall_at_5_with_positive_ci95_low"]) and math.isnan(row["recall_at_5_with_positive_std"])
    assert "undefined (reason in summary.json): recall_at_5_with_positive" in row["note"]
    assert not math.isnan(row["max_f1_ci95_low"])
