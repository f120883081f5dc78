"""Report: construction, save/load/recompute round trip, atomic save under injected failure, bad input."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from placebench import metrics as M
from placebench.errors import MetricInputError, ReportError, UnknownNameError
from placebench.report import COLUMNS, Report, latency_summary, machine_info

N_DB = 12


def make_records(tolerance: int = 1, *, seed: int = 0, n: int = 12, episodes: int = 2) -> list[dict]:
    rng = np.random.default_rng(seed)
    recs = []
    for e in range(episodes):
        for i in range(n):
            centre = -1 if i == 3 else i  # query 3 has no positive
            right = rng.random() < 0.6
            answer = -1 if i % 5 == 4 else (centre if right and centre >= 0 else int(rng.integers(N_DB)))
            conf = math.inf if i == 0 else float(rng.integers(0, 4))
            lo, hi = max(0, centre - tolerance), min(N_DB, centre + tolerance + 1)
            positives = list(range(lo, hi)) if centre >= 0 else []
            recs.append({
                "episode": e, "query": i, "answer": answer, "confidence": conf,
                "ranking": [int(x) for x in rng.permutation(N_DB)[:4]],
                "scenes": ["road", "tree", "car"][: 1 + i % 3], "scene_labels": ["tree"] if i % 2 else [],
                "positives": positives, "centre": centre, "latency_s": 0.001 * (1 + i),
            })
    return recs


METADATA = {"localizer": {"name": "toy", "config": {"k": 3}, "version": "1"},
            "dataset": {"name": "toyset", "fingerprint": "abc123"},
            "env": {"id": "placebench/Toy-v0", "kwargs": {"protocol": "full"}},
            "protocol": {"name": "full"}, "scene_classes": ["road", "tree", "car"],
            "timings": {"build_s": 0.5, "images_per_s": 100.0}}


@pytest.fixture
def report() -> Report:
    return Report.from_records(make_records(), n_db=N_DB, metadata=METADATA, tolerance=1)


def test_table_summary_and_metadata(report):
    q = report.queries
    assert tuple(q.columns) == COLUMNS and len(q) == 24
    assert list(q["step"][:3]) == [0, 1, 2] and list(q["step"][12:14]) == [0, 1]  # per-episode order
    assert set(q["outcome"]) <= set(M.OUTCOMES)
    expected = M.localization_summary(answers=q["answer"].to_numpy(), confidences=q["confidence"].to_numpy(),
                                      positives=[list(p) for p in q["positives"]], n_db=N_DB)
    assert {k: report.summary[k] for k in expected} == expected
    assert "recall_at_5_with_positive" in report.summary and "scene_precision_at_1" in report.summary
    md = report.metadata
    assert md["ground_truth"] == {"rule": "tolerance=1", "tolerance": 1}
    assert md["placebench_version"] and "libraries" in md["machine"]
    assert md["timings"]["step_latency_ms"]["p50"] == pytest.approx(6.5)
    assert report.localizer == "toy" and report.dataset == "toyset" and "toy" in repr(report)


def test_save_load_round_trip_is_equal(tmp_path, report):
    report.save(tmp_path / "run")
    assert sorted(os.listdir(tmp_path / "run")) == ["metadata.json", "queries.csv", "summary.json"]
    loaded = Report.load(tmp_path / "run")
    assert loaded == report
    assert loaded.queries["confidence"][0] == math.inf
    assert loaded.queries["scenes"][2] == ("road", "tree", "car")
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["metrics"]["precision"] == report.summary["precision"]
    assert loaded.metrics(["precision", "recall_paper"]) == {
        "precision": report.summary["precision"], "recall_paper": report.summary["recall_paper"]}


def test_recompute_at_another_tolerance_equals_scoring_directly(tmp_path, report):
    report.save(tmp_path / "run")
    loaded = Report.load(tmp_path / "run")
    direct = Report.from_records(make_records(tolerance=3), n_db=N_DB, metadata=METADATA, tolerance=3)
    recomputed = loaded.recompute(tolerance=3)
    assert recomputed.summary == direct.summary
    assert loaded.metrics(tolerance=3) == direct.summary
    assert recomputed.metadata["ground_truth"]["tolerance"] == 3
    assert recomputed.metadata["ground_truth"]["recomputed_from"]["tolerance"] == 1
    assert report.summary["recall"] <= recomputed.summary["recall"]  # wider tolerance, never fewer TPs
    recomputed.save(tmp_path / "run3")
    assert Report.load(tmp_path / "run3") == recomputed


def test_recompute_needs_centres():
    recs = [{k: v for k, v in r.items() if k != "centre"} for r in make_records()]
    rep = Report.from_records(recs, n_db=N_DB)
    with pytest.raises(ReportError, match="centre"):
        rep.recompute(tolerance=2)


def test_tolerance_must_match_positives():
    recs = make_records(tolerance=2)
    with pytest.raises(ReportError, match="row 0"):
        Report.from_records(recs, n_db=N_DB, tolerance=1)


def test_metrics_unknown_name_and_missing_data(report):
    with pytest.raises(UnknownNameError, match="precision"):
        report.metrics(["precison"])
    bare = Report.from_records([{"episode": 0, "query": 0, "answer": 0, "confidence": 1.0, "positives": [0]}],
                               n_db=1)
    assert bare.summary["tp"] == 1 and "recall_at_1_with_positive" not in bare.summary
    with pytest.raises(ReportError, match="lacks"):
        bare.metrics(["recall_at_1_with_positive"])


def _snapshot(directory):
    return {name: (directory / name).read_bytes() for name in sorted(os.listdir(directory))}


@pytest.mark.parametrize("fail_at", [1, 2, 3])
def test_failure_during_save_leaves_the_earlier_report_intact(tmp_path, monkeypatch, report, fail_at):
    target = tmp_path / "run"
    report.save(target)
    before = _snapshot(target)
    other = Report.from_records(make_records(seed=7), n_db=N_DB, metadata=METADATA, tolerance=1)
    assert other != report
    calls = {"n": 0}
    real_replace = os.replace

    def flaky_replace(src, dst):
        calls["n"] += 1
        if calls["n"] == fail_at:  # fail on the 1st, 2nd or 3rd of the three moves into place
            raise OSError("disk full (injected)")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", flaky_replace)
    with pytest.raises(OSError, match="injected"):
        other.save(target)
    monkeypatch.setattr(os, "replace", real_replace)
    assert _snapshot(target) == before  # same bytes, no temporary or backup files left
    assert Report.load(target) == report


def test_failure_while_serialising_leaves_earlier_report_intact(tmp_path, monkeypatch, report):
    target = tmp_path / "run"
    report.save(target)
    before = _snapshot(target)
    other = Report.from_records(make_records(seed=3), n_db=N_DB, metadata=METADATA, tolerance=1)
    real_fsync = os.fsync
    calls = {"n": 0}

    def flaky_fsync(fd):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError("io error (injected)")
        return real_fsync(fd)

    monkeypatch.setattr(os, "fsync", flaky_fsync)
    with pytest.raises(OSError, match="injected"):
        other.save(target)
    monkeypatch.undo()
    assert _snapshot(target) == before


def test_save_leaves_other_files_alone(tmp_path, report):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "log.txt").write_text("runner log")
    report.save(tmp_path / "run")
    assert (tmp_path / "run" / "log.txt").read_text() == "runner log"
    assert Report.load(tmp_path / "run") == report


def test_truncated_summary_is_a_report_error(tmp_path, report):
    report.save(tmp_path / "run")
    path = tmp_path / "run" / "summary.json"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ReportError, match=r"summary\.json.*not valid JSON"):
        Report.load(tmp_path / "run")


@pytest.mark.parametrize(("edit", "match"), [
    (lambda s: s["metrics"].__setitem__("precision", 0.99), r"metrics\.precision = 0\.99"),
    (lambda s: s["metrics"].pop("auprc"), r"metrics\.auprc is missing"),
    (lambda s: s.__setitem__("n_db", "twelve"), r"field 'n_db' = 'twelve'"),
    (lambda s: s.__setitem__("format_version", 99), r"field 'format_version' = 99"),
    (lambda s: s.pop("files"), r"field 'files' is missing"),
    (lambda s: s.__setitem__("n_rows", 5), r"n_rows = 5"),
    (lambda s: s.__setitem__("n_db", 3), r"queries.csv"),  # positives then lie outside [0, 3)
])
def test_hand_edited_summary_is_a_report_error(tmp_path, report, edit, match):
    report.save(tmp_path / "run")
    path = tmp_path / "run" / "summary.json"
    summary = json.loads(path.read_text())
    edit(summary)
    path.write_text(json.dumps(summary))
    with pytest.raises(ReportError, match=match) as err:
        Report.load(tmp_path / "run")
    assert "summary.json" in str(err.value) or "queries.csv" in str(err.value)


def test_edited_or_missing_data_files_are_report_errors(tmp_path, report):
    report.save(tmp_path / "run")
    q = tmp_path / "run" / "queries.csv"
    q.write_text(q.read_text().replace("TP", "FP", 1))
    with pytest.raises(ReportError, match=r"queries\.csv.*SHA-256"):
        Report.load(tmp_path / "run")
    report.save(tmp_path / "run")
    (tmp_path / "run" / "metadata.json").unlink()
    with pytest.raises(ReportError, match=r"metadata\.json: missing"):
        Report.load(tmp_path / "run")
    with pytest.raises(ReportError, match="not found"):
        Report.load(tmp_path / "nowhere")


def _record(**over):
    rec = {"episode": 0, "query": 0, "answer": 1, "confidence": 0.5, "positives": [1, 2]}
    rec.update(over)
    return rec


@pytest.mark.parametrize(("records", "error", "match"), [
    ([_record(confidence=math.nan)], MetricInputError, "confidences"),
    ([_record(positives=[4, 40])], MetricInputError, r"positives\[0\] contains 40"),
    ([_record(answer=12)], MetricInputError, r"answers\[0\] = 12"),
    ([{"episode": 0, "query": 0, "answer": 1, "positives": []}], ReportError, "'confidence'"),
    ([_record(colour="red")], ReportError, "unknown key"),
    ([_record(answer="left")], ReportError, "field 'answer'"),
    ([_record(ranking="0 1 2")], ReportError, "field 'ranking'"),
    (["not a dict"], ReportError, "record 0"),
])
def test_bad_records(records, error, match):
    with pytest.raises(error, match=match):
        Report.from_records(records, n_db=10)


def test_unserialisable_metadata():
    with pytest.raises(ReportError, match=r"metadata\.localizer\.config\.fn"):
        Report.from_records([_record()], n_db=10, metadata={"localizer": {"config": {"fn": print}}})


def test_helpers():
    lat = latency_summary([0.001, 0.002, 0.003, math.nan])
    assert lat["p50"] == pytest.approx(2.0) and lat["n"] == 3
    assert latency_summary([]) == {}
    info = machine_info()
    assert info["cpu_count"] >= 1 and "numpy" in info["libraries"]


def test_core_modules_do_not_import_torch():
    code = ("import sys, placebench.metrics, placebench.report, placebench.leaderboard, placebench.plots, "
            "placebench.cli.leaderboard; from placebench.report import machine_info; machine_info(); "
            "assert 'torch' not in sys.modules, 'torch imported'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_empty_report_round_trip(tmp_path):
    rep = Report.from_records([], n_db=5)
    assert len(rep) == 0 and rep.summary["n_queries"] == 0 and rep.summary["max_f1"] == 0.0
    rep.save(tmp_path / "empty")
    assert Report.load(tmp_path / "empty") == rep


def test_scene_names_and_indices_are_matched_through_scene_classes(tmp_path):
    recs = [_record(scenes=[1, 0], scene_labels=["tree"]), _record(query=1, scenes=[0], scene_labels=["road", "tree"]),
            _record(query=2, scenes=[1], scene_labels=[])]
    rep = Report.from_records(recs, n_db=10, metadata={"scene_classes": ["road", "tree"]})
    assert rep.summary["scene_precision_at_1"] == 1.0 and rep.summary["scene_n_labelled"] == 2
    with pytest.raises(MetricInputError, match="convert"):
        Report.from_records(recs, n_db=10)  # without the vocabulary, indices and names cannot be compared
    rep.save(tmp_path / "scenes")
    assert Report.load(tmp_path / "scenes") == rep


def test_recall_beyond_a_shallow_ranking_is_undefined_with_its_reason_on_disk(tmp_path):
    # every query ranks 5 of 30 rows; R@10 and R@20 cannot be read from them
    recs = [{"episode": 0, "query": i, "answer": i, "confidence": 1.0, "positives": [i],
             "ranking": [(i + 1) % 30, i, (i + 2) % 30, (i + 3) % 30, (i + 4) % 30] if i % 2 else
             [(i + j) % 30 for j in range(1, 6)]} for i in range(30)]
    report = Report.from_records(recs, n_db=30)
    s = report.summary
    assert s["recall_at_1_with_positive"] == 0.0 and s["recall_at_5_with_positive"] == 0.5
    for k in (10, 20):
        assert math.isnan(s[f"recall_at_{k}_with_positive"]) and math.isnan(s[f"recall_at_{k}_all_queries"])
    assert set(report.undefined) == {f"recall_at_{k}_{d}" for k in (10, 20) for d in ("with_positive", "all_queries")}
    assert "15 of 30 queries rank fewer than min(K, n_db) = 10" in report.undefined["recall_at_10_with_positive"]
    assert report.undefined_metrics() == report.undefined
    report.save(tmp_path / "run")
    on_disk = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert on_disk["metrics"]["recall_at_10_with_positive"] is None
    assert on_disk["metrics"]["recall_at_5_with_positive"] == 0.5
    assert on_disk["undefined"] == report.undefined
    loaded = Report.load(tmp_path / "run")
    assert loaded == report and loaded.undefined == report.undefined
    # a summary that states the undefined value (as placebench did, copying R@5) is refused with the reason
    on_disk["metrics"]["recall_at_10_with_positive"] = 0.5
    (tmp_path / "run" / "summary.json").write_text(json.dumps(on_disk))
    with pytest.raises(ReportError, match=r"metrics\.recall_at_10_with_positive = 0\.5 but it is undefined.*15 of 30"):
        Report.load(tmp_path / "run")


def test_operating_point_of_an_always_answering_run_equals_the_thresholded_run():
    recs = make_records(n=12, episodes=1)
    full = Report.from_records(recs, n_db=N_DB, tolerance=1)
    cut = Report.from_records([{**r, "answer": r["answer"] if r["confidence"] > 1.5 else -1} for r in recs],
                              n_db=N_DB, tolerance=1)
    op = full.operating_point(1.5)
    for key in ("precision", "recall", "recall_paper", "f1", "f1_paper", "tp", "fp", "fn", "tn"):
        assert op[key] == cut.summary[key], key
    assert full.operating_point(1.5, tolerance=3)["tp"] == cut.recompute(tolerance=3).summary["tp"]


@pytest.mark.parametrize(("field", "value"), [
    ("ranking", [0, 2**64 - 1]), ("ranking", np.array([2**64 - 1], dtype=np.uint64)),
    ("positives", [2**64 - 1]), ("answer", np.uint64(2**64 - 1)), ("episode", 2**70), ("query", 2**63),
])
def test_integers_past_int64_are_refused_before_any_cast(field, value):
    """Issue 21, item 7: a uint64 ``2**64 - 1`` must not become -1 (padding, abstain) nor an OverflowError."""
    rec = {"episode": 0, "query": 0, "answer": 0, "confidence": 1.0, "positives": [0], field: value}
    with pytest.raises(ReportError, match=f"record 0 field '{field}'.*expected .*64-bit integer"):
        Report.from_records([rec], n_db=2)
