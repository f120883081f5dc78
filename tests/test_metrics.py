"""Hand-computed values for every metric in placebench.metrics, edge cases, and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from placebench import metrics as M
from placebench.errors import MetricInputError, UnknownNameError

INF = math.inf

# Case B: six queries. q0 correct (0.9), q1 wrong (0.8), q2 abstains with a positive, q3 answers a query
# without positive (0.8), q4 abstains without positive, q5 correct with +inf confidence.
B = {
    "answers": [3, 1, -1, 5, -1, 2],
    "confidences": [0.9, 0.8, 0.1, 0.8, 0.2, INF],
    "positives": [[3, 4], [0], [2], [], [], [2]],
}


def test_outcomes_follow_table_10():
    out = M.outcomes(answers=B["answers"], positives=B["positives"])
    assert list(out) == ["TP", "FP", "FN", "FP", "TN", "TP"]


def test_paper_convention_recall_paper_exceeds_precision_but_recall_does_not():
    # 10 queries, all with a positive: 7 right, 3 wrong, none abstains.
    answers = [0, 1, 2, 3, 4, 5, 6, 0, 0, 0]
    positives = [[i] for i in range(10)]
    s = M.localization_summary(answers=answers, confidences=[1.0] * 10, positives=positives, n_db=10)
    assert (s["tp"], s["fp"], s["fn"], s["tn"]) == (7, 3, 0, 0)
    assert s["precision"] == pytest.approx(0.7)
    assert s["recall_paper"] == pytest.approx(1.0)  # a wrong answer is only an FP
    assert s["recall"] == pytest.approx(0.7)  # the VPR recall counts it as a miss too
    assert s["recall_paper"] > s["precision"] and s["recall"] <= s["precision"]
    assert s["f1_paper"] == pytest.approx(2 * 0.7 / 1.7)
    assert s["f1"] == pytest.approx(0.7)


def test_case_b_summary_by_hand():
    s = M.localization_summary(**B, n_db=6)
    # TP = {q0, q5}, FP = {q1, q3}, FN = {q2}, TN = {q4}; Q+ = 4 (q0, q1, q2, q5)
    assert (s["tp"], s["fp"], s["fn"], s["tn"]) == (2, 2, 1, 1)
    assert (s["n_queries"], s["n_with_positive"], s["n_answered"]) == (6, 4, 4)
    assert s["precision"] == pytest.approx(2 / 4)
    assert s["recall"] == pytest.approx(2 / 4)
    assert s["recall_paper"] == pytest.approx(2 / 3)
    assert s["f1"] == pytest.approx(0.5)
    assert s["f1_paper"] == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))
    # curve: anchor (R 0, P 1); t=inf: q5 -> (1/4, 1); t=0.9: +q0 -> (2/4, 1); t=0.8: +q1,q3 -> (2/4, 2/4)
    # paper recall at t=0.8: TP 2, FN = q2 only (q1 predicted) -> 2/3
    assert s["max_f1"] == pytest.approx(2 / 3)  # at (0.5, 1)
    assert s["max_f1_paper"] == pytest.approx(2 / 3)
    assert s["auprc"] == pytest.approx(0.25 * 1 + 0.25 * 1 + 0)
    assert s["auprc_paper"] == pytest.approx(0.25 + 0.25 + (2 / 3 - 0.5) * (1 + 0.5) / 2)
    assert s["recall_at_100p"] == pytest.approx(0.5)
    assert s["recall_paper_at_100p"] == pytest.approx(0.5)
    assert s["precision_at_top"] == 1.0
    assert s["extended_precision"] == pytest.approx((1.0 + 0.5) / 2)


def test_case_b_curve_points():
    c = M.pr_curve(**B)
    assert len(c) == 4
    assert math.isnan(c.thresholds[0]) and list(c.thresholds[1:]) == [INF, 0.9, 0.8]
    np.testing.assert_allclose(c.precision, [1, 1, 1, 0.5])
    np.testing.assert_allclose(c.recall, [0, 0.25, 0.5, 0.5])
    np.testing.assert_allclose(c.recall_paper, [0, 0.25, 0.5, 2 / 3])
    assert list(c.tp) == [0, 1, 2, 2] and list(c.fp) == [0, 0, 0, 2]
    assert list(c.fn) == [4, 3, 2, 1] and list(c.tn) == [2, 2, 2, 1]
    frame = c.to_frame()
    assert list(frame.columns[:4]) == ["threshold", "precision", "recall", "recall_paper"]
    np.testing.assert_allclose(frame["f1"], [0, 0.4, 2 / 3, 0.5])


def test_ties_move_together_and_ep_when_top_is_wrong():
    # two answers tie at the top, one wrong: P_R0 = 1/2, so R_P100 counts as 0
    s = M.localization_summary(answers=[0, 0, 2], confidences=[5.0, 5.0, 1.0], positives=[[0], [1], [2]])
    assert s["precision_at_top"] == pytest.approx(0.5)
    assert s["recall_at_100p"] == 0.0
    assert s["extended_precision"] == pytest.approx(0.25)
    c = M.pr_curve(answers=[0, 0, 2], confidences=[5.0, 5.0, 1.0], positives=[[0], [1], [2]])
    assert list(c.tp) == [0, 1, 2] and list(c.fp) == [0, 1, 1]


def test_all_confidences_equal():
    # 4 queries with positives: 3 right, 1 wrong, all at confidence 0.3 -> anchor + one point (0.75, 0.75)
    s = M.localization_summary(answers=[0, 1, 2, 0], confidences=[0.3] * 4, positives=[[0], [1], [2], [3]])
    c = M.pr_curve(answers=[0, 1, 2, 0], confidences=[0.3] * 4, positives=[[0], [1], [2], [3]])
    assert len(c) == 2
    assert s["auprc"] == pytest.approx(0.75 * (1 + 0.75) / 2)
    assert s["max_f1"] == pytest.approx(0.75)
    assert s["recall_at_100p"] == 0.0
    assert s["extended_precision"] == pytest.approx(0.75 / 2)
    assert s["recall_paper"] == pytest.approx(1.0)


ZERO_KEYS = ("precision", "recall", "recall_paper", "f1", "f1_paper", "max_f1", "max_f1_paper", "auprc",
             "auprc_paper", "recall_at_100p", "precision_at_top", "extended_precision")


def test_all_abstain_scores_zero_everywhere():
    s = M.localization_summary(answers=[-1, -1, -1], confidences=[0.0, 1.0, 2.0], positives=[[0], [], [1]])
    assert all(s[k] == 0.0 for k in ZERO_KEYS)
    assert (s["tp"], s["fp"], s["fn"], s["tn"]) == (0, 0, 2, 1)
    c = M.pr_curve(answers=[-1, -1, -1], confidences=[0.0, 1.0, 2.0], positives=[[0], [], [1]])
    assert len(c) == 1 and c.precision[0] == 1.0 and c.recall[0] == 0.0


def test_no_queries_at_all():
    s = M.localization_summary(answers=[], confidences=[], positives=[])
    assert all(s[k] == 0.0 for k in ZERO_KEYS) and s["n_queries"] == 0


def test_no_query_has_a_positive():
    s = M.localization_summary(answers=[0, -1, 1], confidences=[1.0, 1.0, 0.5], positives=[[], [], []])
    assert (s["tp"], s["fp"], s["fn"], s["tn"]) == (0, 2, 0, 1)
    assert s["recall"] == 0.0 and s["recall_paper"] == 0.0 and s["precision"] == 0.0
    assert s["auprc"] == 0.0 and s["n_with_positive"] == 0


def test_plus_inf_is_surest_nan_and_minus_inf_are_errors():
    s = M.localization_summary(answers=[0, 1], confidences=[INF, 1.0], positives=[[0], [0]])
    assert s["precision_at_top"] == 1.0 and s["recall_at_100p"] == 0.5
    for bad in (math.nan, -INF):
        with pytest.raises(MetricInputError, match=r"confidences\[1\]"):
            M.localization_summary(answers=[0, 1], confidences=[1.0, bad], positives=[[0], [0]])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"answers": [0, 1], "confidences": [1.0], "positives": [[0], [1]]}, "confidences has 1"),
    ({"answers": [0, 1], "confidences": [1.0, 1.0], "positives": [[0]]}, "positives has 1"),
    ({"answers": [0, 1], "confidences": [1.0, 1.0], "positives": [[0], [7]], "n_db": 5}, r"positives\[1\].*7"),
    ({"answers": [0, 1], "confidences": [1.0, 1.0], "positives": [[0], [-2]]}, r"positives\[1\].*-2"),
    ({"answers": [0, 9], "confidences": [1.0, 1.0], "positives": [[0], [1]], "n_db": 5}, r"answers\[1\] = 9"),
    ({"answers": [0, -3], "confidences": [1.0, 1.0], "positives": [[0], [1]]}, r"answers\[1\] = -3"),
    ({"answers": [0, 1.5], "confidences": [1.0, 1.0], "positives": [[0], [1]]}, "not an integer"),
    ({"answers": [0, 1], "confidences": [1.0, 1.0], "positives": [[0], [1]], "n_db": 0}, "n_db"),
])
def test_bad_localization_input(kwargs, match):
    with pytest.raises(MetricInputError, match=match):
        M.localization_summary(**kwargs)


def test_recall_at_k_by_hand_with_both_denominators():
    rankings = [[1, 3], [0], [0, 1, 3], None, [1], [0, 1, 2]]
    r = M.recall_at_k(rankings=rankings, positives=B["positives"], ks=(1, 2, 3))
    # first positive at rank: q0 -> 1, q1 -> 0, q5 -> 2; q2 ranks 3 rows, none positive; q3/q4 have no
    # positive (a miss whatever their ranking, even none)
    assert r["recall_at_1_with_positive"] == pytest.approx(1 / 4)
    assert r["recall_at_2_with_positive"] == pytest.approx(2 / 4)
    assert r["recall_at_3_with_positive"] == pytest.approx(3 / 4)
    assert r["recall_at_1_all_queries"] == pytest.approx(1 / 6)
    assert r["recall_at_3_all_queries"] == pytest.approx(3 / 6)
    assert set(M.recall_at_k(rankings=rankings, positives=B["positives"])) == {
        f"recall_at_{k}_{d}" for k in (1, 5, 10, 20) for d in ("with_positive", "all_queries")}


def test_recall_at_k_beyond_a_short_ranking_is_undefined_not_copied():
    # every query ranks 5 rows; q1's positive is not among them, so its hit at 10 is unknown
    rankings = [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9], [10, 11, 12, 13, 14]]
    positives = [[2], [15], []]
    values, reasons = M.recall_at_k_with_reasons(rankings=rankings, positives=positives, ks=(1, 5, 10, 20),
                                                 n_db=30)
    assert values["recall_at_5_with_positive"] == pytest.approx(1 / 2)
    assert values["recall_at_5_all_queries"] == pytest.approx(1 / 3)
    for k in (10, 20):
        for d in ("with_positive", "all_queries"):
            assert math.isnan(values[f"recall_at_{k}_{d}"])
            assert "1 of 3 queries" in reasons[f"recall_at_{k}_{d}"]
            assert f"min(K, n_db) = {k}" in reasons[f"recall_at_{k}_{d}"]
    assert set(reasons) == {f"recall_at_{k}_{d}" for k in (10, 20) for d in ("with_positive", "all_queries")}
    assert M.recall_at_k(rankings=rankings, positives=positives, ks=(10,), n_db=30)["recall_at_10_all_queries"] \
        != M.recall_at_k(rankings=rankings, positives=positives, ks=(5,), n_db=30)["recall_at_5_all_queries"]


def test_recall_at_k_is_decided_by_a_found_positive_or_the_whole_database():
    # q0 has its positive inside a 2-row ranking: a hit at every K >= 2 whatever the depth
    # q1 ranks all 3 database rows: a known miss at every K even though 3 < 10
    values, reasons = M.recall_at_k_with_reasons(rankings=[[1, 0], [2, 1, 0]], positives=[[0], []],
                                                 ks=(1, 2, 10), n_db=3)
    assert reasons == {}
    assert values["recall_at_1_with_positive"] == 0.0
    assert values["recall_at_2_with_positive"] == values["recall_at_10_with_positive"] == 1.0
    assert values["recall_at_10_all_queries"] == 0.5
    # without n_db the database size is unknown: a 3-row ranking does not decide K = 10
    values, reasons = M.recall_at_k_with_reasons(rankings=[[1, 2, 3]], positives=[[0]], ks=(3, 10))
    assert values["recall_at_3_with_positive"] == 0.0 and math.isnan(values["recall_at_10_with_positive"])
    # an empty ranking decides nothing for a query with a positive
    assert math.isnan(M.recall_at_k(rankings=[[]], positives=[[0]], ks=(1,))["recall_at_1_with_positive"])


def test_operating_point_thresholds_strictly_and_matches_the_abstaining_run():
    answers = [0, 1, 2, 3, -1]
    conf = [1.0, 1.2, 1.5, math.inf, 0.0]
    positives = [[0], [5], [2], [], [4]]
    op = M.operating_point(answers=answers, confidences=conf, positives=positives, threshold=1.2, n_db=6)
    # predicted: q2 (1.5, TP) and q3 (inf, FP: no positive); q0 and q1 (<= 1.2) abstain like q4
    thresholded = [a if c > 1.2 else -1 for a, c in zip(answers, conf)]
    direct = M.localization_summary(answers=thresholded, confidences=conf, positives=positives, n_db=6)
    assert (op["tp"], op["fp"], op["fn"], op["tn"]) == (1, 1, 3, 0)
    for key in ("precision", "recall", "recall_paper", "f1", "f1_paper", "tp", "fp", "fn", "tn", "n_answered"):
        assert op[key] == direct[key], key
    assert op["threshold"] == 1.2
    with pytest.raises(MetricInputError, match="threshold"):
        M.operating_point(answers=answers, confidences=conf, positives=positives, threshold=math.nan)


def test_recall_at_k_bad_input():
    with pytest.raises(MetricInputError, match="rankings has 1"):
        M.recall_at_k(rankings=[[0]], positives=[[0], [1]])
    with pytest.raises(MetricInputError, match="ks"):
        M.recall_at_k(rankings=[[0]], positives=[[0]], ks=(0, 1))
    with pytest.raises(MetricInputError, match=r"rankings\[0\]"):
        M.recall_at_k(rankings=[[0, 12]], positives=[[0]], n_db=10)


def test_scene_precision_at_k_by_hand():
    guesses = [["road", "tree", "car"], ["sky"], ["car", "road"], ["a", "b", "c", "d", "tree"]]
    labels = [{"car"}, {"tree", "road"}, set(), ["tree"]]
    s = M.scene_precision_at_k(guesses=guesses, labels=labels, ks=(1, 3, 5))
    # labelled: q0 (hit at rank 2), q1 (never), q3 (hit at rank 4); q2 unlabelled is excluded
    assert s["scene_n_labelled"] == 3
    assert s["scene_precision_at_1"] == 0.0
    assert s["scene_precision_at_3"] == pytest.approx(1 / 3)
    assert s["scene_precision_at_5"] == pytest.approx(2 / 3)
    idx = M.scene_precision_at_k(guesses=[[2, 1], [0]], labels=[[1], [0, 4]], ks=(1, 2))
    assert idx["scene_precision_at_1"] == 0.5 and idx["scene_precision_at_2"] == 1.0


def test_scene_precision_bad_input():
    with pytest.raises(MetricInputError, match="guesses has 1"):
        M.scene_precision_at_k(guesses=[[0]], labels=[[0], [1]])
    with pytest.raises(MetricInputError, match="convert"):
        M.scene_precision_at_k(guesses=[[0, 1]], labels=[["road"]])


def test_registry_knows_every_summary_key_and_rejects_unknown_names():
    s = M.localization_summary(**B)
    assert set(s) <= set(M.METRICS)
    assert M.get_metric("auprc").function is M.localization_summary
    with pytest.raises(UnknownNameError, match=r"known: .*precision") as err:
        M.get_metric("acuracy")
    assert "acuracy" in str(err.value) and isinstance(err.value, KeyError)
    with pytest.raises(UnknownNameError):
        M.check_metric_names(["recall", "recall@1"])


def test_rates_over_empty_sets_are_zero_and_say_so():
    # nothing answered, no query with a positive, no labelled image: every such rate is 0 (not NaN) ...
    s = M.localization_summary(answers=[-1, -1], confidences=[0.0, 0.0], positives=[[], []], n_db=3)
    assert s["precision"] == s["recall"] == s["recall_paper"] == s["f1"] == 0.0 and s["n_answered"] == 0
    assert M.recall_at_k(rankings=[[0, 1, 2]], positives=[[]], ks=(1,), n_db=3)["recall_at_1_with_positive"] == 0.0
    assert M.scene_precision_at_k(guesses=[["a"]], labels=[[]], ks=(1,))["scene_precision_at_1"] == 0.0
    # ... as sklearn's zero_division=0, which every rate's docstring and docs/reports.md's metrics section state
    for fn in (M.localization_summary, M.operating_point, M.pr_curve, M.recall_at_k, M.scene_precision_at_k):
        assert "zero_division=0" in " ".join(fn.__doc__.split()), fn.__name__
    page = (Path(__file__).resolve().parents[1] / "docs" / "reports.md").read_text(encoding="utf-8")
    metrics_section = page[page.index("## Metrics"):]
    assert "zero_division=0" in metrics_section
