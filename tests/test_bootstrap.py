"""The vectorised bootstrap: unit weights give the report's own summary, any weights give the metric of
the resampled rows, and the draws are reproducible."""

from __future__ import annotations

import numpy as np
import pytest

from placebench import bootstrap as BS
from placebench.report import Report


def make_report(seed: int, n: int = 90, *, abstain: float = 0.15, no_positive_every: int = 11,
                ties: bool = True, scenes: bool = True, answer_nothing: bool = False) -> Report:
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(n):
        right = rng.random() > 0.35
        answer = -1 if (answer_nothing or rng.random() < abstain) else (i if right else (i + n // 2) % n)
        conf = rng.random() + (0.5 if right else 0.0)
        if ties:
            conf = round(conf, 1)
        if i % 29 == 3:
            conf = float("inf")
        rec = {"episode": i % 2, "query": i, "answer": answer, "confidence": float(conf),
               "ranking": [i if right else (i + 3) % n, *((i + j) % n for j in range(5, 14))],
               "positives": [] if i % no_positive_every == 0 else list(range(max(0, i - 2), min(n, i + 3)))}
        if scenes:
            rec.update({"scenes": [i % 3, (i + 1) % 3, (i + 2) % 4], "scene_labels": [] if i % 7 == 0 else [i % 4]})
        recs.append(rec)
    return Report.from_records(recs, n_db=n)


CASES = [dict(seed=0), dict(seed=1, ties=False), dict(seed=2, abstain=0.0, no_positive_every=10**6),
         dict(seed=3, scenes=False, abstain=0.6), dict(seed=4, answer_nothing=True), dict(seed=5, n=3)]


@pytest.mark.parametrize("case", CASES, ids=lambda c: ",".join(f"{k}={v}" for k, v in c.items()))
def test_unit_weights_reproduce_the_reports_summary(case):
    r = make_report(**case)
    facts = BS.query_facts(r)
    names = [n for n in r.summary if facts.supports(n)]
    assert {"max_f1", "auprc", "precision", "recall_at_1_with_positive", "extended_precision"} <= set(names)
    got = BS.metric_samples(facts, np.ones((1, r.__len__())), names)
    for name in names:
        assert got[name][0] == pytest.approx(r.summary[name], abs=1e-12), name


@pytest.mark.parametrize("case", CASES[:4], ids=str)
def test_integer_weights_equal_the_summary_of_the_repeated_rows(case):
    r = make_report(**case)
    facts = BS.query_facts(r)
    names = [n for n in r.summary if facts.supports(n)]
    rng = np.random.default_rng(7)
    w = np.bincount(rng.integers(0, len(r), len(r)), minlength=len(r))
    repeated = Report(r.queries.drop(columns=["outcome"]).iloc[np.repeat(np.arange(len(r)), w)]
                      .reset_index(drop=True), n_db=r.n_db)
    got = BS.metric_samples(facts, w[None, :].astype(float), names)
    for name in names:
        assert got[name][0] == pytest.approx(repeated.summary[name], abs=1e-12), name


def test_undefined_recall_at_k_is_not_resampled():
    r = make_report(0)
    facts = BS.query_facts(r)
    assert np.isnan(r.summary["recall_at_20_with_positive"])  # rankings hold 10 rows
    assert facts.supports("recall_at_10_with_positive") and not facts.supports("recall_at_20_with_positive")
    assert not facts.supports("step_ms_p50")
    with pytest.raises(KeyError, match="recall_at_20_with_positive"):
        BS.metric_samples(facts, np.ones((1, len(r))), ["recall_at_20_with_positive"])


def test_weights_are_resamples_of_n_rows_and_reproducible_per_seed():
    chunks = list(BS.resample_weights(50, 1000, seed=4))
    w = np.concatenate(chunks)
    assert w.shape == (1000, 50) and (w.sum(axis=1) == 50).all() and (w >= 0).all()
    assert np.array_equal(w, np.concatenate(list(BS.resample_weights(50, 1000, seed=4))))
    assert not np.array_equal(w, np.concatenate(list(BS.resample_weights(50, 1000, seed=5))))
    assert w.mean() == pytest.approx(1.0) and w.var() == pytest.approx(1 - 1 / 50, rel=0.05)  # multinomial


def test_percentile_interval_and_undefined_samples():
    assert BS.percentile_interval(np.arange(101.0)) == (2.5, 97.5)
    assert all(np.isnan(BS.percentile_interval(np.array([0.1, np.nan]))))
    assert all(np.isnan(BS.percentile_interval(np.zeros(0))))
