"""`Report`: a run's per-query results, summary metrics and metadata, saved so they outlive the run.

A report holds everything needed to recompute any metric later without rerunning the localizer: one row
per scored step (answer, confidence, ranked candidates, scene guesses, positives, and, for tolerance-based
ground truth, the centre index from which the positives can be rebuilt at another tolerance).

On disk (``Report.save(dir)`` / ``Report.load(dir)``)::

    dir/queries.csv     one row per step; list cells are JSON arrays ("[3, 4, 5]", '["road", "tree"]')
    dir/metadata.json   placebench version, env, dataset, localizer, timings, machine, protocol, ground truth
    dir/summary.json    format version, n_db, tolerance, the metrics, and the SHA-256 of the two files above;
                        an undefined metric is null under "metrics" and its reason under "undefined"
                        ({"recall_at_10_with_positive": "37 of 40 queries rank fewer than ..."});
                        "curve_complete" (true: every abstention names a candidate, so the PR curve is
                        whole; false: some abstention names none; null: unknown) and "lacks" (what a
                        report first written in an older format cannot say, and why)

Format versions: 2 (this one) adds the ``candidate`` column (an abstention's best guess, ``-1`` = none;
see docs/answers.md), the metrics ``operating_*``, ``n_candidates`` and ``n_no_guess``, and the fields
``curve_complete`` and ``lacks``. Reports of format 1 still load: their abstentions name no candidate (the
format had no column for one), their metrics are checked as format 1 stored them, and :attr:`Report.lacks`
says so (``curve_complete`` is ``None``, unknown, when such a report abstains anywhere). Saved again, they
are written as format 2 and keep saying what they lack.

``summary.json`` is written last and names the exact bytes of the other two, so a load never silently mixes
two runs: a truncated, hand-edited or inconsistent file raises :class:`ReportError` naming the file and field.

Saving and loading (:func:`placebench.atomic.replace_files` / :func:`placebench.atomic.read_files`) keep
this layout and are all-or-nothing at every instant: while a save runs, the previous three files stay
complete in ``dir/.placebench-previous/`` (a rollback journal, hard links), and a load that finds the
three public files inconsistent (a save half-way, or killed: SIGKILL, power loss) reads the journal, i.e.
the previous report; the next save into ``dir`` rolls such a killed save back and removes its leftovers.
Only the journal made for this very folder is read (it records the folder's device and inode): a report
folder someone sent or copied is exactly its visible files. Only regular files are read, each at most the
size ``summary.json`` records for it (a FIFO or a link to ``/dev/zero`` is refused, never read).
So a reader sees the previous report or the new one, never a mix, and code that reads ``dir/*.json``
directly sees plain files. One writer per folder: a second concurrent save raises
:class:`placebench.errors.FolderLockedError` naming the folder (``fcntl.flock`` on
``dir/.placebench.lock``, which exists only during a save). A load reads each file once into memory and
parses the bytes it hashed.

Metadata keys the leaderboard reads (the runner fills them; all optional, all JSON)::

    {"placebench_version": "0.1.0",
     "env": {"id": "placebench/Synthetic-v0", "kwargs": {...}},
     "dataset": {"name": "synthetic", "fingerprint": "sha256..."},
     "localizer": {"name": "pixel-nn", "config": {...}, "version": "1"},
     "ground_truth": {"rule": "tolerance=3", "tolerance": 3},      # filled from ``tolerance`` if missing
     "protocol": {"name": "full", ...},                             # how episodes were cut and scored
     "timings": {"build_s": 1.2, "step_latency_ms": {"p50": ..., "p90": ..., "p99": ..., "mean": ...},
                 "images_per_s": 830.0},
     "machine": {...},                                              # filled by :func:`machine_info` if missing
     "scene_classes": ["road", ...],                                # maps scene names <-> indices
     "complete": true}                  # false: a partial report of a run that stopped early, and then
                                        # "incomplete": {"reason": "error"|"interrupted", "phase", "error",
                                        #                "episode", "frame", "frames_scored"}; absent: true

This module is the data model and its metric views (:class:`Report`); beside it are the per-query record
schema and its coercion (:mod:`placebench.report_records`), the files' names, encoding and every check a load
makes on their bytes (:mod:`placebench.report_files`), the metadata's types (:mod:`placebench.report_schema`)
and the partial report of a killed run (:mod:`placebench.report_rescue`).
"""

from __future__ import annotations

import json
import math
import os
import platform
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from placebench import metrics as M
from placebench.atomic import atomic_write, read_files, replace_files
from placebench.errors import MetricInputError, ReportError
from placebench.report_files import (
    FORMAT,
    FORMAT_VERSION,
    METADATA_FILE,
    NEW_IN_VERSION_2,
    NO_CANDIDATES,
    QUERIES_FILE,
    READABLE_VERSIONS,
    REPORT_FILES,
    SUMMARY_FILE,
    check_completeness,
    check_files,
    dumps,
    jsonable,
    read_queries,
    sha256,
    size_limit,
    summary_fields,
)
from placebench.report_records import COLUMNS, LIST_COLUMNS, RECORD_KEYS, coerce, default_value
from placebench.report_schema import check_depth, check_metadata, parse_json


# --- helpers the runner can use -------------------------------------------------------------------------
def machine_info() -> dict[str, Any]:
    """The machine a run used: CPU, thread counts and library versions (no torch import)."""
    import sys
    from importlib.metadata import PackageNotFoundError, version

    libs = {}
    for name in ("placebench", "numpy", "pandas", "scipy", "faiss-cpu", "gymnasium", "Pillow", "torch",
                 "torchvision"):
        try:
            libs[name] = version(name)
        except PackageNotFoundError:
            continue
    env_threads = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS") if k in os.environ}
    return {"cpu": platform.processor() or platform.machine(), "machine": platform.machine(),
            "platform": platform.platform(), "python": sys.version.split()[0], "cpu_count": os.cpu_count(),
            "threads": env_threads, "libraries": libs}


def latency_summary(latencies_s: Iterable[float]) -> dict[str, float]:
    """Per-step latency percentiles in milliseconds: ``{"p50", "p90", "p99", "mean", "max", "n"}``."""
    lat = np.asarray(list(latencies_s), dtype=np.float64) * 1000.0
    lat = lat[np.isfinite(lat)]
    if lat.size == 0:
        return {}
    p50, p90, p99 = np.percentile(lat, [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99), "mean": float(lat.mean()),
            "max": float(lat.max()), "n": int(lat.size)}


# --- the report -----------------------------------------------------------------------------------------
class Report:
    """One run: the per-query table, its summary metrics and metadata.

    Build it with :meth:`from_records` (the runner) or :meth:`load` (a saved run). The summary is always
    computed from the per-query table, never passed in, so it cannot disagree with it.

    Attributes:
        queries: pandas DataFrame, one row per step, columns :data:`COLUMNS`. List cells are tuples;
            ``answer == -1`` means abstain; ``candidate`` is an abstention's best guess (``-1``: none; always
            ``-1`` where answered); ``centre == -1`` means no ground-truth centre (no positive, or
            not tolerance-based); ``outcome`` is TP/FP/FN/TN (see :mod:`placebench.metrics`).
        n_db: database size (positives, answers and rankings lie in ``[0, n_db)``).
        tolerance: the frame tolerance the positives were built with, if tolerance-based.
        metadata: JSON-safe dict (see the module docstring for the keys the leaderboard reads).
        summary: metric name -> value, from :meth:`metrics`; ``NaN`` where the data cannot decide the value.
        undefined: metric name -> one-line reason, for every ``NaN`` in ``summary`` (e.g. Recall@K beyond
            the localizer's ranking depth; see :func:`placebench.metrics.recall_at_k`).
        candidates_recorded: ``False`` for a report first written in format 1 (no candidate column); see
            :attr:`lacks` and :attr:`curve_complete`.
    """

    def __init__(self, queries: pd.DataFrame, *, n_db: int, metadata: Mapping[str, Any] | None = None,
                 tolerance: int | None = None, candidates_recorded: bool = True) -> None:
        if int(n_db) != n_db or int(n_db) <= 0:
            raise ReportError(f"n_db must be a positive integer, got {n_db!r}")
        if tolerance is not None and (int(tolerance) != tolerance or tolerance < 0):
            raise ReportError(f"tolerance must be a non-negative integer or None, got {tolerance!r}")
        self.n_db = int(n_db)
        self.tolerance = None if tolerance is None else int(tolerance)
        self.candidates_recorded = bool(candidates_recorded)
        self.queries = self._normalise(queries)
        check_depth(dict(metadata or {}), "metadata")
        md = jsonable(dict(metadata or {}), "metadata")
        check_metadata(md, "metadata")
        check_completeness(md, "metadata")
        md.setdefault("placebench_version", _version())
        gt = md.setdefault("ground_truth", {})
        if self.tolerance is not None:
            gt.setdefault("rule", f"tolerance={self.tolerance}")
            gt["tolerance"] = self.tolerance
        self.metadata: dict[str, Any] = md
        self.queries["outcome"] = M.outcomes(answers=self.queries["answer"].to_numpy(),
                                             positives=self._positives(), n_db=self.n_db)
        self.summary: dict[str, float | int]
        self.undefined: dict[str, str]
        self.summary, self.undefined = self._compute()

    # --- construction -----------------------------------------------------------------------------------
    @classmethod
    def from_records(cls, records: Iterable[Mapping[str, Any]], *, n_db: int,
                     metadata: Mapping[str, Any] | None = None, tolerance: int | None = None) -> Report:
        """Build a report from one dict per scored step (what ``placebench.evaluate`` collects).

        Each record has the keys (required first):

        - ``episode`` (int), ``query`` (int: index in the query traverse), ``answer`` (int, ``-1`` = abstain),
          ``confidence`` (float, finite or ``+inf``), ``positives`` (list of int database indices);
        - optional ``candidate`` (int: an abstention's best guess, ``-1`` = none, the default; must be ``-1``
          where ``answer >= 0``), ``ranking`` (list of int, best first), ``scenes`` (ranked scene guesses:
          class indices or names), ``scene_labels`` (the image's ground-truth scene set), ``step`` (position
          in the episode; default: order of arrival within the episode), ``centre`` (int ground-truth centre for
          tolerance-based ground truth, ``-1`` = none: lets :meth:`recompute` rebuild positives at another
          tolerance), ``latency_s`` (seconds this step took).

        ``tolerance``: the frame tolerance the positives come from (then each positive set must equal
        ``[centre - tolerance, centre + tolerance] ∩ [0, n_db)``, and records need ``centre``).
        ``metadata``: see the module docstring; ``placebench_version``, ``machine`` and
        ``timings.step_latency_ms`` (from ``latency_s``) are filled in when missing.

        Raises :class:`ReportError` for a missing/unknown key or a value of the wrong type, and
        :class:`placebench.errors.MetricInputError` for answers/positives outside ``[0, n_db)`` or a NaN /
        ``-inf`` confidence.
        """
        rows: dict[str, list[Any]] = {k: [] for k in RECORD_KEYS}
        steps: dict[int, int] = {}
        n = 0
        for i, rec in enumerate(records):
            if not isinstance(rec, Mapping):
                raise ReportError(f"record {i} is a {type(rec).__name__}; expected a dict with keys "
                                  f"{', '.join(RECORD_KEYS)}")
            unknown = set(rec) - set(RECORD_KEYS)
            if unknown:
                raise ReportError(f"record {i} has unknown key(s) {sorted(unknown)}; known: {', '.join(RECORD_KEYS)}")
            for key, (required, kind) in RECORD_KEYS.items():
                if key not in rec or rec[key] is None:
                    if required and not (key == "positives" and key in rec):
                        raise ReportError(f"record {i} lacks the required key {key!r}")
                    value = default_value(key, rec, steps)
                else:
                    value = coerce(rec[key], kind, f"record {i} field {key!r}")
                rows[key].append(value)
            steps[rows["episode"][-1]] = rows["step"][-1] + 1
            n += 1
        frame = pd.DataFrame(rows)
        md = dict(metadata or {})
        md.setdefault("machine", machine_info())
        timings = dict(md.get("timings") or {})
        if "step_latency_ms" not in timings and n and any(not math.isnan(x) for x in rows["latency_s"]):
            timings["step_latency_ms"] = latency_summary(rows["latency_s"])
        if timings:
            md["timings"] = timings
        report = cls(frame, n_db=n_db, metadata=md, tolerance=tolerance)
        if tolerance is not None:
            report._check_tolerance_positives()
        return report

    @staticmethod
    def _normalise(queries: pd.DataFrame) -> pd.DataFrame:
        missing = [c for c in ("episode", "query", "answer", "confidence", "positives") if c not in queries]
        if missing:
            raise ReportError(f"per-query table lacks column(s) {missing}")
        q = pd.DataFrame(index=pd.RangeIndex(len(queries)))
        for col in COLUMNS[:-1]:
            kind = RECORD_KEYS[col][1]
            if col in queries:
                values = list(queries[col])
            elif col == "step":
                values = list(queries.groupby("episode", sort=False).cumcount())
            else:
                values = [default_value(col, {}, {})] * len(queries)
            if kind in ("list", "labels"):
                q[col] = pd.Series([tuple(v) for v in values], dtype=object)
            elif kind == "int":
                q[col] = np.asarray(values, dtype=np.int64) if values else np.zeros(0, np.int64)
            else:
                q[col] = np.asarray(values, dtype=np.float64) if values else np.zeros(0, np.float64)
        return q

    def _check_tolerance_positives(self) -> None:
        centres = self.queries["centre"].to_numpy()
        expected = _windows(centres, self.tolerance, self.n_db)  # type: ignore[arg-type]
        for i, (have, want) in enumerate(zip(self.queries["positives"], expected)):
            if tuple(want) != tuple(sorted(have)):
                raise ReportError(f"row {i}: positives {list(have)} are not [centre - {self.tolerance}, "
                                  f"centre + {self.tolerance}] ∩ [0, {self.n_db}) for centre {int(centres[i])}; "
                                  "pass the records' 'centre' or tolerance=None")

    # --- metrics ----------------------------------------------------------------------------------------
    def _positives(self, tolerance: int | None = None) -> list[np.ndarray]:
        if tolerance is None or tolerance == self.tolerance:
            return [np.asarray(p, dtype=np.int64) for p in self.queries["positives"]]
        centres = self.queries["centre"].to_numpy()
        has_pos = np.array([len(p) > 0 for p in self.queries["positives"]])
        if np.any(has_pos & (centres < 0)):
            raise ReportError(f"cannot recompute at tolerance={tolerance}: this report's per-query data has no "
                              "ground-truth centre (ground truth was not tolerance-based, or the runner did not "
                              "record 'centre')")
        return [np.asarray(w, dtype=np.int64) for w in _windows(centres, tolerance, self.n_db)]

    def _scene_inputs(self) -> tuple[list[list[Any]], list[set[Any]]] | None:
        guesses = [list(g) for g in self.queries["scenes"]]
        labels = [set(s) for s in self.queries["scene_labels"]]
        if not any(guesses) or not any(labels):
            return None
        classes = self.metadata.get("scene_classes") or []
        if classes:
            index = {name: i for i, name in enumerate(classes)}
            guesses = [[index.get(v, v) for v in g] for g in guesses]
            labels = [{index.get(v, v) for v in s} for s in labels]
        return guesses, labels

    def metrics(self, names: Sequence[str] | None = None, *, tolerance: int | None = None,
                recall_ks: Sequence[int] = M.DEFAULT_RECALL_KS,
                scene_ks: Sequence[int] = M.DEFAULT_SCENE_KS) -> dict[str, float | int]:
        """Metrics recomputed from the per-query table alone.

        ``names``: registered metric names (:data:`placebench.metrics.METRICS`; unknown names raise
        :class:`placebench.errors.UnknownNameError`), or ``None`` for all that the data supports (Recall@K
        only when some row has a ranking, scene precision only when some row has both guesses and labels).
        ``tolerance``: score against positives rebuilt from the stored centres at this frame tolerance.
        A value the data cannot decide is ``NaN`` (Recall@K for a ranking shorter than ``min(K, n_db)``
        without a positive in it); :meth:`undefined_metrics` says why.
        """
        if names is not None:
            M.check_metric_names(names)
        out = self._compute(tolerance=tolerance, recall_ks=recall_ks, scene_ks=scene_ks)[0]
        if names is None:
            return out
        missing = [n for n in names if n not in out]
        if missing:
            raise ReportError(f"metric(s) {missing} need data this report lacks (rankings or scene labels)")
        return {n: out[n] for n in names}

    def undefined_metrics(self, *, tolerance: int | None = None,
                          recall_ks: Sequence[int] = M.DEFAULT_RECALL_KS) -> dict[str, str]:
        """Metric name -> why it is undefined (``NaN`` in :meth:`metrics` with the same arguments)."""
        return self._compute(tolerance=tolerance, recall_ks=recall_ks)[1]

    def _compute(self, *, tolerance: int | None = None, recall_ks: Sequence[int] = M.DEFAULT_RECALL_KS,
                 scene_ks: Sequence[int] = M.DEFAULT_SCENE_KS) -> tuple[dict[str, float | int], dict[str, str]]:
        """Every metric the data supports and the reasons for the undefined ones."""
        positives = self._positives(tolerance)
        answers = self.queries["answer"].to_numpy()
        out: dict[str, float | int] = dict(M.localization_summary(
            answers=answers, confidences=self.queries["confidence"].to_numpy(), positives=positives,
            n_db=self.n_db, candidates=self.queries["candidate"].to_numpy()))
        undefined: dict[str, str] = {}
        if any(len(r) for r in self.queries["ranking"]):
            values, undefined = M.recall_at_k_with_reasons(rankings=list(self.queries["ranking"]),
                                                           positives=positives, ks=recall_ks, n_db=self.n_db)
            out.update(values)
        scenes = self._scene_inputs()
        if scenes is not None:
            out.update(M.scene_precision_at_k(guesses=scenes[0], labels=scenes[1], ks=scene_ks))
        return out, undefined

    def operating_point(self, threshold: float, *, tolerance: int | None = None) -> dict[str, float | int]:
        """Precision, recalls, F1s and counts of this run's guesses (answers, else candidates) kept only where
        ``confidence > threshold`` (:func:`placebench.metrics.operating_point`): e.g. the paper's ``mu = 1.2``
        point of a ``unified`` run, whose :meth:`pr_curve` covers every ratio when :attr:`curve_complete`."""
        return M.operating_point(answers=self.queries["answer"].to_numpy(),
                                 confidences=self.queries["confidence"].to_numpy(),
                                 positives=self._positives(tolerance), threshold=threshold, n_db=self.n_db,
                                 candidates=self.queries["candidate"].to_numpy())

    def pr_curve(self, *, tolerance: int | None = None) -> M.PRCurve:
        """The PR curve of this run (see :func:`placebench.metrics.pr_curve`)."""
        return M.pr_curve(answers=self.queries["answer"].to_numpy(),
                          confidences=self.queries["confidence"].to_numpy(),
                          positives=self._positives(tolerance), n_db=self.n_db,
                          candidates=self.queries["candidate"].to_numpy())

    def recompute(self, *, tolerance: int) -> Report:
        """A new report scored at another frame tolerance, from the stored ground-truth centres alone."""
        if int(tolerance) != tolerance or tolerance < 0:
            raise ReportError(f"tolerance must be a non-negative integer, got {tolerance!r}")
        q = self.queries.drop(columns=["outcome"]).copy()
        q["positives"] = [tuple(int(x) for x in p) for p in self._positives(int(tolerance))]
        md = json.loads(json.dumps(self.metadata))
        md["ground_truth"] = {**md.get("ground_truth", {}), "rule": f"tolerance={int(tolerance)}",
                              "tolerance": int(tolerance), "recomputed_from": self.metadata.get("ground_truth")}
        return Report(q, n_db=self.n_db, metadata=md, tolerance=int(tolerance),
                      candidates_recorded=self.candidates_recorded)

    # --- convenience ------------------------------------------------------------------------------------
    @property
    def curve_complete(self) -> bool | None:
        """Whether the PR curve is whole: ``True`` when every abstention names a candidate (or nothing
        abstained), so the sweep covers every query's guess whatever the localizer's own threshold;
        ``False`` when some abstention names none (``summary["n_no_guess"] > 0``: the curve stops at the
        localizer's threshold); ``None`` (unknown) for a format-1 report that abstains anywhere."""
        if int(self.summary["n_no_guess"]) == 0:
            return True
        return False if self.candidates_recorded else None

    @property
    def lacks(self) -> dict[str, str]:
        """What this report cannot say, field -> why (empty for a report written with candidates)."""
        if self.candidates_recorded:
            return {}
        out = {"candidate": NO_CANDIDATES}
        if self.curve_complete is None:
            out["curve_complete"] = ("unknown: the run abstained on some queries and format 1 did not record whether "
                                     "those abstentions had a best guess")
        return out

    @property
    def complete(self) -> bool:
        """``False`` for the partial report of a run that stopped early (``metadata["complete"] is False``;
        ``metadata["incomplete"]`` then says why and where); reports without the field are complete."""
        return self.metadata.get("complete", True) is not False

    @property
    def localizer(self) -> str:
        return str((self.metadata.get("localizer") or {}).get("name", "?"))

    @property
    def dataset(self) -> str:
        return str((self.metadata.get("dataset") or {}).get("name", "?"))

    def __len__(self) -> int:
        return len(self.queries)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Report):
            return NotImplemented
        return (self.n_db == other.n_db and self.tolerance == other.tolerance and self.metadata == other.metadata
                and self.candidates_recorded == other.candidates_recorded
                and self.summary.keys() == other.summary.keys()
                and all(_same_value(v, other.summary[k]) for k, v in self.summary.items())
                and _frames_equal(self.queries, other.queries))

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        s = self.summary
        return (f"Report(localizer={self.localizer!r}, dataset={self.dataset!r}, rows={len(self)}, "
                f"n_db={self.n_db}, tolerance={self.tolerance}, precision={s['precision']:.3f}, "
                f"recall={s['recall']:.3f}, max_f1={s['max_f1']:.3f})")

    # --- persistence ------------------------------------------------------------------------------------
    def _files(self) -> dict[str, bytes]:
        table = self.queries.copy()
        for col in LIST_COLUMNS:
            table[col] = [json.dumps(list(v)) for v in table[col]]
        table["confidence"] = [repr(float(c)) for c in table["confidence"]]
        table["latency_s"] = [repr(float(c)) for c in table["latency_s"]]
        queries = table.to_csv(index=False, lineterminator="\n").encode("utf-8")
        metadata = dumps(self.metadata)
        summary = dumps({
            "format": FORMAT, "format_version": FORMAT_VERSION, "n_db": self.n_db, "tolerance": self.tolerance,
            "n_rows": len(self), "localizer": self.localizer, "dataset": self.dataset,
            "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "metrics": jsonable(self.summary, "metrics"),  # an undefined (NaN) value is written as null
            "undefined": dict(self.undefined),
            "curve_complete": self.curve_complete, "lacks": self.lacks,
            "files": {QUERIES_FILE: {"sha256": sha256(queries), "bytes": len(queries)},
                      METADATA_FILE: {"sha256": sha256(metadata), "bytes": len(metadata)}},
        })
        return {QUERIES_FILE: queries, METADATA_FILE: metadata, SUMMARY_FILE: summary}

    def save(self, directory: str | os.PathLike[str]) -> Path:
        """Write ``queries.csv``, ``metadata.json`` and ``summary.json`` into ``directory`` (created if needed).

        All or nothing at every instant, SIGKILL included: :func:`placebench.atomic.replace_files` keeps the
        previous three files as a rollback journal while it writes the new ones (``summary.json`` last), so
        a concurrent :meth:`load` or one after a crash reads either the previous report or this one, never a
        mix. An exception while saving puts the previous files back. One writer per folder: a save while
        another process saves into ``directory`` raises :class:`placebench.errors.FolderLockedError` naming
        it, and writes nothing. Files are created with the umask's permissions; other files in
        ``directory`` are left alone. Returns the directory.
        """
        return replace_files(directory, self._files(), check=check_files)

    @classmethod
    def load(cls, directory: str | os.PathLike[str]) -> Report:
        """Read a report saved by :meth:`save`; the result ``==`` the saved report.

        Checks the format version, that ``queries.csv`` and ``metadata.json`` are the bytes
        ``summary.json`` names (SHA-256), every field's type, and that the stored metrics equal those
        recomputed from ``queries.csv``. Any failure raises :class:`ReportError` naming the file and field.
        Each file is read once and the bytes hashed are the bytes parsed; while a save into ``directory`` is
        running (or after one was killed) the previous, complete report is read
        (:func:`placebench.atomic.read_files`). Never writes.
        """
        try:
            d, raw = read_files(directory, REPORT_FILES, check=check_files, limit=size_limit)
        except OSError as exc:
            raise ReportError(f"{exc.filename or directory}: cannot be read ({exc.strerror or exc})") from None
        summary = summary_fields(d, raw)
        n_db, tol, n_rows, stored = (summary[k] for k in ("n_db", "tolerance", "n_rows", "metrics"))
        version = summary["format_version"]
        metadata = parse_json(raw[METADATA_FILE], str(d / METADATA_FILE))  # type: ignore[arg-type]
        check_metadata(metadata, str(d / METADATA_FILE))
        check_completeness(metadata, d / METADATA_FILE)
        table = read_queries(d / QUERIES_FILE, raw[QUERIES_FILE], version)  # type: ignore[arg-type]
        if len(table) != n_rows:
            raise ReportError(f"{d / SUMMARY_FILE}: field n_rows = {n_rows} but {d / QUERIES_FILE} has "
                              f"{len(table)} rows")
        try:
            report = cls(table, n_db=n_db, metadata=metadata, tolerance=tol,
                         candidates_recorded=summary["candidates_recorded"])
        except MetricInputError as exc:
            raise ReportError(f"{d / QUERIES_FILE}: {exc}") from None
        for key, value in report.summary.items():
            if version == 1 and key in NEW_IN_VERSION_2:
                continue
            if key not in stored:
                raise ReportError(f"{d / SUMMARY_FILE}: field metrics.{key} is missing")
            if isinstance(value, float) and math.isnan(value):
                if stored[key] is not None:
                    raise ReportError(f"{d / SUMMARY_FILE}: field metrics.{key} = {stored[key]!r} but it is undefined "
                                      f"for the per-query data in {QUERIES_FILE}: {report.undefined.get(key, '')} "
                                      "(hand-edited, or written by a placebench that stated it anyway; rerun)")
                continue
            if not _same_number(stored[key], value):
                raise ReportError(f"{d / SUMMARY_FILE}: field metrics.{key} = {stored[key]!r} but the per-query "
                                  f"data in {QUERIES_FILE} give {value!r} (hand-edited?)")
        extra = set(stored) - set(report.summary)
        if extra:
            raise ReportError(f"{d / SUMMARY_FILE}: unknown field(s) metrics.{sorted(extra)[0]}")
        if version >= 2 and summary["curve_complete"] is not report.curve_complete:
            raise ReportError(f"{d / SUMMARY_FILE}: field curve_complete = {summary['curve_complete']!r} but the "
                              f"per-query data in {QUERIES_FILE} give {report.curve_complete!r} (hand-edited?)")
        return report


# --- module helpers -------------------------------------------------------------------------------------
def _version() -> str:
    from placebench import __version__

    return __version__


def _windows(centres: np.ndarray, tolerance: int, n_db: int) -> list[tuple[int, ...]]:
    return [tuple(range(max(0, int(c) - tolerance), min(n_db, int(c) + tolerance + 1))) if c >= 0 else ()
            for c in centres]


def _frames_equal(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    if list(a.columns) != list(b.columns) or len(a) != len(b):
        return False
    for col in a.columns:
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f":
            if not np.array_equal(x, y, equal_nan=True):
                return False
        elif list(x) != list(y):
            return False
    return True


def _same_value(a: Any, b: Any) -> bool:
    """Equal numbers, NaN equal to NaN (two undefined values agree)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def _same_number(a: Any, b: Any) -> bool:
    if isinstance(a, bool) or not isinstance(a, (int, float)):
        return False
    return a == b or math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-15)




#: re-exported: the names other modules and users import from here (``report_files``/``report_records`` define them)
__all__ = ["COLUMNS", "FORMAT_VERSION", "METADATA_FILE", "QUERIES_FILE", "READABLE_VERSIONS", "RECORD_KEYS",
           "SUMMARY_FILE", "Report", "atomic_write", "latency_summary", "machine_info"]
