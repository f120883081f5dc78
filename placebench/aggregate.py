"""Runs as samples: what makes two runs the same experiment, byte-identical twins, and the statistics of a
leaderboard row (mean, spread and a 95% bootstrap interval).

- :func:`environment_definition`: what was measured, without the sample. For a generated route (the
  synthetic environment) that is the generator and its inputs (preset, parameters, sealing) but not the
  route seed: routes drawn with different seeds are samples of one definition. For a dataset of files it is
  the dataset fingerprint (another version of the data is another definition).
- :func:`localizer_configuration`: the localizer's name, constructor config and version.
- :func:`answers_digest`: SHA-256 of what a run answered for which query (episode, step, query, answer,
  confidence, ranking, scene guesses, positives; not timings) and of its dataset fingerprint; two runs with
  the same digest are the same evidence twice.
- :func:`row_statistics`: per metric, over the row's distinct runs: the mean, the sample standard deviation,
  and a 95% percentile bootstrap interval: over the queries of the run when the row has one run
  (:mod:`placebench.bootstrap`), over the runs (routes) when it has several.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from placebench import bootstrap as BS
from placebench.report import Report

#: the inputs of a route generator that define the environment (everything it takes but the seed)
GENERATOR_INPUTS = ("generator", "preset", "params", "sealed")


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def is_generated(report: Report) -> bool:
    """Whether the run's dataset is a generated route (``metadata.dataset.info`` names a generator and seed)."""
    info = (report.metadata.get("dataset") or {}).get("info")
    return isinstance(info, dict) and "generator" in info and "seed" in info


def route_seed(report: Report) -> Any:
    """The route seed of a generated dataset (``metadata.dataset.info.seed``), else ``None``."""
    return ((report.metadata.get("dataset") or {}).get("info") or {}).get("seed") if is_generated(report) else None


def environment_definition(report: Report) -> str:
    """A short id of what the run measured, the route seed left out (module docstring): ``gen:<sha>`` for
    a generated route, else the dataset fingerprint's first 12 characters (``-`` when it has none)."""
    dataset = report.metadata.get("dataset") or {}
    if is_generated(report):
        info = dataset["info"]
        return "gen:" + _digest(_canonical({k: info.get(k) for k in GENERATOR_INPUTS}))[:12]
    return str(dataset.get("fingerprint") or "-")[:12]


def localizer_configuration(report: Report) -> str:
    """The localizer's name, config and version as one canonical JSON string."""
    loc = report.metadata.get("localizer") or {}
    return _canonical({"name": loc.get("name"), "config": loc.get("config"), "version": loc.get("version")})


_DIGEST_COLUMNS = ("episode", "step", "query", "answer", "ranking", "scenes", "positives")


def answers_digest(report: Report) -> str:
    """SHA-256 of the run's answers to its queries and of its dataset fingerprint (module docstring)."""
    h = hashlib.sha256()
    h.update(_canonical([(report.metadata.get("dataset") or {}).get("fingerprint"), report.n_db]).encode())
    q = report.queries
    for col in _DIGEST_COLUMNS:
        h.update(col.encode())
        h.update(_canonical([list(v) for v in q[col]] if q[col].dtype == object else q[col].tolist()).encode())
    h.update(q["confidence"].to_numpy(dtype=np.float64).tobytes())
    if "candidate" in q:  # the best guess of an abstention, where reports record it
        h.update(q["candidate"].to_numpy(dtype=np.int64).tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Statistics:
    """One metric over a leaderboard row's distinct runs (NaN where undefined, see :func:`row_statistics`)."""

    mean: float
    std: float
    ci95: tuple[float, float]


def route_intervals(values: np.ndarray, *, resamples: int, seed: int) -> np.ndarray:
    """The 95% percentile bootstrap interval of the mean over runs, per column of ``values`` (runs x metrics).

    Resample ``b`` draws ``n`` of the ``n`` runs with replacement (``default_rng(seed).integers``) and takes
    the mean of each column; the interval is the 2.5th and 97.5th percentiles of those ``resamples`` means.
    Returns ``(2, metrics)``; a column holding a NaN gets NaN.
    """
    n, k = values.shape
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    means = values[idx].mean(axis=1)  # (resamples, metrics)
    out = np.full((2, k), math.nan)
    for j in range(k):
        out[:, j] = BS.percentile_interval(means[:, j])
    return out


def row_statistics(values: np.ndarray, names: Sequence[str], *, report: Report | None, resamples: int,
                   seed: int) -> dict[str, Statistics]:
    """Per metric (column of ``values``, one row per distinct run): the mean, the standard deviation across
    runs (``ddof = 1``; NaN for one run) and the 95% interval:

    - several runs: :func:`route_intervals` (bootstrap over the runs);
    - one run (``report`` given): the percentile interval of the metric over ``resamples`` bootstrap
      resamples of the run's queries (:func:`placebench.bootstrap.bootstrap_samples`), for the metrics
      that can be resampled (:meth:`placebench.bootstrap.QueryFacts.supports`; not latencies);
    - ``resamples == 0``, or a metric undefined (NaN) for any of the runs: no interval (NaN); an undefined
      metric has no mean or spread either.
    """
    n = values.shape[0]
    defined = ~np.isnan(values).any(axis=0)
    means = np.where(defined, values.mean(axis=0), math.nan)
    stds = np.where(defined, values.std(axis=0, ddof=1), math.nan) if n > 1 else np.full(len(names), math.nan)
    lows = np.full(len(names), math.nan)
    highs = np.full(len(names), math.nan)
    if resamples > 0 and n > 1:
        lows, highs = route_intervals(values, resamples=resamples, seed=seed)
    elif resamples > 0 and report is not None and len(report) > 0:
        facts = BS.query_facts(report)
        wanted = [name for j, name in enumerate(names) if defined[j] and facts.supports(name)]
        if wanted:
            samples = BS.bootstrap_samples(facts, wanted, resamples=resamples, seed=seed)[0]
            for j, name in enumerate(names):
                if name in samples:
                    lows[j], highs[j] = BS.percentile_interval(samples[name])
    return {name: Statistics(float(means[j]), float(stds[j]), (float(lows[j]), float(highs[j])))
            for j, name in enumerate(names)}


__all__ = ["GENERATOR_INPUTS", "Statistics", "answers_digest", "environment_definition", "is_generated",
           "localizer_configuration", "route_intervals", "route_seed", "row_statistics"]
