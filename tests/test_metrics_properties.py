"""Property tests (hypothesis) for placebench.metrics, plus a brute-force check of the PR curve."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from placebench import metrics as M

RATE_KEYS = [k for k, m in M.METRICS.items() if m.needs == "answers" and k not in
             ("tp", "fp", "fn", "tn", "n_queries", "n_with_positive", "n_answered", "n_candidates", "n_no_guess")]
SETTINGS = settings(max_examples=60, deadline=None)


@st.composite
def runs(draw, *, all_positive: bool = False):
    n_db = draw(st.integers(1, 8))
    n = draw(st.integers(0, 25))
    answers = draw(st.lists(st.integers(-1, n_db - 1), min_size=n, max_size=n))
    conf = draw(st.lists(st.sampled_from([0.0, 0.5, 1.0, 2.0, 3.5, math.inf, -4.0]), min_size=n, max_size=n))
    min_pos = 1 if all_positive else 0
    positives = [draw(st.lists(st.integers(0, n_db - 1), min_size=min_pos, max_size=3, unique=True))
                 for _ in range(n)]
    return {"answers": answers, "confidences": conf, "positives": positives, "n_db": n_db}


@SETTINGS
@given(runs())
def test_every_rate_is_in_unit_interval_and_auprc_at_most_one(run):
    s = M.localization_summary(**run)
    for key in RATE_KEYS:
        assert 0.0 <= s[key] <= 1.0, key
    assert s["auprc"] <= 1.0 and s["auprc_paper"] <= 1.0
    assert s["tp"] + s["fp"] + s["fn"] + s["tn"] == s["n_queries"]


@SETTINGS
@given(runs(all_positive=True))
def test_standard_recall_never_exceeds_precision_when_every_query_has_a_positive(run):
    s = M.localization_summary(**run)
    assert s["recall"] <= s["precision"] + 1e-12
    assert s["recall"] <= s["recall_paper"] + 1e-12


@SETTINGS
@given(runs(), st.randoms(use_true_random=False))
def test_permuting_queries_changes_nothing(run, rnd):
    order = list(range(len(run["answers"])))
    rnd.shuffle(order)
    perm = {k: [v[i] for i in order] if isinstance(v, list) else v for k, v in run.items()}
    assert M.localization_summary(**perm) == pytest.approx(M.localization_summary(**run))
    rankings = [[a] if a >= 0 else [] for a in run["answers"]]
    assert M.recall_at_k(rankings=[rankings[i] for i in order], positives=perm["positives"]) == pytest.approx(
        M.recall_at_k(rankings=rankings, positives=run["positives"]), nan_ok=True)


@SETTINGS
@given(runs(), st.data())
def test_turning_a_wrong_answer_into_an_abstention_never_lowers_precision(run, data):
    outcome = M.outcomes(answers=run["answers"], positives=run["positives"])
    wrong = [i for i, o in enumerate(outcome) if o == "FP"]
    if not wrong:
        return
    i = data.draw(st.sampled_from(wrong))
    before = M.localization_summary(**run)
    answers = list(run["answers"])
    answers[i] = -1
    after = M.localization_summary(**{**run, "answers": answers})
    assert after["precision"] >= before["precision"]


@SETTINGS
@given(runs(), st.data())
def test_recall_at_k_non_decreasing_in_k(run, data):
    n_db = run["n_db"]
    rankings = [data.draw(st.lists(st.integers(0, n_db - 1), max_size=6)) for _ in run["answers"]]
    ks = (1, 2, 3, 5, 10)
    r = M.recall_at_k(rankings=rankings, positives=run["positives"], ks=ks, n_db=n_db)
    for d in ("with_positive", "all_queries"):
        values = [r[f"recall_at_{k}_{d}"] for k in ks]
        defined = [v for v in values if not math.isnan(v)]
        # defined for the smaller Ks, undefined (NaN) from some K on, and non-decreasing where defined
        assert values[:len(defined)] == defined and defined == sorted(defined)
        assert all(0 <= v <= 1 for v in defined)
    assert all(r[f"recall_at_{k}_with_positive"] >= r[f"recall_at_{k}_all_queries"] for k in ks
               if not math.isnan(r[f"recall_at_{k}_with_positive"]))
    # undefined exactly when a query with a positive ranks fewer than min(K, n_db) rows, none positive
    for k in ks:
        short = any(p and not set(p) & set(rk) and len(rk) < min(k, n_db)
                    for p, rk in zip(run["positives"], rankings))
        assert math.isnan(r[f"recall_at_{k}_with_positive"]) == short


@SETTINGS
@given(st.lists(st.tuples(st.lists(st.integers(0, 5), max_size=5), st.sets(st.integers(0, 5), max_size=3)),
                max_size=15))
def test_scene_precision_non_decreasing_and_in_unit_interval(items):
    s = M.scene_precision_at_k(guesses=[g for g, _ in items], labels=[lab for _, lab in items], ks=(1, 3, 5))
    values = [s["scene_precision_at_1"], s["scene_precision_at_3"], s["scene_precision_at_5"]]
    assert values == sorted(values) and all(0 <= v <= 1 for v in values)


@SETTINGS
@given(runs())
def test_pr_curve_matches_brute_force_thresholding(run):
    """Each curve point equals the summary of the run thresholded at that confidence."""
    c = M.pr_curve(**run)
    a, conf = np.asarray(run["answers"]), np.asarray(run["confidences"])
    assert np.all(np.diff(c.recall) >= 0) and np.all(np.diff(c.recall_paper) >= -1e-12)
    for k in range(1, len(c)):
        kept = np.where((a >= 0) & (conf >= c.thresholds[k]), a, -1)
        s = M.localization_summary(answers=kept, confidences=conf, positives=run["positives"])
        assert (c.tp[k], c.fp[k], c.fn[k], c.tn[k]) == (s["tp"], s["fp"], s["fn"], s["tn"])
        assert c.precision[k] == pytest.approx(s["precision"])
        assert c.recall[k] == pytest.approx(s["recall"])
        assert c.recall_paper[k] == pytest.approx(s["recall_paper"])
    answered = conf[a >= 0]
    assert len(c) == 1 + np.unique(answered).size
