"""`score_predictions`: a :class:`~placebench.report.Report` from predictions made elsewhere.

A method that ran outside placebench (VPR-Bench's techniques, a paper's released matches) is scored
against the environment's own ground truth with the same metrics as a live run, so one leaderboard holds
both. The environment is made with the ``full`` protocol (one episode over the whole query traverse, in
order); each query's record is what :func:`placebench.evaluate` would record for that answer: the
environment's positives and ground-truth centre, its scene labels, the ranking cut to its ``ranking_k``, an
abstention's candidate (its best guess, which the PR curve thresholds like an answer: docs/answers.md).

What is *not* measured, and the report says so (``metadata["scored_from_predictions"]``, shown in the
leaderboard's note): **causality** (nothing proves an answer used only past frames: the method may have
seen the whole query traverse) and **latency** (no step was timed; a VPR-Bench file's own mean encoding
and matching seconds are kept as ``reported_timings_s``, never as measured timings).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from placebench.env.core import PlaceRecognitionEnv
from placebench.errors import EnvConfigError
from placebench.predictions import Predictions, read_predictions
from placebench.report import Report

__all__ = ["NOT_MEASURED", "score_predictions", "scored_from_predictions"]

#: what a report scored from predictions cannot know (the leaderboard's note names it)
NOT_MEASURED: tuple[str, ...] = ("causality", "latency")


def scored_from_predictions(report: Report) -> bool:
    """Whether ``report`` was scored from predictions made elsewhere (not a live, timed, causal run)."""
    return bool(report.metadata.get("scored_from_predictions"))


def _json(value: Any) -> Any:
    return json.loads(json.dumps(value, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o)))


def _records(core: PlaceRecognitionEnv, preds: Predictions) -> list[dict[str, Any]]:
    gt = core.episode_data.ground_truth
    centres = getattr(gt, "centres", None)
    classes = core.scene_classes
    labels = None
    if classes:
        index = {name: k for k, name in enumerate(classes)}
        scene_labels = core.query.scene_labels
        labels = ([tuple(sorted(index[s] for s in labs)) for labs in scene_labels] if scene_labels is not None
                  else [()] * core.n_queries)
    out = []
    for i in range(core.n_queries):
        rec: dict[str, Any] = {"episode": 0, "step": i, "query": i, "answer": int(preds.match[i]),
                               "confidence": float(preds.confidence[i]),
                               "positives": [int(p) for p in gt.positives(i)],
                               "centre": int(centres[i]) if centres is not None else -1}
        if preds.ranking is not None:
            rec["ranking"] = [int(r) for r in preds.ranking[i]]
        if preds.candidate is not None:  # an abstention's best guess, -1 = none (queries.csv's column)
            rec["candidate"] = int(preds.candidate[i])
        if labels is not None:
            rec["scenes"] = []
            rec["scene_labels"] = list(labels[i])
        out.append(rec)
    return out


def score_predictions(path: str | Path, env_id: str, *, name: str, format: str = "placebench",
                      env_kwargs: Mapping[str, Any] | None = None) -> Report:
    """Score the predictions in ``path`` (:mod:`placebench.predictions`: ``format`` ``"placebench"`` or
    ``"vprbench"``) against environment ``env_id`` made with ``env_kwargs`` and the ``full`` protocol;
    ``name`` is the localizer name the report and the leaderboard show.

    Raises :class:`~placebench.errors.PredictionsError` for a bad file (naming the row and field),
    :class:`~placebench.errors.EnvConfigError` for a bad environment or a ``protocol`` among the kwargs.
    """
    from placebench.evaluation import _make, resolve_env_id

    kwargs = dict(env_kwargs or {})
    if "protocol" in kwargs:
        raise EnvConfigError("predictions are scored under the full protocol (one episode over the whole query "
                             "traverse); do not pass protocol among the env kwargs")
    if not isinstance(name, str) or not name.strip():
        raise EnvConfigError(f"the name of scored predictions must be a non-empty string, got {name!r}")
    env_id = resolve_env_id(env_id)
    env = _make(env_id, 1, "sync", {**kwargs, "protocol": "full"})
    try:
        core = env.unwrapped
        if not isinstance(core, PlaceRecognitionEnv):
            raise EnvConfigError(f"{env_id!r} is not a placebench environment (got {type(core).__name__})")
        preds = read_predictions(path, format=format, n_queries=core.n_queries, n_db=core.n_db,
                                 ranking_k=core.ranking_k)
        dataset = core.dataset_info
        source = _json(preds.source)
        metadata = {
            "complete": True,
            "scored_from_predictions": {**source, "not_measured": list(NOT_MEASURED),
                                        "ranking_k": core.ranking_k},
            "env": {"id": env_id, "kwargs": _json({**kwargs, "protocol": "full"})},
            "dataset": _json(dataset),
            "localizer": {"name": name, "class": None, "version": "", "config": {}},
            "protocol": {"name": "full", "episodes": 1, "episode_length": core.n_queries, "seed": None,
                         "num_envs": 1, "frame_aligned": bool(dataset.get("frame_aligned"))},
            "scene_classes": list(dataset.get("scene_classes") or []),
            "ground_truth": {"rule": dataset.get("ground_truth_rule"), "tolerance": dataset.get("tolerance")},
        }
        return Report.from_records(_records(core, preds), n_db=core.n_db, metadata=metadata,
                                   tolerance=dataset["tolerance"])
    finally:
        env.close()
