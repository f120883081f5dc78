"""Leaderboard table, grouping by ground truth, the CLI, and the PR-curve figure from saved reports."""

from __future__ import annotations

import math
import re

import numpy as np
import pandas as pd
import pytest

from placebench import leaderboard as LB
from placebench.cli.main import main
from placebench.errors import MetricSelectionError, ReportError, UnknownNameError
from placebench.report import Report

N = 40


def save_run(root, name: str, *, error_rate: float, tolerance: int = 2, fingerprint: str = "fp-1",
             dataset: str = "toyset", seed: int = 0, ranking_k: int = 20, timings: dict | None = None):
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(N):
        right = rng.random() > error_rate
        answer = i if right else int((i + N // 2) % N)
        recs.append({"episode": 0, "query": i, "answer": answer,
                     "confidence": float(rng.random() + (1.0 if right else 0.0)),
                     "ranking": [answer, *((answer + j) % N for j in range(7, 7 + ranking_k - 1))],
                     "positives": list(range(max(0, i - tolerance), min(N, i + tolerance + 1))), "centre": i})
    md = {"localizer": {"name": name, "config": {}, "version": "1"},
          "dataset": {"name": dataset, "fingerprint": fingerprint}, "protocol": {"name": "full"},
          "timings": timings or {"step_latency_ms": {"p50": 1.5}}}
    report = Report.from_records(recs, n_db=N, metadata=md, tolerance=tolerance)
    path = root / f"{name}-{dataset}-{tolerance}-{fingerprint}"
    report.save(path)
    return path, report


@pytest.fixture
def two_runs(tmp_path):
    good = save_run(tmp_path, "good", error_rate=0.1, seed=1)
    bad = save_run(tmp_path, "bad", error_rate=0.5, seed=2)
    return tmp_path, good, bad


def test_two_runs_are_ranked_within_one_group(two_runs):
    root, (good_dir, good), (bad_dir, bad) = two_runs
    table = LB.leaderboard([bad_dir, good_dir])
    assert list(table["localizer"]) == ["good", "bad"] and list(table["rank"]) == [1, 2]
    assert set(table["group"]) == {"toyset"} and (table["note"] == "").all()
    assert table.loc[0, "max_f1"] == good.summary["max_f1"]
    assert table.loc[1, "precision"] == bad.summary["precision"]
    assert table.loc[0, "step_ms_p50"] == 1.5 and table.loc[0, "ground_truth"] == "tolerance=2"
    assert "scene_precision_at_1" not in table.columns  # no run has scene data
    # a folder holding runs works the same
    assert LB.leaderboard([root])["localizer"].tolist() == ["good", "bad"]
    by_precision = LB.leaderboard([root], metrics=["precision"], sort="precision", ascending=True)
    assert by_precision["precision"].is_monotonic_increasing
    assert list(by_precision.columns) == [*LB.ID_COLUMNS, "precision", "precision_ci95_low", "precision_ci95_high",
                                          "precision_std", "runs", "duplicates", *LB.TAIL_COLUMNS]


def test_placebench_leaderboard_is_callable_whatever_was_imported_first(two_runs):
    import placebench

    root, _, _ = two_runs
    assert placebench.leaderboard([root])["localizer"].tolist() == ["good", "bad"]
    from placebench import leaderboard

    assert leaderboard([root]).shape == placebench.leaderboard([root]).shape


def test_other_ground_truth_is_never_ranked_in_the_same_group(two_runs):
    root, _, _ = two_runs
    save_run(root, "good", error_rate=0.1, tolerance=5, seed=1)  # same localizer, another tolerance
    save_run(root, "best", error_rate=0.0, fingerprint="fp-2", seed=3)  # another dataset version
    table = LB.leaderboard([root])
    groups = table.groupby("group")["localizer"].apply(list).to_dict()
    assert groups == {"toyset#1": ["good", "bad"], "toyset#2": ["best"], "toyset#3": ["good"]}
    assert table.groupby("group")["rank"].apply(list).to_dict() == {
        "toyset#1": [1, 2], "toyset#2": [1], "toyset#3": [1]}
    notes = dict(zip(table["group"], table["note"]))
    assert "fingerprint fp-2 there vs fp-1 here" in notes["toyset#1"]
    assert "ground_truth tolerance=5 there vs tolerance=2 here" in notes["toyset#1"]
    assert "not ranked with toyset#1" in notes["toyset#3"]


def test_protocol_key_ignores_seed_but_not_episode_length(tmp_path):
    def run(name, protocol):
        path, rep = save_run(tmp_path, name, error_rate=0.2)
        rep.metadata["protocol"] = protocol
        rep.save(path)
        return path

    run("a", {"name": "full", "seed": 0, "episodes": 1, "episode_length": 40, "num_envs": 1})
    run("b", {"name": "full", "seed": 5, "episodes": 1, "episode_length": 40, "num_envs": 2})
    run("c", {"name": "random-starts", "seed": 0, "episodes": 4, "episode_length": 10})
    table = LB.leaderboard([tmp_path])
    assert dict(zip(table["localizer"], table["protocol"])) == {
        "a": "full", "b": "full", "c": "random-starts(episode_length=10)"}
    assert table.groupby("group")["localizer"].apply(sorted).to_dict() == {"toyset#1": ["a", "b"],
                                                                          "toyset#2": ["c"]}


def test_bad_arguments(tmp_path, two_runs):
    root, _, _ = two_runs
    with pytest.raises(UnknownNameError, match=r"known: .*max_f1"):
        LB.leaderboard([root], metrics=["max_f2"])
    with pytest.raises(UnknownNameError, match="sort column"):
        LB.leaderboard([root], sort="speed")
    with pytest.raises(ReportError, match="no such report directory"):
        LB.leaderboard([tmp_path / "missing"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match="no report"):
        LB.leaderboard([tmp_path / "empty"])


def test_a_metric_named_twice_is_refused_naming_it(two_runs, tmp_path, capsys):
    """Issue 14 item 12: ``--metrics max_f1,max_f1 --plot`` was a ValueError in plots.py, after the table was
    printed (two columns of one name); the library refuses it too, and ``n_queries`` asked for as a metric is
    one column, not two (``--sort n_queries --plot`` was the same ValueError)."""
    root, _, _ = two_runs
    with pytest.raises(MetricSelectionError, match="'max_f1' given more than once"):
        LB.leaderboard([root], metrics=["max_f1", "recall", "max_f1"])
    png = tmp_path / "lb.png"
    assert main(["leaderboard", str(root), "--metrics", "max_f1,max_f1", "--plot", str(png)]) == 2
    out, errors = capsys.readouterr()
    assert out == "" and "error: metrics ['max_f1', 'max_f1']: 'max_f1' given more than once" in errors
    assert not png.exists()
    table = LB.leaderboard([root], metrics=["n_queries", "max_f1"], sort="n_queries")
    assert list(table.columns).count("n_queries") == 1 and list(table.columns)[7:12:4] == ["n_queries", "max_f1"]
    assert main(["leaderboard", str(root), "--metrics", "n_queries", "--sort", "n_queries", "--plot", str(png),
                 "--plot-metric", "n_queries"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_non_report_files_are_skipped(two_runs):
    root, _, _ = two_runs
    (root / "leaderboard.png").write_bytes(b"not a run")
    with pytest.warns(UserWarning, match="not a report directory"):
        runs = LB.find_runs(sorted(root.iterdir()))
    assert len(runs) == 2


def test_recall_beyond_a_shallow_ranking_is_a_dash_with_the_reason_not_a_copy(tmp_path):
    deep_dir, _ = save_run(tmp_path, "deep", error_rate=0.3, seed=3)
    shallow_dir, shallow = save_run(tmp_path, "shallow", error_rate=0.3, seed=3, ranking_k=5)
    table = LB.leaderboard([deep_dir, shallow_dir], sort="recall_at_1_with_positive")
    row = table.set_index("localizer").loc["shallow"]
    assert row["recall_at_5_with_positive"] == shallow.summary["recall_at_5_with_positive"]
    assert math.isnan(row["recall_at_10_with_positive"])  # not R@5 copied
    assert "undefined (reason in summary.json): recall_at_10_with_positive" in row["note"]
    deep_row = table.set_index("localizer").loc["deep"]
    assert not math.isnan(deep_row["recall_at_10_with_positive"]) and "undefined" not in deep_row["note"]
    md = LB.to_markdown(table[["localizer", "recall_at_5_with_positive", "recall_at_10_with_positive"]])
    line = next(ln for ln in md.splitlines() if ln.startswith("| shallow"))
    assert line == f"| shallow | {shallow.summary['recall_at_5_with_positive']:.3f} | - |"
    # a column undefined for every run is still shown (as "-"), not dropped as if no run had it
    only = LB.leaderboard([shallow_dir])
    assert "recall_at_10_with_positive" in only.columns and only["recall_at_10_with_positive"].isna().all()


def test_metrics_without_the_default_sort_column_rank_by_the_first_one(two_runs, capsys):
    """``--metrics precision,recall`` without ``--sort`` failed with "unknown sort column 'max_f1'"."""
    root, (_, good), (_, bad) = two_runs
    assert main(["leaderboard", str(root), "--metrics", "recall,precision", "--format", "csv"]) == 0
    rows = capsys.readouterr().out.splitlines()[1:]
    assert [r.split(",")[2] for r in rows] == ["good", "bad"] and good.summary["recall"] > bad.summary["recall"]
    assert main(["leaderboard", str(root), "--metrics", "precision,max_f1", "--format", "csv"]) == 0  # max_f1 shown
    assert capsys.readouterr().out.count("\n") == 3


def test_to_markdown_formats_and_escapes():
    text = LB.to_markdown(pd.DataFrame({"name": ["a|b", "c"], "x": [0.5, math.nan], "n": [1, 2]}))
    lines = text.splitlines()
    assert lines[0] == "| name | x | n |" and lines[1] == "|---|---:|---:|"
    assert lines[2] == "| a\\|b | 0.500 | 1 |" and lines[3] == "| c | - | 2 |"


def test_cli_markdown_csv_and_plot(two_runs, tmp_path, capsys):
    root, _, _ = two_runs
    runs = [str(p) for p in sorted(root.iterdir())]
    assert main(["leaderboard", *runs]) == 0
    out = capsys.readouterr().out
    assert out.startswith("| group | rank | localizer") and "| good |" in out
    assert main(["leaderboard", *runs, "--format", "csv", "--metrics", "precision,recall", "--sort",
                 "recall"]) == 0
    csv = capsys.readouterr().out.splitlines()
    assert csv[0].split(",")[7:17] == ["precision", "precision_ci95_low", "precision_ci95_high", "precision_std",
                                       "recall", "recall_ci95_low", "recall_ci95_high", "recall_std", "runs",
                                       "duplicates"] and len(csv) == 3
    png = tmp_path / "figs" / "lb.png"
    assert main(["leaderboard", *runs, "--plot", str(png), "--output", str(tmp_path / "lb.md")]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert (tmp_path / "lb.md").read_text().startswith("| group |")
    assert main(["leaderboard", *runs, "--metrics", "nope"]) == 2
    assert "unknown metric 'nope'" in capsys.readouterr().err


def test_figure_with_paper_recall_and_a_metric_some_runs_lack(two_runs, tmp_path):
    from placebench.plots import draw_pr_curves, leaderboard_figure

    root, _, _ = two_runs
    runs = LB.load_runs([root])
    table = LB.build_table(runs, metrics=["max_f1", "scene_precision_at_1"])
    assert table["scene_precision_at_1"].isna().all()
    out = leaderboard_figure(runs, table, tmp_path / "paper.png", metric="scene_precision_at_1", recall="paper")
    assert out.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ReportError, match="recall must be one of"):
        draw_pr_curves(None, [], recall="vpr")


def test_run_labels_tell_repeated_localizers_apart_within_a_group():
    import pandas as pd

    from placebench.plots import run_labels

    table = pd.DataFrame({"group": ["a", "a", "a", "b"], "localizer": ["unified", "unified", "pixel-nn", "unified"],
                          "run": ["runs/u1", "runs/u2", "runs/px", "other/u"]})
    assert run_labels(table) == ["unified (u1)", "unified (u2)", "pixel-nn", "unified"]


def corrupt(run_dir):
    """A run whose queries.csv no longer matches the hash summary.json names."""
    q = run_dir / "queries.csv"
    q.write_text(q.read_text().replace("TP", "FP", 1))


def test_one_invalid_run_fails_the_leaderboard_naming_it(two_runs, capsys):
    from placebench.errors import InvalidRunError

    root, (good_dir, _), (bad_dir, _) = two_runs
    corrupt(bad_dir)
    with pytest.raises(InvalidRunError, match=rf"run {re.escape(str(bad_dir))} is invalid: .*SHA-256") as err:
        LB.leaderboard([root])
    assert err.value.run == bad_dir
    assert main(["leaderboard", str(good_dir), str(bad_dir)]) == 2
    out, errors = capsys.readouterr()
    assert out == ""
    assert errors.startswith(f"placebench leaderboard: error: run {bad_dir} is invalid")
    assert errors.rstrip().endswith("--skip-invalid ranks the other runs") and errors.count("\n") == 1


def test_skip_invalid_ranks_the_rest_and_lists_what_was_skipped(two_runs, tmp_path, capsys):
    root, (good_dir, _), (bad_dir, _) = two_runs
    third_dir, _ = save_run(tmp_path, "third", error_rate=0.3, seed=3)
    corrupt(bad_dir)
    (third_dir / "summary.json").write_text("{ truncated")
    with pytest.warns(LB.SkippedRunWarning) as caught:
        table = LB.leaderboard([root], skip_invalid=True)
    assert table["localizer"].tolist() == ["good"]
    assert sorted(str(w.message).split(": skipped: ")[0] for w in caught) == sorted([str(bad_dir), str(third_dir)])
    assert main(["leaderboard", str(root), "--skip-invalid"]) == 0
    out, errors = capsys.readouterr()
    assert "| good |" in out and "| bad |" not in out
    lines = errors.splitlines()
    assert sorted(lines) == sorted([
        f"placebench leaderboard: {bad_dir}: skipped: {bad_dir / 'queries.csv'}: its SHA-256 does not match field "
        f"files.queries.csv.sha256 in {bad_dir / 'summary.json'} (file edited, or written by another save)",
        next(line for line in lines if line.startswith(f"placebench leaderboard: {third_dir}: skipped: "
                                                       f"{third_dir / 'summary.json'}: not valid JSON"))])
    corrupt(good_dir)  # nothing left to rank: still an error, after listing each skipped run
    with pytest.warns(LB.SkippedRunWarning), pytest.raises(ReportError, match=r"no valid report .*all 3 skipped"):
        LB.load_runs([root], skip_invalid=True)
    assert main(["leaderboard", str(root), "--skip-invalid"]) == 2
    out, errors = capsys.readouterr()
    assert out == "" and errors.count(": skipped: ") == 3 and "error: no valid report" in errors


@pytest.mark.parametrize("where", ["under-a-file", "a-folder", "proc"])
def test_plot_or_output_to_an_unwritable_path_fails_before_printing_anything(two_runs, tmp_path, capsys, where):
    import os

    root, _, _ = two_runs
    (tmp_path / "notes.txt").write_text("a file")
    (tmp_path / "figs").mkdir()
    bad = {"under-a-file": tmp_path / "notes.txt" / "lb.png", "a-folder": tmp_path / "figs",
           "proc": "/proc/placebench-lb.png"}[where]
    if where == "proc" and not os.path.isdir("/proc/self"):
        pytest.skip("no /proc")
    for option in ("--plot", "--output"):
        assert main(["leaderboard", str(root), option, str(bad)]) == 2
        out, errors = capsys.readouterr()
        assert out == "" and errors.count("\n") == 1
        assert errors.startswith(f"placebench leaderboard: error: {option} {str(bad)!r}")
    assert main(["leaderboard", str(root), "--plot", str(tmp_path / "lb.png"), "--plot-metric", "nope"]) == 2
    assert capsys.readouterr().out == ""
    assert not (tmp_path / "lb.png").exists()


def test_the_journal_of_a_save_in_progress_is_not_a_second_run(two_runs):
    from placebench.atomic import PREVIOUS_NAME

    root, (good_dir, _), _ = two_runs
    journal = good_dir / PREVIOUS_NAME
    journal.mkdir()
    for name in ("queries.csv", "metadata.json", "summary.json"):
        (journal / name).write_bytes((good_dir / name).read_bytes())
    assert sorted(LB.find_runs([root])) == sorted(p for p in root.iterdir() if p.is_dir())
    assert len(LB.leaderboard([root])) == 2


def test_latency_columns_from_the_step_breakdown(tmp_path):
    """--metrics accepts step_ms_p90 and <part>_ms_p50/p90 (metadata.timings.steps_ms); NaN where absent."""
    save_run(tmp_path, "timed", error_rate=0.1, seed=1, timings={
        "step_latency_ms": {"p50": 20.0, "p90": 30.0},
        "steps_ms": {"network": {"p50": 15.0, "p90": 18.0}, "search": {"p50": 1.0, "p90": 2.0}}})
    save_run(tmp_path, "untimed", error_rate=0.5, seed=2)
    table = LB.leaderboard([tmp_path], metrics=["max_f1", "step_ms_p50", "step_ms_p90", "network_ms_p90",
                                                "search_ms_p50", "matching_ms_p50"], sort="network_ms_p90")
    timed = table[table["localizer"] == "timed"].iloc[0]
    assert (timed["step_ms_p50"], timed["step_ms_p90"], timed["network_ms_p90"], timed["search_ms_p50"]) == (
        20.0, 30.0, 18.0, 1.0)
    assert math.isnan(timed["matching_ms_p50"])
    assert list(table["localizer"]) == ["timed", "untimed"]  # latency sorts fastest first, NaN last
    assert list(table.columns).count("step_ms_p50") == 1  # asked for: not repeated among the tail columns
    with pytest.raises(UnknownNameError, match="network_ms_p50"):
        LB.leaderboard([tmp_path], metrics=["network_ms_p99"])


@pytest.mark.parametrize("how", ["hand-made", "copied-from-a-killed-save"])
def test_a_hidden_journal_is_never_ranked_in_place_of_a_damaged_report(two_runs, tmp_path, how):
    """Issue 21, item 6: a report folder is exactly its visible files. A damaged visible report with a hidden
    ``.placebench-previous/`` holding another (better) report is refused, naming the folder, and never
    ranked as that hidden report; the folder's own journal of a killed save is still read (durability)."""
    import shutil

    from placebench.atomic import JOURNAL_OWNER_NAME, PREVIOUS_NAME, _folder_id
    from placebench.errors import ReportError

    _, (good_dir, good), (bad_dir, _) = two_runs
    journal = bad_dir / PREVIOUS_NAME
    journal.mkdir()
    for name in ("queries.csv", "metadata.json", "summary.json"):
        (journal / name).write_bytes((good_dir / name).read_bytes())
    if how == "copied-from-a-killed-save":
        (journal / JOURNAL_OWNER_NAME).write_bytes(_folder_id(bad_dir))  # bad_dir's own journal...
        copy = tmp_path / "sent" / bad_dir.name
        shutil.copytree(bad_dir, copy)  # ...in a copy of the folder, sent to someone else
        shutil.rmtree(bad_dir)
        bad_dir = copy
    queries = bad_dir / "queries.csv"
    queries.write_bytes(queries.read_bytes() + b"0\n")  # the visible report is damaged
    with pytest.raises(ReportError, match=r"queries.csv: larger than .*not made by a save into this folder"):
        Report.load(bad_dir)
    with pytest.warns(LB.SkippedRunWarning, match=r"skipped: .*not made by a save into this folder"):
        table = LB.leaderboard([bad_dir, good_dir], skip_invalid=True)
    assert list(table["localizer"]) == ["good"]
    # the folder's own journal (a save killed half-way on this machine) is still what a load reads
    (bad_dir / PREVIOUS_NAME / JOURNAL_OWNER_NAME).write_bytes(_folder_id(bad_dir))
    assert Report.load(bad_dir) == good
