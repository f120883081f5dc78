"""Bootstrap resampling of a run's queries: every summary metric of a report, for many resamples at once.

A resample draws ``n`` of a report's ``n`` scored rows (steps) with replacement; row ``i`` drawn ``w_i``
times enters every count with weight ``w_i``. Every metric of :mod:`placebench.metrics` that a report
summarises is a function of weighted counts, so one resample is a weight vector and ``B`` resamples are an
``n x B`` matrix ``W`` of multinomial counts (one column per resample, each summing to ``n``):

- operating-point rates: with indicator vectors ``x`` per row, ``TP = W^T [answered & correct]``,
  ``FP = W^T [answered & ~correct]``, ``FN = W^T [~answered & has_positive]``, ``Q+ = W^T [has_positive]``
  (one matrix product for all of them); then precision, both recalls and both F1s exactly as in
  :func:`placebench.metrics.localization_summary` (``0 / 0 := 0``);
- curve metrics: the curve rows (the answered ones, and abstentions that name a candidate where the report
  records one: :class:`QueryFacts`) sorted once by decreasing confidence (ties grouped, as in
  :func:`placebench.metrics.pr_curve`); cumulative sums of the rows of ``W`` in that order give ``TP`` and
  ``FP`` at every threshold of every resample, and ``max_f1``, ``auprc``, ``recall_at_100p``,
  ``precision_at_top`` and ``extended_precision`` follow from them by the formulas of
  :func:`placebench.metrics.localization_summary` (see :func:`_curve_metrics`). A threshold whose rows
  are all absent from a resample repeats the previous point, which changes none of these numbers;
- Recall@K and scene precision@K: weighted hit rates ``W^T hit_K / W^T eligible``.

With ``W`` all ones this reproduces the report's own summary (the tests check it, and that integer weights
give the summary of the rows repeated that often), and the whole computation is a few matrix products and
cumulative sums over ``n x B`` arrays, with no Python loop over resamples. Resamples are drawn by
:func:`resample_weights` from ``numpy.random.default_rng(seed)``, so a fixed seed gives the same intervals
on every machine.
"""

from __future__ import annotations

import functools
import itertools
import math
import threading
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from placebench import metrics as M
from placebench.report import Report

#: point metrics (the localizer's own decisions), weighted counts
POINT_METRICS = ("precision", "recall", "recall_paper", "f1", "f1_paper")
#: metrics of the confidence sweep
CURVE_METRICS = ("max_f1", "max_f1_paper", "auprc", "auprc_paper", "recall_at_100p", "recall_paper_at_100p",
                 "precision_at_top", "extended_precision")
#: counts (weighted sums of indicators)
COUNT_METRICS = ("tp", "fp", "fn", "tn", "n_queries", "n_with_positive", "n_answered", "n_candidates", "n_no_guess")
#: the point metrics again under the names of the operating point beside the curve
OPERATING_METRICS = {f"operating_{name}": name for name in ("precision", "recall", "recall_paper", "f1")}

#: weights held in memory at once (``n x B`` float64 entries per chunk)
CHUNK_ENTRIES = 1 << 20


@dataclass(frozen=True)
class QueryFacts:
    """The per-row indicators every bootstrappable metric of one report is a weighted function of.

    The *curve rows* are the rows the confidence sweep covers: the answered ones and, where a report
    records the best guess of an abstention (a ``candidate`` column, ``-1`` = none), the abstentions with a
    candidate; their *guess* is the answer, or else the candidate. Rows are kept in the *canonical order*
    ``perm`` of the report's rows: the ``m`` curve rows by decreasing confidence (stable), then the others;
    every array below is in that order.

    Attributes:
        n: rows (scored steps); ``m``: curve rows.
        perm: ``perm[j]`` is the report row at canonical position ``j``.
        has_pos: per row; ``answered``: the localizer answered (its operating point);
        correct: the row's guess is one of its positives (so an answered row is a TP exactly when correct).
        ends: the last canonical position (``< m``) of each distinct confidence (ties move together).
        peaks: the thresholds (indices into ``ends``) at which an F1 can peak, whatever the weights: each one
            just before a threshold that holds a wrong answer, and the last. (Adding a correct answer raises
            ``2 TP / (A + Q+)``, a wrong one lowers it or, for the paper F1, leaves it; so the maximum over
            the curve is at one of these points.)
        hits: ``K -> per-row hit at K`` for Recall@K (only the K at which the report's Recall@K is defined).
        scene_hits: ``K -> per-row hit at K`` for scene precision; ``scene_labelled``: rows with a label.
    """

    n: int
    m: int
    perm: np.ndarray
    has_pos: np.ndarray
    answered: np.ndarray
    correct: np.ndarray
    ends: np.ndarray
    peaks: np.ndarray
    hits: dict[int, np.ndarray] = field(default_factory=dict)
    scene_hits: dict[int, np.ndarray] = field(default_factory=dict)
    scene_labelled: np.ndarray | None = None

    def supports(self, name: str) -> bool:
        """Whether :func:`metric_samples` can resample the metric ``name`` for this report."""
        if name in POINT_METRICS or name in CURVE_METRICS or name in COUNT_METRICS or name in OPERATING_METRICS:
            return True
        k = _k_of(name, ("recall_at_", "_with_positive")) or _k_of(name, ("recall_at_", "_all_queries"))
        if k is not None:
            return k in self.hits
        k = _k_of(name, ("scene_precision_at_", ""))
        if k is not None:
            return k in self.scene_hits
        return name == "scene_n_labelled" and self.scene_labelled is not None


def _k_of(name: str, affixes: tuple[str, str]) -> int | None:
    prefix, suffix = affixes
    if not name.startswith(prefix) or not name.endswith(suffix):
        return None
    middle = name[len(prefix):len(name) - len(suffix)] if suffix else name[len(prefix):]
    return int(middle) if middle.isdigit() else None


def _flat(cells: Iterable[Sequence[int]]) -> Any:
    """A report column of index tuples (already validated by :class:`Report`) as the metrics' flat
    row-offset form (``placebench.metrics._Ragged``), without re-validating every cell."""
    cells = list(cells)
    lengths = np.fromiter(map(len, cells), dtype=np.int64, count=len(cells))
    offsets = np.zeros(len(cells) + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    values = np.fromiter(itertools.chain.from_iterable(cells), dtype=np.int64, count=int(offsets[-1]))
    return M._Ragged(offsets, values)


def query_facts(report: Report) -> QueryFacts:
    """The :class:`QueryFacts` of ``report`` (its stored positives; see :meth:`Report.metrics`)."""
    q = report.queries
    answers = q["answer"].to_numpy(dtype=np.int64)
    conf = q["confidence"].to_numpy(dtype=np.float64)
    pos = _flat(q["positives"])
    answered = answers >= 0
    guess = answers
    if "candidate" in q:  # an abstention's best guess joins the sweep (reports that record it)
        guess = np.where(answered, answers, q["candidate"].to_numpy(dtype=np.int64))
    swept = guess >= 0
    idx = np.flatnonzero(swept)
    order = idx[np.argsort(-conf[idx], kind="stable")]
    perm = np.concatenate([order, np.flatnonzero(~swept)])
    c_sorted = conf[order]
    ends = np.flatnonzero(np.r_[c_sorted[1:] != c_sorted[:-1], True]) if order.size else np.zeros(0, np.int64)
    correct = M._correct(guess, pos)[perm]
    group = np.searchsorted(ends, np.arange(order.size))  # the threshold of each answered row
    before_wrong = np.unique(group[~correct[:order.size]]) - 1
    peaks = np.unique(np.r_[before_wrong[before_wrong >= 0], ends.size - 1]).astype(np.int64) if order.size else \
        np.zeros(0, np.int64)
    hits: dict[int, np.ndarray] = {}
    if any(len(r) for r in q["ranking"]):
        ks = sorted(k for k in (_k_of(n, ("recall_at_", "_with_positive")) for n in report.summary) if k is not None)
        ranks = _flat(q["ranking"])
        in_pos = M._membership(pos, ranks.rows, ranks.values)
        first = np.full(answers.size, np.inf)
        np.minimum.at(first, ranks.rows[in_pos], ranks.positions[in_pos].astype(np.float64))
        for k in ks:
            if not np.isnan(report.summary[f"recall_at_{k}_with_positive"]):  # undefined stays undefined
                hits[k] = (first < k)[perm]
    scene_hits: dict[int, np.ndarray] = {}
    labelled = None
    scenes = report._scene_inputs()
    if scenes is not None:
        guesses, labels = scenes
        labelled = np.array([bool(s) for s in labels])[perm]
        first_scene = np.array([next((j for j, v in enumerate(g) if v in s), np.inf) if s else np.inf
                                for g, s in zip(guesses, labels)], dtype=np.float64)[perm]
        for name in report.summary:
            k = _k_of(name, ("scene_precision_at_", ""))
            if k is not None:
                scene_hits[k] = first_scene < k
    return QueryFacts(n=int(answers.size), m=int(order.size), perm=perm, has_pos=(pos.lengths > 0)[perm],
                      answered=answered[perm],
                      correct=correct, ends=ends, peaks=peaks, hits=hits, scene_hits=scene_hits,
                      scene_labelled=labelled)


def resample_weights(n: int, resamples: int, seed: int) -> Iterator[np.ndarray]:
    """The bootstrap weights of ``resamples`` resamples of ``n >= 1`` rows, in chunks of resamples.

    Resample ``b`` draws ``n`` row indices uniformly with replacement (``rng.integers(0, n, n)`` from
    ``numpy.random.default_rng(seed)``, resamples in order) and ``W[i, b]`` counts how often row ``i`` was
    drawn (so every column sums to ``n``). Yields float64 arrays of shape ``(n, chunk)``, one column per
    resample; the chunking depends on ``n`` only, so the same ``(n, resamples, seed)`` always gives the
    same ``W``.
    """
    if n < 1:
        raise ValueError(f"cannot resample {n} rows")
    rng = np.random.default_rng(seed)
    step = max(1, CHUNK_ENTRIES // n)
    for start in range(0, resamples, step):
        b = min(step, resamples - start)
        draws = rng.integers(0, n, size=(b, n))  # resample j draws the rows draws[j]
        keys = (draws * b + np.arange(b)[:, None]).ravel()
        yield np.bincount(keys, minlength=n * b).reshape(n, b).astype(np.float64)


@functools.lru_cache(maxsize=2)
def _cached_weights(n: int, resamples: int, seed: int) -> tuple[np.ndarray, ...]:
    chunks = tuple(resample_weights(n, resamples, seed))
    for c in chunks:
        c.flags.writeable = False
    return chunks


def weights(n: int, resamples: int, seed: int) -> Sequence[np.ndarray]:
    """:func:`resample_weights` as a sequence, computed once for the last few ``(n, resamples, seed)`` (a
    leaderboard resamples many runs of the same length with the same seed); the arrays are read-only."""
    if n * resamples <= 4 * CHUNK_ENTRIES:
        return _cached_weights(int(n), int(resamples), int(seed))
    return list(resample_weights(n, resamples, seed))


@functools.lru_cache(maxsize=2)
def _cached_cumulative(n: int, resamples: int, seed: int) -> tuple[np.ndarray, ...]:
    chunks = tuple(_cumsum_rows(np.array(w)) for w in weights(n, resamples, seed))
    for c in chunks:
        c.flags.writeable = False
    return chunks


def cumulative_weights(n: int, resamples: int, seed: int) -> Sequence[np.ndarray | None]:
    """``cumsum(W, axis=0)`` of each chunk of :func:`weights`, kept like it (read-only) for the last few
    ``(n, resamples, seed)``; ``None`` per chunk where the weights are not kept either."""
    if n * resamples <= 4 * CHUNK_ENTRIES:
        return _cached_cumulative(int(n), int(resamples), int(seed))
    return [None] * len(range(0, resamples, max(1, CHUNK_ENTRIES // n)))


def _rate(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` for weighted counts with ``0 <= num <= den`` and ``0 / 0 := 0``: counts are integers,
    so ``max(den, 1)`` equals ``den`` wherever ``den > 0`` and leaves ``0 / 1 = 0`` where it is 0."""
    return num / np.maximum(den, 1.0)


def _harmonic(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``2 p r / (p + r)``, 0 where ``p + r = 0``."""
    s = p + r
    return np.divide(2.0 * p * r, s, out=np.zeros_like(s), where=s > 0)


def _cumsum_rows(a: np.ndarray) -> np.ndarray:
    """``numpy.cumsum(a, axis=0)`` in place, for a C-contiguous 2-D ``a``: blocks of ``~sqrt(rows)`` rows
    are summed row by row (each step one contiguous add across the columns), then each block adds the total
    of the blocks before it. Exact for integer-valued floats; several times faster than numpy's own
    accumulation down a column, which strides through memory."""
    m = a.shape[0]
    s = max(1, math.isqrt(m))
    nb = m // s
    blocks = a[:nb * s].reshape(nb, s, a.shape[1])
    for j in range(1, s):
        np.add(blocks[:, j], blocks[:, j - 1], out=blocks[:, j])
    if nb > 1:
        carry = np.cumsum(blocks[:, -1], axis=0)
        blocks[1:] += carry[:-1, None, :]
    for j in range(nb * s, m):
        np.add(a[j], a[j - 1], out=a[j])
    return a


_SCRATCH = threading.local()


def _scratch(name: str, shape: tuple[int, int]) -> np.ndarray:
    """A float64 work array of ``shape``, reused from call to call in this thread (contents undefined).

    The curve arrays are ``n x B`` (8 MB for 1,000 queries x 1,000 resamples); allocating them afresh for
    every report of a leaderboard makes the kernel map and zero new pages each time, which costs about a
    third of the run. Only values derived from them leave :func:`_curve_metrics`, never the arrays."""
    buffers = _SCRATCH.__dict__.setdefault("buffers", {})
    size = shape[0] * shape[1]
    buf = buffers.get(name)
    if buf is None or buf.size < size:
        buf = buffers[name] = np.empty(size)
    return buf[:size].reshape(shape)


def _trapezoids(tp: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Per column: ``sum_k (T_k - T_k-1) (P_k + P_k-1) / 2`` over the rows (``T`` a recall's numerator, ``P =
    1 - q``), from the anchor ``(T, q) = (0, 0)``. Summation by parts turns it into products of ``T`` and
    ``q`` (no difference arrays): ``(T_last (2 - q_last) - sum_k T_k q_k-1 + sum_k T_k-1 q_k) / 2``."""
    area = tp[-1] * (2.0 - q[-1])
    if tp.shape[0] > 1:
        area -= np.einsum("ij,ij->j", tp[1:], q[:-1])
        area += np.einsum("ij,ij->j", tp[:-1], q[1:])
    return area / 2.0


def _curve_metrics(facts: QueryFacts, w: np.ndarray, n_pos: np.ndarray, names: set[str],
                   cum_w: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The curve metrics of every column of ``w`` (canonical rows). Rows of the arrays below are the
    thresholds (the anchor handled apart): ``TP_k``, ``A_k`` (answered) and ``FP_k = A_k - TP_k`` are
    weighted cumulative sums over the curve rows in decreasing confidence. A threshold absent from a
    resample repeats the previous point, and while ``A_k = 0`` the point is the anchor itself (``P = 1``),
    so every number below is that of the curve of the resampled rows:

    - ``P_k = 1 - q_k`` with ``q_k = FP_k / A_k`` (``q = 0`` while ``A_k = 0``), ``R_k = TP_k / Q+``;
    - ``F1_k = 2 TP_k / (A_k + Q+)`` (``= 2 P R / (P + R)``); paper ``2 TP_k / (A_k + Q+ - FPpos_k)``, where
      ``FPpos_k`` counts wrong answers to queries that have a positive (``Q+ - FPpos_k = TP_k + FN_k``),
      both only at the thresholds where they can peak (:attr:`QueryFacts.peaks`);
    - ``recall_at_100p = R`` at the last ``k`` with ``FP_k = 0`` (``FP`` never decreases), which is also
      the paper recall there (no query with a positive is wrongly answered, so ``TP + FN = Q+``);
    - ``precision_at_top = P`` at the first threshold with a row in the resample.

    ``cum_w``: ``cumsum(w, axis=0)`` when the caller has it (then ``A`` is read from it, not summed again).
    """
    b = w.shape[1]
    if facts.m == 0:  # only the anchor: every number is 0 (P_R0 = 0 by definition)
        return {name: np.zeros(b) for name in CURVE_METRICS}
    wrong_pos = (~facts.correct & facts.has_pos)[:facts.m]
    full_paper = "auprc_paper" in names  # FPpos at every threshold; else at the peaks only
    ws = w[:facts.m]
    blocks = ["TP", *(["FPpos"] if full_paper else []), *(["A"] if cum_w is None else [])]
    sums = _scratch("sums", (facts.m, len(blocks) * b))  # the blocks side by side, summed down the rows at once
    at = {name: slice(j * b, (j + 1) * b) for j, name in enumerate(blocks)}
    np.multiply(ws, facts.correct[:facts.m, None], out=sums[:, at["TP"]])
    if full_paper:
        np.multiply(ws, wrong_pos[:, None], out=sums[:, at["FPpos"]])
    if cum_w is None:
        sums[:, at["A"]] = ws
    _cumsum_rows(sums)
    ties = facts.ends.size != facts.m
    if ties:  # keep the last row of each threshold group
        sums = sums[facts.ends]
    tp = sums[:, at["TP"]]
    if cum_w is None:
        ans = sums[:, at["A"]]
    else:  # the resamples' own cumulative counts, shared by every report of this length
        ans = cum_w[facts.ends] if ties else cum_w[:facts.m]
    pos_den = np.maximum(n_pos, 1.0)
    q = np.subtract(ans, tp, out=_scratch("q", ans.shape))
    with np.errstate(invalid="ignore"):
        np.divide(q, ans, out=q)  # FP / A; 0 / 0 while nothing is answered yet ...
    empty = _prefix_count(ans, 0.0)  # ... which only the first thresholds can be
    if empty.any():
        lead = int(empty.max())
        q[:lead] = np.where(ans[:lead] > 0, q[:lead], 0.0)
    out: dict[str, np.ndarray] = {}
    peak_ans, peak_tp = ans[facts.peaks], tp[facts.peaks]  # F1 only at the thresholds where it can peak
    if "max_f1" in names:
        out["max_f1"] = 2.0 * (peak_tp / np.maximum(peak_ans + n_pos, 1.0)).max(axis=0)
    if "max_f1_paper" in names or full_paper:
        if full_paper:
            peak_fpp = sums[facts.peaks][:, at["FPpos"]]
        else:  # cumulative FPpos at the peaks, from the rows of wrong answers to queries with a positive alone
            rows = np.flatnonzero(wrong_pos)
            cum = np.zeros((rows.size + 1, b))
            cum[1:] = ws[rows]
            _cumsum_rows(cum)
            last_row = facts.ends[facts.peaks]
            peak_fpp = cum[np.searchsorted(rows, last_row, side="right")]
        out["max_f1_paper"] = 2.0 * (peak_tp / np.maximum(peak_ans + n_pos - peak_fpp, 1.0)).max(axis=0)
    if full_paper:
        paper_den = n_pos - sums[:, at["FPpos"]]  # TP + FN at each threshold
        np.maximum(paper_den, 1.0, out=paper_den)
        out["auprc_paper"] = _trapezoids(np.divide(tp, paper_den, out=paper_den), q)
    if "auprc" in names:
        out["auprc"] = _trapezoids(tp, q) / pos_den
    cols = np.arange(b)
    # perfect points (FP = 0) and empty ones (A = 0) are prefixes of the rows: counted in a short prefix
    last_perfect = _prefix_count(q, 0.0) - 1
    r100 = np.where(last_perfect >= 0, tp[np.maximum(last_perfect, 0), cols], 0.0) / pos_den
    out["recall_at_100p"] = out["recall_paper_at_100p"] = r100
    top = np.where(empty < ans.shape[0], 1.0 - q[np.minimum(empty, ans.shape[0] - 1), cols], 0.0)
    out["precision_at_top"] = top
    out["extended_precision"] = (top + np.where(top >= 1.0, r100, 0.0)) / 2.0
    return out


def _prefix_count(a: np.ndarray, value: float) -> np.ndarray:
    """Per column, how many leading rows of ``a`` equal ``value``, given that those rows form a prefix
    (once a row differs, all later ones do): only the first ``L`` rows are compared, ``L`` doubled until
    row ``L - 1`` differs in every column (perfect and empty points end within a few rows)."""
    rows = a.shape[0]
    length = 8
    while length < rows and (a[length - 1] == value).any():
        length *= 2
    return np.count_nonzero(a[:min(length, rows)] == value, axis=0)


def _weighted(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x^T w`` for an indicator vector ``x`` (the sum of the rows of ``w`` where ``x`` holds)."""
    return np.einsum("i,ij->j", x.astype(np.float64), w)


def _chunk_samples(facts: QueryFacts, w: np.ndarray, names: Sequence[str],
                   cum_w: np.ndarray | None = None) -> dict[str, np.ndarray]:
    wanted = set(names)
    total = w.sum(axis=0)
    n_pos = _weighted(w, facts.has_pos)
    tp = _weighted(w, facts.answered & facts.correct)
    fp = _weighted(w, facts.answered) - tp
    fn = _weighted(w, ~facts.answered & facts.has_pos)
    out: dict[str, np.ndarray] = {}
    if wanted & {*POINT_METRICS, *OPERATING_METRICS}:
        p, r, rp = _rate(tp, tp + fp), _rate(tp, n_pos), _rate(tp, tp + fn)
        out.update({"precision": p, "recall": r, "recall_paper": rp, "f1": _harmonic(p, r),
                    "f1_paper": _harmonic(p, rp)})
        out.update({name: out[point] for name, point in OPERATING_METRICS.items()})
    if wanted & set(COUNT_METRICS):
        no_guess = w[facts.m:].sum(axis=0)  # the rows after the curve rows: abstentions without a guess
        out.update({"tp": tp, "fp": fp, "fn": fn, "tn": total - tp - fp - fn, "n_queries": total,
                    "n_with_positive": n_pos, "n_answered": tp + fp,
                    "n_candidates": total - (tp + fp) - no_guess, "n_no_guess": no_guess})
    if wanted & set(CURVE_METRICS):
        out.update(_curve_metrics(facts, w, n_pos, wanted, cum_w))
    for k, hit in facts.hits.items():
        if wanted & {f"recall_at_{k}_with_positive", f"recall_at_{k}_all_queries"}:
            hits = _weighted(w, hit)
            out[f"recall_at_{k}_with_positive"] = _rate(hits, n_pos)
            out[f"recall_at_{k}_all_queries"] = _rate(hits, total)
    if facts.scene_labelled is not None:
        labelled = _weighted(w, facts.scene_labelled)
        out["scene_n_labelled"] = labelled
        for k, hit in facts.scene_hits.items():
            if f"scene_precision_at_{k}" in wanted:
                out[f"scene_precision_at_{k}"] = _rate(_weighted(w, hit & facts.scene_labelled), labelled)
    return {name: out[name] for name in names}


def metric_samples(facts: QueryFacts, weights: np.ndarray, names: Sequence[str], *,
                   canonical: bool = False) -> dict[str, np.ndarray]:
    """Each metric in ``names`` for each column of ``weights`` (``n x B`` non-negative integer counts, one
    column per resample; row ``i`` weighs the report's row ``i``, or with ``canonical`` the row at
    canonical position ``i``, :attr:`QueryFacts.perm`): ``name -> (B,)``.

    Every name must be supported (:meth:`QueryFacts.supports`); ``KeyError`` otherwise.
    """
    names = list(names)
    unsupported = [n for n in names if not facts.supports(n)]
    if unsupported:
        raise KeyError(f"metric(s) {unsupported} cannot be resampled for this report")
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[0] != facts.n:
        raise ValueError(f"weights must have shape ({facts.n}, B), got {w.shape}")
    return _chunk_samples(facts, w if canonical else w[facts.perm], names)


def bootstrap_samples(facts: QueryFacts, names: Sequence[str], *, resamples: int, seed: int,
                      others: Sequence[QueryFacts] = ()) -> list[dict[str, np.ndarray]]:
    """The metrics ``names`` over ``resamples`` bootstrap resamples of the rows (:func:`weights`), for
    ``facts`` and, on the very same resamples (paired: row ``i`` of each is the same query), for each of
    ``others``. Returns one ``name -> (resamples,)`` dict per report, ``facts`` first.

    Alone, a report's resample weights its canonical rows directly (no reordering): the rows of ``W``
    are exchangeable (multinomial counts with equal probabilities), so that is the same bootstrap.
    """
    every = [facts, *others]
    for other in others:
        if other.n != facts.n:
            raise ValueError(f"paired resampling needs the same rows: {facts.n} vs {other.n}")
    parts: list[list[dict[str, np.ndarray]]] = [[] for _ in every]
    if not others:  # canonical rows: the cumulative counts of W serve every report of this length
        unsupported = [n for n in names if not facts.supports(n)]
        if unsupported:
            raise KeyError(f"metric(s) {unsupported} cannot be resampled for this report")
        cums = cumulative_weights(facts.n, resamples, seed)
        for w, cum in zip(weights(facts.n, resamples, seed), cums):
            parts[0].append(_chunk_samples(facts, w, list(names), cum))
    else:
        for w in weights(facts.n, resamples, seed):
            for j, f in enumerate(every):
                parts[j].append(metric_samples(f, w, names))
    return [{n: np.concatenate([p[n] for p in chunks]) for n in names} for chunks in parts]


def percentile_interval(samples: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The percentile interval ``(q_{(1-level)/2}, q_{(1+level)/2})`` of ``samples`` (numpy's default
    linear interpolation between order statistics); NaN when there is no sample or one is NaN."""
    s = np.asarray(samples, dtype=np.float64)
    if s.size == 0 or np.isnan(s).any():
        return (float("nan"), float("nan"))
    tail = (100.0 - 100.0 * level) / 2.0
    lo, hi = np.percentile(s, [tail, 100.0 - tail])
    return (float(lo), float(hi))


__all__ = ["COUNT_METRICS", "CURVE_METRICS", "OPERATING_METRICS", "POINT_METRICS", "QueryFacts",
           "bootstrap_samples", "cumulative_weights", "metric_samples", "percentile_interval", "query_facts",
           "resample_weights", "weights"]
