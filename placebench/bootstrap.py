"""Bootstrap resampling of a run's queries: every summary metric of a report, for many resamples at once.

A resample draws ``n`` of a report's ``n`` scored rows (steps) with replacement; row ``i`` drawn ``w_i``
times enters every count with weight ``w_i``. Every metric of :mod:`placebench.metrics` that a report
summarises is a function of weighted counts, so one resample is a weight vector and ``B`` resamples are a
``B x n`` matrix ``W`` of multinomial counts (row sums ``n``):

- operating-point rates: ``TP = W @ [answered & correct]``, ``FP = W @ [answered & ~correct]``,
  ``FN = W @ [~answered & has_positive]``, ``Q+ = W @ [has_positive]``; then precision, both recalls and both
  F1s exactly as in :func:`placebench.metrics.localization_summary` (``0 / 0 := 0``);
- curve metrics: the answered rows sorted once by decreasing confidence (ties grouped, as in
  :func:`placebench.metrics.pr_curve`), the weighted cumulative sums of ``W`` over that order give ``TP``
  and ``FP`` at every threshold of every resample; ``max_f1``, ``auprc``, ``recall_at_100p``,
  ``precision_at_top`` and ``extended_precision`` follow from them by the same formulas. A threshold whose
  rows are all absent from a resample repeats the previous point, which changes none of these numbers;
  ``precision_at_top`` is the precision of the first threshold present;
- Recall@K and scene precision@K: weighted hit rates ``W @ hit_K / W @ eligible``.

With ``W`` all ones this reproduces the report's own summary (the tests check it), and the whole
computation is a few matrix products and cumulative sums, with no Python loop over resamples.
Resamples are drawn by :func:`resample_weights` from ``numpy.random.default_rng(seed)``, so a fixed seed
gives the same intervals on every machine.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from placebench import metrics as M
from placebench.report import Report

#: point metrics (the localizer's own decisions), weighted counts
POINT_METRICS = ("precision", "recall", "recall_paper", "f1", "f1_paper")
#: metrics of the confidence sweep
CURVE_METRICS = ("max_f1", "max_f1_paper", "auprc", "auprc_paper", "recall_at_100p", "recall_paper_at_100p",
                 "precision_at_top", "extended_precision")
#: counts (weighted sums of indicators)
COUNT_METRICS = ("tp", "fp", "fn", "tn", "n_queries", "n_with_positive", "n_answered")

#: resampled rows held in memory at once (``B x n`` float64 entries per chunk)
CHUNK_ENTRIES = 1 << 20


@dataclass(frozen=True)
class QueryFacts:
    """The per-row indicators every bootstrappable metric of one report is a weighted function of.

    Attributes:
        n: rows (scored steps).
        has_pos, answered, correct: per row (``correct``: answered and the answer is a positive).
        order: the answered rows by decreasing confidence (stable); ``ends``: the last position in
            ``order`` of each distinct confidence (ties move together).
        hits: ``K -> per-row hit at K`` for Recall@K (only the K at which the report's Recall@K is defined).
        scene_hits: ``K -> per-row hit at K`` for scene precision; ``scene_labelled``: rows with a label.
    """

    n: int
    has_pos: np.ndarray
    answered: np.ndarray
    correct: np.ndarray
    order: np.ndarray
    ends: np.ndarray
    hits: dict[int, np.ndarray] = field(default_factory=dict)
    scene_hits: dict[int, np.ndarray] = field(default_factory=dict)
    scene_labelled: np.ndarray | None = None

    def supports(self, name: str) -> bool:
        """Whether :func:`metric_samples` can resample the metric ``name`` for this report."""
        if name in POINT_METRICS or name in CURVE_METRICS or name in COUNT_METRICS:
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


def query_facts(report: Report) -> QueryFacts:
    """The :class:`QueryFacts` of ``report`` (its stored positives; see :meth:`Report.metrics`)."""
    q = report.queries
    answers = q["answer"].to_numpy(dtype=np.int64)
    conf = q["confidence"].to_numpy(dtype=np.float64)
    positives = [np.asarray(p, dtype=np.int64) for p in q["positives"]]
    pos = M._positives(positives, answers.size, report.n_db)
    has_pos = pos.lengths > 0
    correct = M._correct(answers, pos)
    answered = answers >= 0
    idx = np.flatnonzero(answered)
    order = idx[np.argsort(-conf[idx], kind="stable")]
    c_sorted = conf[order]
    ends = np.flatnonzero(np.r_[c_sorted[1:] != c_sorted[:-1], True]) if order.size else np.zeros(0, np.int64)
    hits: dict[int, np.ndarray] = {}
    if any(len(r) for r in q["ranking"]):
        ks = sorted(_k_of(n, ("recall_at_", "_with_positive")) for n in report.summary
                    if _k_of(n, ("recall_at_", "_with_positive")) is not None)
        ranks = M._rankings(list(q["ranking"]), answers.size, report.n_db)
        in_pos = M._membership(pos, ranks.rows, ranks.values)
        first = np.full(answers.size, np.inf)
        np.minimum.at(first, ranks.rows[in_pos], ranks.positions[in_pos].astype(np.float64))
        for k in ks:
            if not np.isnan(report.summary[f"recall_at_{k}_with_positive"]):  # undefined stays undefined
                hits[k] = first < k
    scene_hits: dict[int, np.ndarray] = {}
    labelled = None
    scenes = report._scene_inputs()
    if scenes is not None:
        guesses, labels = scenes
        labelled = np.array([bool(s) for s in labels])
        first_scene = np.array([next((j for j, v in enumerate(g) if v in s), np.inf) if s else np.inf
                                for g, s in zip(guesses, labels)], dtype=np.float64)
        for name in report.summary:
            k = _k_of(name, ("scene_precision_at_", ""))
            if k is not None:
                scene_hits[k] = first_scene < k
    return QueryFacts(n=int(answers.size), has_pos=has_pos, answered=answered, correct=correct, order=order,
                      ends=ends, hits=hits, scene_hits=scene_hits, scene_labelled=labelled)


def resample_weights(n: int, resamples: int, seed: int) -> Iterator[np.ndarray]:
    """The bootstrap weights of ``resamples`` resamples of ``n`` rows, in chunks of rows of ``W``.

    Resample ``b`` draws ``n`` row indices uniformly with replacement (``rng.integers(0, n, n)`` from
    ``numpy.random.default_rng(seed)``, resamples in order) and ``W[b, i]`` counts how often row ``i`` was
    drawn. Yields float64 arrays of shape ``(chunk, n)``; the chunking depends on ``n`` only, so the same
    ``(n, resamples, seed)`` always gives the same ``W``.
    """
    rng = np.random.default_rng(seed)
    step = max(1, CHUNK_ENTRIES // max(n, 1))
    for start in range(0, resamples, step):
        b = min(step, resamples - start)
        draws = rng.integers(0, n, size=(b, n)) + (np.arange(b) * n)[:, None]
        yield np.bincount(draws.ravel(), minlength=b * n).reshape(b, n).astype(np.float64)


def _div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` elementwise, ``0 / 0 := 0`` (as in :mod:`placebench.metrics`)."""
    return np.divide(num, den, out=np.zeros(np.broadcast(num, den).shape), where=den > 0)


def _f1(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    return _div(2.0 * p * r, p + r)


def _curve_metrics(facts: QueryFacts, w: np.ndarray, n_pos: np.ndarray, names: set[str]) -> dict[str, np.ndarray]:
    b = w.shape[0]
    ws = w[:, facts.order]
    correct = facts.correct[facts.order]
    wrong_pos = (~facts.correct & facts.has_pos)[facts.order]
    tp = np.zeros((b, facts.ends.size + 1))
    ans = np.zeros_like(tp)
    fp_pos = np.zeros_like(tp)
    if facts.ends.size:
        tp[:, 1:] = np.cumsum(ws * correct, axis=1)[:, facts.ends]
        ans[:, 1:] = np.cumsum(ws, axis=1)[:, facts.ends]
        fp_pos[:, 1:] = np.cumsum(ws * wrong_pos, axis=1)[:, facts.ends]
    fp = ans - tp
    precision = _div(tp, ans)
    precision[:, 0] = 1.0  # the anchor
    n_pos_col = n_pos[:, None]
    recall = _div(tp, np.broadcast_to(n_pos_col, tp.shape))
    recall_paper = _div(tp, n_pos_col - fp_pos)  # TP + FN = Q+ - FP among queries with a positive
    out: dict[str, np.ndarray] = {}
    if "max_f1" in names:
        out["max_f1"] = _f1(precision, recall).max(axis=1)
    if "max_f1_paper" in names:
        out["max_f1_paper"] = _f1(precision, recall_paper).max(axis=1)
    mid = (precision[:, 1:] + precision[:, :-1]) / 2.0
    if "auprc" in names:
        out["auprc"] = np.sum(np.diff(recall, axis=1) * mid, axis=1)
    if "auprc_paper" in names:
        out["auprc_paper"] = np.sum(np.diff(recall_paper, axis=1) * mid, axis=1)
    perfect = fp == 0  # weights are integers: exact in float64
    r100 = np.where(perfect, recall, 0.0).max(axis=1)
    if "recall_at_100p" in names:
        out["recall_at_100p"] = r100
    if "recall_paper_at_100p" in names:
        out["recall_paper_at_100p"] = np.where(perfect, recall_paper, 0.0).max(axis=1)
    if names & {"precision_at_top", "extended_precision"}:
        top = np.zeros(b)
        if facts.ends.size:
            present = ans[:, 1:] > 0  # thresholds with at least one row in the resample
            first = np.argmax(present, axis=1)
            top = np.where(present.any(axis=1), precision[np.arange(b), first + 1], 0.0)
        out["precision_at_top"] = top
        out["extended_precision"] = (top + np.where(top >= 1.0, r100, 0.0)) / 2.0
    return out


def _chunk_samples(facts: QueryFacts, w: np.ndarray, names: Sequence[str]) -> dict[str, np.ndarray]:
    wanted = set(names)
    n_pos = w @ facts.has_pos
    tp = w @ (facts.answered & facts.correct)
    fp = w @ (facts.answered & ~facts.correct)
    fn = w @ (~facts.answered & facts.has_pos)
    out: dict[str, np.ndarray] = {}
    if wanted & set(POINT_METRICS):
        p, r, rp = _div(tp, tp + fp), _div(tp, n_pos), _div(tp, tp + fn)
        out.update({"precision": p, "recall": r, "recall_paper": rp, "f1": _f1(p, r), "f1_paper": _f1(p, rp)})
    if wanted & set(COUNT_METRICS):
        total = w.sum(axis=1)
        out.update({"tp": tp, "fp": fp, "fn": fn, "tn": w @ (~facts.answered & ~facts.has_pos),
                    "n_queries": total, "n_with_positive": n_pos, "n_answered": tp + fp})
    if wanted & set(CURVE_METRICS):
        out.update(_curve_metrics(facts, w, n_pos, wanted))
    for k, hit in facts.hits.items():
        h = w @ hit
        out[f"recall_at_{k}_with_positive"] = _div(h, n_pos)
        out[f"recall_at_{k}_all_queries"] = _div(h, w.sum(axis=1))
    if facts.scene_labelled is not None:
        labelled = w @ facts.scene_labelled
        out["scene_n_labelled"] = labelled
        for k, hit in facts.scene_hits.items():
            out[f"scene_precision_at_{k}"] = _div(w @ (hit & facts.scene_labelled), labelled)
    return {name: out[name] for name in names}


def metric_samples(facts: QueryFacts, weights: np.ndarray, names: Sequence[str]) -> dict[str, np.ndarray]:
    """Each metric in ``names`` for each row of ``weights`` (``B x n`` bootstrap counts): ``name -> (B,)``.

    Every name must be supported (:meth:`QueryFacts.supports`); ``KeyError`` otherwise.
    """
    names = list(names)
    unsupported = [n for n in names if not facts.supports(n)]
    if unsupported:
        raise KeyError(f"metric(s) {unsupported} cannot be resampled for this report")
    return _chunk_samples(facts, np.asarray(weights, dtype=np.float64), names)


def bootstrap_samples(facts: QueryFacts, names: Sequence[str], *, resamples: int, seed: int,
                      others: Sequence[QueryFacts] = ()) -> list[dict[str, np.ndarray]]:
    """The metrics ``names`` over ``resamples`` bootstrap resamples of the rows, for ``facts`` and, on the
    very same resamples (paired: row ``i`` of each is the same query), for each of ``others``.

    Returns one ``name -> (resamples,)`` dict per report, ``facts`` first.
    """
    every = [facts, *others]
    for other in others:
        if other.n != facts.n:
            raise ValueError(f"paired resampling needs the same rows: {facts.n} vs {other.n}")
    parts: list[list[dict[str, np.ndarray]]] = [[] for _ in every]
    for w in resample_weights(facts.n, resamples, seed):
        for j, f in enumerate(every):
            parts[j].append(metric_samples(f, w, names))
    return [{n: np.concatenate([p[n] for p in chunks]) if chunks else np.zeros(0) for n in names}
            for chunks in parts]


def percentile_interval(samples: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """The percentile interval ``(q_{(1-level)/2}, q_{(1+level)/2})`` of ``samples`` (numpy's default
    linear interpolation between order statistics); NaN when there is no sample or one is NaN."""
    s = np.asarray(samples, dtype=np.float64)
    if s.size == 0 or np.isnan(s).any():
        return (float("nan"), float("nan"))
    tail = (100.0 - 100.0 * level) / 2.0
    lo, hi = np.percentile(s, [tail, 100.0 - tail])
    return (float(lo), float(hi))


__all__ = ["COUNT_METRICS", "CURVE_METRICS", "POINT_METRICS", "QueryFacts", "bootstrap_samples",
           "metric_samples", "percentile_interval", "query_facts", "resample_weights"]
