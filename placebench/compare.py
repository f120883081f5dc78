"""Paired comparison of two runs over the same queries: is B better than A, and how sure is that?

:func:`paired_comparison` pairs the rows of two reports by their key ``(episode, step)`` and checks that
they are the same queries scored against the same ground truth (same query index per key, same positives,
same database size and dataset fingerprint); anything else raises :class:`ComparisonError` naming what
differs. It then draws ``resamples`` paired bootstrap resamples of the queries (the *same* rows for both
runs in each resample, :func:`placebench.bootstrap.resample_weights` with the fixed ``seed``) and computes
the metric of both runs on each resample (:mod:`placebench.bootstrap`, vectorised). With ``m_A``,
``m_B`` the metric of the full runs and ``m_A^b``, ``m_B^b`` on resample ``b``:

- ``difference = m_B - m_A``;
- ``ci95 = (q_2.5, q_97.5)`` of the ``B`` values ``d^b = m_B^b - m_A^b`` (percentile interval);
- ``p_b_better`` = the fraction of resamples in which B beats A: ``d^b > 0`` for a metric where higher is
  better, ``d^b < 0`` for one where lower is (``fp``, ``fn``); ties count as "not better".

Pairing removes the query-difficulty variance the two runs share, so the interval is much narrower than
two independent intervals would suggest. A run compared with a copy of itself gives ``difference = 0``
and ``ci95 = (0, 0)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from placebench import bootstrap as BS
from placebench import metrics as M
from placebench.errors import ComparisonError
from placebench.report import Report

KEY_COLUMNS = ("episode", "step")
DEFAULT_RESAMPLES = 1000


@dataclass(frozen=True)
class PairedComparison:
    """The outcome of :func:`paired_comparison` (see the module docstring for the definitions)."""

    metric: str
    a: float
    b: float
    difference: float
    ci95: tuple[float, float]
    p_b_better: float
    queries: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: ``metric, a, b, difference, ci95 ([low, high]), p_b_better, queries``."""
        return {"metric": self.metric, "a": self.a, "b": self.b, "difference": self.difference,
                "ci95": [self.ci95[0], self.ci95[1]], "p_b_better": self.p_b_better, "queries": self.queries}


def _keys(report: Report, which: str) -> list[tuple[int, int]]:
    keys = list(zip(*(report.queries[c].tolist() for c in KEY_COLUMNS)))
    if len(set(keys)) != len(keys):
        seen: set[tuple[int, int]] = set()
        twice = next(k for k in keys if k in seen or seen.add(k))  # type: ignore[func-returns-value]
        raise ComparisonError(f"run {which} scores (episode, step) = {twice} more than once; a report has one row "
                              "per episode step")
    return keys


def _fingerprint(report: Report) -> Any:
    return (report.metadata.get("dataset") or {}).get("fingerprint")


def _aligned(a: Report, b: Report) -> Report:
    """``b`` with its rows in ``a``'s order, after checking both score the same queries and ground truth."""
    if a.n_db != b.n_db:
        raise ComparisonError(f"the runs use different databases: n_db = {a.n_db} in A, {b.n_db} in B")
    fa, fb = _fingerprint(a), _fingerprint(b)
    if fa != fb:
        raise ComparisonError(f"the runs use different datasets: fingerprint {fa!r} in A, {fb!r} in B "
                              "(another route seed or dataset version)")
    ka, kb = _keys(a, "A"), _keys(b, "B")
    if set(ka) != set(kb):
        only_a, only_b = sorted(set(ka) - set(kb)), sorted(set(kb) - set(ka))
        parts = [f"{len(x)} (episode, step) only in {w} (first {x[0]})" for w, x in (("A", only_a), ("B", only_b))
                 if x]
        raise ComparisonError(f"the runs scored different queries: {'; '.join(parts)}; compare runs of the same "
                              "environment, protocol, episodes and reset seed")
    where = {k: i for i, k in enumerate(kb)}
    order = np.fromiter((where[k] for k in ka), dtype=np.int64, count=len(ka))
    qa, qb = a.queries, b.queries.iloc[order].reset_index(drop=True)
    diff = np.flatnonzero(qa["query"].to_numpy() != qb["query"].to_numpy())
    if diff.size:
        i = int(diff[0])
        raise ComparisonError(f"the runs scored different queries: at (episode, step) = {ka[i]} A scored query "
                              f"{int(qa['query'][i])} and B query {int(qb['query'][i])} ({diff.size} such steps)")
    bad = [i for i, (x, y) in enumerate(zip(qa["positives"], qb["positives"])) if tuple(x) != tuple(y)]
    if bad:
        i = bad[0]
        raise ComparisonError(f"the runs use different ground truth: query {int(qa['query'][i])} at (episode, "
                              f"step) = {ka[i]} has positives {list(qa['positives'][i])[:8]} in A and "
                              f"{list(qb['positives'][i])[:8]} in B ({len(bad)} queries differ; ground truth "
                              f"{(a.metadata.get('ground_truth') or {}).get('rule')!r} vs "
                              f"{(b.metadata.get('ground_truth') or {}).get('rule')!r})")
    scenes = [i for i, (x, y) in enumerate(zip(qa["scene_labels"], qb["scene_labels"])) if list(x) != list(y)]
    if scenes:
        i = scenes[0]
        raise ComparisonError(f"the runs use different scene labels: query {int(qa['query'][i])} at (episode, step) "
                              f"= {ka[i]} has {list(qa['scene_labels'][i])} in A and {list(qb['scene_labels'][i])} "
                              f"in B ({len(scenes)} queries differ)")
    return Report(qb.drop(columns=["outcome"]), n_db=b.n_db, metadata=b.metadata, tolerance=b.tolerance,
                  candidates_recorded=b.candidates_recorded)


def _value(report: Report, metric: str, which: str) -> float:
    if metric not in report.summary:
        raise ComparisonError(f"metric {metric!r} needs data run {which} lacks (rankings or scene labels)")
    value = float(report.summary[metric])
    if math.isnan(value):
        raise ComparisonError(f"metric {metric!r} is undefined for run {which}: "
                              f"{report.undefined.get(metric, 'no reason recorded')}")
    return value


def paired_comparison(a: Report, b: Report, *, metric: str = "max_f1", resamples: int = DEFAULT_RESAMPLES,
                      seed: int = 0) -> PairedComparison:
    """``metric`` of run ``b`` minus that of run ``a`` over their common queries, with a paired-bootstrap
    95% percentile interval and the fraction of resamples in which B beats A (module docstring).

    Raises :class:`ComparisonError` when the runs scored different queries (``(episode, step)`` keys or the
    query index at a key), use different ground truth (positives), databases (``n_db``) or datasets
    (``metadata.dataset.fingerprint``), or when the metric is undefined or missing for one of them;
    :class:`placebench.errors.UnknownNameError` for an unregistered metric.
    """
    info = M.get_metric(metric)
    if isinstance(resamples, bool) or not isinstance(resamples, (int, np.integer)) or resamples < 1:
        raise ComparisonError(f"resamples must be a positive integer, got {resamples!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ComparisonError(f"seed must be a non-negative integer, got {seed!r}")
    b_aligned = _aligned(a, b)
    va, vb = _value(a, metric, "A"), _value(b_aligned, metric, "B")
    fa, fb = BS.query_facts(a), BS.query_facts(b_aligned)
    if not (fa.supports(metric) and fb.supports(metric)):
        raise ComparisonError(f"metric {metric!r} cannot be resampled query by query")
    sa, sb = BS.bootstrap_samples(fa, [metric], resamples=int(resamples), seed=int(seed), others=[fb])
    d = sb[metric] - sa[metric]
    better = d > 0 if info.higher_is_better else d < 0
    lo, hi = BS.percentile_interval(d)
    return PairedComparison(metric=metric, a=va, b=vb, difference=vb - va, ci95=(lo, hi),
                            p_b_better=float(np.mean(better)), queries=len(a))


__all__ = ["DEFAULT_RESAMPLES", "KEY_COLUMNS", "PairedComparison", "paired_comparison"]
