"""The vectorised bootstrap: unit weights give the report's own summary, any weights give the metric of
the resampled rows, and the draws are reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from placebench import bootstrap as BS
from placebench.report import Report


def make_report(seed: int, n: int = 90, *, abstain: float = 0.15, no_positive_every: int = 11,
                ties: bool = True, scenes: bool = True, answer_nothing: bool = False,
                wrong_last: bool = False) -> Report:
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(n):
        right = rng.random() > 0.35
        answer = -1 if (answer_nothing or rng.random() < abstain) else (i if right else (i + n // 2) % n)
        conf = (1 + rng.random() if right else 0.1) if wrong_last else rng.random() + (0.5 if right else 0.0)
        if ties:
            conf = round(conf, 1)
        if i % 29 == 3 and (right or not wrong_last):
            conf = float("inf")
        guess = i if right else (i + n // 2) % n
        candidate = guess if (answer < 0 and i % 3) else -1  # most abstentions keep their best guess
        rec = {"episode": i % 2, "query": i, "answer": answer, "candidate": candidate, "confidence": float(conf),
               "ranking": [i if right else (i + 3) % n, *((i + j) % n for j in range(5, 14))],
               "positives": [] if i % no_positive_every == 0 else list(range(max(0, i - 2), min(n, i + 3)))}
        if scenes:
            rec.update({"scenes": [i % 3, (i + 1) % 3, (i + 2) % 4], "scene_labels": [] if i % 7 == 0 else [i % 4]})
        recs.append(rec)
    return Report.from_records(recs, n_db=n)


CASES = [dict(seed=0), dict(seed=1, ties=False), dict(seed=2, abstain=0.0, no_positive_every=10**6),
         dict(seed=3, scenes=False, abstain=0.6), dict(seed=4, answer_nothing=True), dict(seed=5, n=3),
         dict(seed=6, n=300, ties=False, wrong_last=True, no_positive_every=10**6, abstain=0.0)]


@pytest.mark.parametrize("case", CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_unit_weights_reproduce_the_reports_summary(case):
    r = make_report(**case)
    facts = BS.query_facts(r)
    names = [n for n in r.summary if facts.supports(n)]
    assert {"max_f1", "auprc", "precision", "recall_at_1_with_positive", "extended_precision"} <= set(names)
    got = BS.metric_samples(facts, np.ones((len(r), 1)), names)
    for name in names:
        assert got[name][0] == pytest.approx(r.summary[name], abs=1e-12), name


def _columns(r: Report) -> np.ndarray:
    """Weight columns that stress the curve: a bootstrap draw, the most confident rows left out (the
    curve's first thresholds absent), every correct answer left out, and one row drawn n times."""
    n = len(r)
    rng = np.random.default_rng(7)
    draw = np.bincount(rng.integers(0, n, n), minlength=n)
    conf = r.queries["confidence"].to_numpy()
    answered = r.queries["answer"].to_numpy() >= 0
    top = np.zeros(n, dtype=int)
    top[np.argsort(-np.where(answered, conf, -1.0), kind="stable")[3:]] = 1
    no_tp = (r.queries["outcome"] != "TP").to_numpy().astype(int)
    one = np.zeros(n, dtype=int)
    one[n // 2] = n
    return np.stack([draw, top, no_tp if no_tp.any() else draw, one], axis=1)


@pytest.mark.parametrize("case", CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_integer_weights_equal_the_summary_of_the_repeated_rows(case):
    r = make_report(**case)
    facts = BS.query_facts(r)
    names = [n for n in r.summary if facts.supports(n)]
    w = _columns(r)
    got = BS.metric_samples(facts, w.astype(float), names)
    for j in np.flatnonzero(w.sum(axis=0) > 0):
        rows = np.repeat(np.arange(len(r)), w[:, j])
        repeated = Report(r.queries.drop(columns=["outcome"]).iloc[rows].reset_index(drop=True), n_db=r.n_db)
        for name in names:
            assert got[name][j] == pytest.approx(repeated.summary[name], abs=1e-12), (j, name)


def test_undefined_recall_at_k_is_not_resampled():
    r = make_report(0)
    facts = BS.query_facts(r)
    assert np.isnan(r.summary["recall_at_20_with_positive"])  # rankings hold 10 rows
    assert facts.supports("recall_at_10_with_positive") and not facts.supports("recall_at_20_with_positive")
    assert not facts.supports("step_ms_p50")
    with pytest.raises(KeyError, match="recall_at_20_with_positive"):
        BS.metric_samples(facts, np.ones((len(r), 1)), ["recall_at_20_with_positive"])


def test_weights_are_resamples_of_n_rows_and_reproducible_per_seed():
    w = np.concatenate(list(BS.resample_weights(50, 1000, seed=4)), axis=1)
    assert w.shape == (50, 1000) and (w.sum(axis=0) == 50).all() and (w >= 0).all()
    assert np.array_equal(w, np.concatenate(list(BS.resample_weights(50, 1000, seed=4)), axis=1))
    assert not np.array_equal(w, np.concatenate(list(BS.resample_weights(50, 1000, seed=5)), axis=1))
    assert np.array_equal(w, np.concatenate(BS.weights(50, 1000, 4), axis=1))
    assert w.mean() == pytest.approx(1.0) and w.var() == pytest.approx(1 - 1 / 50, rel=0.05)  # multinomial


def test_percentile_interval_and_undefined_samples():
    assert BS.percentile_interval(np.arange(101.0)) == (2.5, 97.5)
    assert all(np.isnan(BS.percentile_interval(np.array([0.1, np.nan]))))
    assert all(np.isnan(BS.percentile_interval(np.zeros(0))))


def test_prefix_counts():
    a = np.array([[0, 0, 1], [0, 1, 1]] + [[0, 1, 1]] * 20 + [[1, 1, 1]], dtype=float)
    assert BS._prefix_count(a, 0.0).tolist() == [22, 1, 0]
    assert BS._prefix_count(1.0 - a, 1.0).tolist() == [22, 1, 0]


@pytest.mark.parametrize("rows", [1, 2, 3, 7, 16, 17, 50])
def test_row_cumsum_equals_numpys(rows):
    a = np.floor(np.random.default_rng(rows).random((rows, 5)) * 4)
    assert np.array_equal(BS._cumsum_rows(a.copy()), np.cumsum(a, axis=0))


def test_abstentions_with_a_candidate_join_the_curve_but_not_the_operating_point():
    """Reports that record an abstention's best guess (a ``candidate`` column, -1 = none) sweep the curve
    over the guesses, while precision/recall stay those of the localizer's own decisions."""
    r = make_report(0, abstain=0.4, ties=False, scenes=False)
    rng = np.random.default_rng(3)
    n = len(r)
    abstained = (r.queries["answer"] < 0).to_numpy()
    candidate = np.where(abstained & (rng.random(n) < 0.7), rng.integers(0, n, n), -1)
    candidate[np.flatnonzero(abstained)[:5]] = np.flatnonzero(abstained)[:5]  # a few right guesses
    r.queries["candidate"] = candidate
    guessed = Report(r.queries.drop(columns=["outcome", "candidate"]).assign(
        answer=np.where(abstained, candidate, r.queries["answer"])), n_db=r.n_db)
    facts = BS.query_facts(r)
    assert facts.m == int((guessed.queries["answer"] >= 0).sum()) > int((~abstained).sum())
    got = BS.metric_samples(facts, np.ones((n, 1)), [*BS.CURVE_METRICS, *BS.POINT_METRICS])
    for name in BS.CURVE_METRICS:
        assert got[name][0] == pytest.approx(guessed.summary[name], abs=1e-12), name
    for name in BS.POINT_METRICS:
        assert got[name][0] == pytest.approx(r.summary[name], abs=1e-12), name


@pytest.mark.parametrize("ties", [True, False])
def test_a_single_reports_bootstrap_equals_its_weights_applied_to_the_canonical_rows(ties):
    """Alone, a report's resamples weigh its canonical rows and reuse the weights' cumulative counts."""
    r = make_report(2, ties=ties)
    facts = BS.query_facts(r)
    names = [n for n in r.summary if facts.supports(n)]
    got = BS.bootstrap_samples(facts, names, resamples=50, seed=1)[0]
    w = np.concatenate(BS.weights(len(r), 50, 1), axis=1)
    want = BS.metric_samples(facts, w, names, canonical=True)
    for name in names:
        assert np.allclose(got[name], want[name], rtol=0, atol=1e-12), name
