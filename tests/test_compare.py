"""`paired_comparison`: B - A over the same queries with a paired-bootstrap interval, and its refusals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from placebench.compare import PairedComparison, paired_comparison
from placebench.errors import ComparisonError, PlacebenchError, UnknownNameError
from placebench.report import Report

N = 120


def records(*, error_rate: float, seed: int, n: int = N, tolerance: int = 2, episode: int = 0) -> list[dict]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        right = rng.random() > error_rate
        answer = i if right else (i + n // 2) % n
        out.append({"episode": episode, "query": i, "answer": answer,
                    "confidence": float(rng.random() + (0.8 if right else 0.0)),
                    "ranking": [answer, *((answer + j) % n for j in range(7, 16))],
                    "positives": list(range(max(0, i - tolerance), min(n, i + tolerance + 1)))})
    return out


def report(*, error_rate: float, seed: int, fingerprint: str = "fp", **kw) -> Report:
    md = {"dataset": {"name": "toy", "fingerprint": fingerprint}, "localizer": {"name": f"loc{seed}"}}
    return Report.from_records(records(error_rate=error_rate, seed=seed, **kw), n_db=kw.get("n", N), metadata=md)


def test_a_run_against_its_own_copy_differs_by_exactly_zero(tmp_path):
    a = report(error_rate=0.3, seed=1)
    a.save(tmp_path / "a")
    copy = Report.load(tmp_path / "a")
    for metric in ("max_f1", "auprc", "precision", "recall_at_1_with_positive", "extended_precision"):
        c = paired_comparison(a, copy, metric=metric)
        assert (c.difference, c.ci95, c.p_b_better, c.queries) == (0.0, (0.0, 0.0), 0.0, N)
        assert c.a == c.b == a.summary[metric]


def test_a_better_run_is_b_minus_a_with_an_interval_around_it():
    a, b = report(error_rate=0.5, seed=1), report(error_rate=0.1, seed=2)
    c = paired_comparison(a, b, metric="max_f1", resamples=500, seed=3)
    assert isinstance(c, PairedComparison)
    assert c.a == a.summary["max_f1"] and c.b == b.summary["max_f1"] and c.difference == c.b - c.a > 0
    assert c.ci95[0] < c.difference < c.ci95[1] and c.ci95[0] > 0 and c.p_b_better == 1.0
    reverse = paired_comparison(b, a, metric="max_f1", resamples=500, seed=3)
    assert reverse.difference == -c.difference and reverse.p_b_better == 0.0
    assert reverse.ci95 == pytest.approx((-c.ci95[1], -c.ci95[0]))  # the same resamples, mirrored
    assert paired_comparison(a, b, metric="max_f1", resamples=500, seed=3) == c  # fixed seed: reproducible
    assert json.loads(json.dumps(c.to_dict())) == {
        "metric": "max_f1", "a": c.a, "b": c.b, "difference": c.difference, "ci95": list(c.ci95),
        "p_b_better": c.p_b_better, "queries": N}


def test_rows_are_paired_by_episode_and_step_not_by_position():
    a, b = report(error_rate=0.5, seed=1), report(error_rate=0.1, seed=2)
    shuffled = b.queries.drop(columns=["outcome"]).iloc[::-1].reset_index(drop=True)
    b_reversed = Report(shuffled, n_db=N, metadata=b.metadata)
    assert paired_comparison(a, b_reversed, resamples=200) == paired_comparison(a, b, resamples=200)


def test_lower_is_better_metrics_count_b_beating_a_when_b_is_lower():
    a, b = report(error_rate=0.5, seed=1), report(error_rate=0.1, seed=2)
    c = paired_comparison(a, b, metric="fp", resamples=200)
    assert c.difference < 0 and c.p_b_better == 1.0


def test_runs_over_different_queries_are_refused_naming_what_differs():
    a = report(error_rate=0.3, seed=1)
    with pytest.raises(ComparisonError, match=r"different queries: 20 \(episode, step\) only in A"):
        paired_comparison(a, Report(a.queries.drop(columns=["outcome"]).iloc[:N - 20], n_db=N, metadata=a.metadata))
    other_episode = report(error_rate=0.3, seed=1, episode=1)
    with pytest.raises(ComparisonError, match=r"only in A \(first \(0, 0\)\); 120 \(episode, step\) only in B"):
        paired_comparison(a, other_episode)
    q = a.queries.drop(columns=["outcome"]).copy()
    q.loc[5, "query"] = 6
    q.at[5, "positives"] = tuple(range(4, 9))
    with pytest.raises(ComparisonError, match=r"A scored query 5 and B query 6"):
        paired_comparison(a, Report(q, n_db=N, metadata=a.metadata))


def test_runs_over_different_ground_truth_or_datasets_are_refused():
    a = report(error_rate=0.3, seed=1)
    wider = report(error_rate=0.3, seed=2, tolerance=3)
    with pytest.raises(ComparisonError, match=r"different ground truth: query 0 .* positives \[0, 1, 2\] in A and "
                                              r"\[0, 1, 2, 3\] in B \(120 queries differ"):
        paired_comparison(a, wider)
    with pytest.raises(ComparisonError, match=r"fingerprint 'fp' in A, 'other' in B"):
        paired_comparison(a, report(error_rate=0.3, seed=2, fingerprint="other"))
    bigger = Report(a.queries.drop(columns=["outcome"]), n_db=N + 1, metadata=a.metadata)
    with pytest.raises(ComparisonError, match=r"n_db = 120 in A, 121 in B"):
        paired_comparison(a, bigger)
    assert issubclass(ComparisonError, PlacebenchError) and issubclass(ComparisonError, ValueError)


def test_undefined_unknown_or_missing_metrics_are_refused():
    a, b = report(error_rate=0.3, seed=1), report(error_rate=0.1, seed=2)
    assert math.isnan(a.summary["recall_at_20_with_positive"])  # rankings hold 10 rows
    with pytest.raises(ComparisonError, match=r"'recall_at_20_with_positive' is undefined for run A: .*rank fewer"):
        paired_comparison(a, b, metric="recall_at_20_with_positive")
    with pytest.raises(UnknownNameError, match="unknown metric 'f2'"):
        paired_comparison(a, b, metric="f2")
    with pytest.raises(ComparisonError, match="needs data run A lacks"):
        paired_comparison(a, b, metric="scene_precision_at_1")
    with pytest.raises(ComparisonError, match="resamples must be a positive integer"):
        paired_comparison(a, b, resamples=0)


def test_compare_two_localizers_over_the_same_synthetic_queries():
    from placebench.evaluation import evaluate
    from placebench.registry import create_localizer

    kw = {"progress": False, "preset": "easy", "num_frames": 60, "image_size": [24, 24]}
    rand = evaluate(create_localizer("random"), "placebench/Synthetic-v0", **kw)
    pixels = evaluate(create_localizer("pixel-nn"), "placebench/Synthetic-v0", **kw)
    c = paired_comparison(rand, pixels, metric="max_f1", resamples=300)
    assert c.queries == len(rand) == len(pixels)
    assert c.difference == pixels.summary["max_f1"] - rand.summary["max_f1"]
    assert c.ci95[0] <= c.difference <= c.ci95[1]
    assert c.difference > 0.3 and c.ci95[0] > 0 and c.p_b_better > 0.99
    same = paired_comparison(pixels, pixels, metric="auprc", resamples=300)
    assert (same.difference, same.ci95) == (0.0, (0.0, 0.0))


def test_the_compare_command_prints_text_and_json_and_refuses_other_queries(tmp_path, capsys):
    from placebench.cli.main import main

    report(error_rate=0.5, seed=1).save(tmp_path / "a")
    report(error_rate=0.1, seed=2).save(tmp_path / "b")
    report(error_rate=0.1, seed=2, episode=3).save(tmp_path / "c")
    a, b, c = (str(tmp_path / x) for x in "abc")
    assert main(["compare", a, b, "--metric", "auprc", "--format", "json", "--resamples", "200", "--seed", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == paired_comparison(Report.load(a), Report.load(b), metric="auprc", resamples=200, seed=1).to_dict()
    assert list(out) == ["metric", "a", "b", "difference", "ci95", "p_b_better", "queries"]
    assert main(["compare", a, b]) == 0
    text = capsys.readouterr().out
    assert "max_f1 over 120 paired queries (bootstrap: 1000 resamples, seed 0)" in text
    assert "B is better at 95%" in text and "B beats A in 100.0% of resamples" in text
    assert main(["compare", b, b]) == 0
    assert "B - A = +0.0000, 95% interval [+0.0000, +0.0000]; the interval holds 0" in capsys.readouterr().out
    assert main(["compare", a, c]) == 2
    assert "placebench compare: error: the runs scored different queries" in capsys.readouterr().err
    assert main(["compare", a, str(tmp_path / "nowhere")]) == 2


def test_paired_comparison_is_exported_lazily():
    import placebench

    assert placebench.paired_comparison is paired_comparison and "paired_comparison" in dir(placebench)


def test_compare_notes_a_curve_that_is_not_whole(tmp_path, capsys):
    from placebench.cli.main import main

    cut = records(error_rate=0.3, seed=1)
    for rec in cut[:10]:
        rec["answer"] = -1  # abstentions without a candidate: the curve stops at the localizer's threshold
    md = {"dataset": {"name": "toy", "fingerprint": "fp"}, "localizer": {"name": "cut"}}
    Report.from_records(cut, n_db=N, metadata=md).save(tmp_path / "cut")
    report(error_rate=0.3, seed=2).save(tmp_path / "whole")
    assert main(["compare", str(tmp_path / "whole"), str(tmp_path / "cut"), "--resamples", "100"]) == 0
    err = capsys.readouterr().err
    assert "note: run B" in err and "its PR curve is not whole: 10 abstentions name no candidate" in err
    assert "run A" not in err
    assert main(["compare", str(tmp_path / "whole"), str(tmp_path / "cut"), "--metric", "precision"]) == 0
    assert capsys.readouterr().err == ""  # the operating point is not a curve metric


def test_runs_with_other_scene_labels_are_refused_naming_the_query():
    a = report(error_rate=0.3, seed=1)
    q = a.queries.drop(columns=["outcome"]).copy()
    q["scene_labels"] = [("street",) if i == 7 else () for i in range(N)]
    with pytest.raises(ComparisonError, match=r"different scene labels: query 7 at \(episode, step\) = \(0, 7\) "
                                              r"has \[\] in A and \['street'\] in B \(1 queries differ\)"):
        paired_comparison(a, Report(q, n_db=N, metadata=a.metadata))
