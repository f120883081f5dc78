"""The leaderboard: saved reports merged into one table, ranked only where the ground truth is the same.

Two runs are *comparable* when they share the dataset name, the environment definition (the dataset
fingerprint; for a generated route, the generator's inputs without its seed), ground-truth rule (e.g.
``tolerance=3``) and evaluation protocol. Rows are grouped by that key (column ``group``), sorted and ranked
within their group (column ``rank``), and every row whose dataset also appears under another key carries a
``note`` saying what differs, so numbers scored against different ground truth are never ranked in one
column silently. Runs of one localizer configuration in one group are one row: each metric's mean over
them, its spread and a 95% bootstrap interval (:mod:`placebench.aggregate`; ``docs/comparisons.md``), with
byte-identical runs counted once. A partial report (a run that stopped early, :attr:`Report.complete`
false) is refused unless ``include_incomplete=True`` (``--include-incomplete``): its metrics cover only the
frames scored.

The function :func:`leaderboard` is ``placebench.leaderboard``; this module was ``placebench.leaderboard``
until issue 23 (that name now resolves to the function, and importing names from it is a deprecated alias of
this module: :mod:`placebench.deprecation`).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from placebench import aggregate as A
from placebench import metrics as M
from placebench.errors import InvalidRunError, MetricSelectionError, PlacebenchError, ReportError, UnknownNameError
from placebench.report import SUMMARY_FILE, Report

#: metric columns shown by default (those no report has are dropped)
DEFAULT_METRICS: tuple[str, ...] = (
    "precision", "recall", "recall_paper", "f1", "f1_paper", "max_f1", "max_f1_paper", "auprc",
    "recall_at_100p", "extended_precision", "recall_at_1_with_positive", "recall_at_5_with_positive",
    "recall_at_10_with_positive", "scene_precision_at_1", "scene_precision_at_5",
)
DEFAULT_SORT = "max_f1"
#: step parts a report may time (``metadata.timings.steps_ms``, see :class:`placebench.Localizer`)
LATENCY_PARTS: tuple[str, ...] = ("preprocess", "network", "search", "matching")
#: latency columns ``metrics=`` (``--metrics``) accepts besides the registered metrics, in milliseconds:
#: ``step_ms_p50``/``step_ms_p90`` (the whole ``localize()`` call, ``timings.step_latency_ms``) and
#: ``<part>_ms_p50``/``<part>_ms_p90`` per part (``timings.steps_ms.<part>``); NaN where a run has none
LATENCY_COLUMNS: dict[str, tuple[str, str]] = {
    f"{part}_ms_{q}": (part, q) for part in ("step", *LATENCY_PARTS) for q in ("p50", "p90")}
#: identity columns, in order, before the metrics
ID_COLUMNS = ("group", "rank", "localizer", "dataset", "ground_truth", "protocol", "fingerprint")
TAIL_COLUMNS = ("curve_complete", "n_queries", "step_ms_p50", "run", "note")


def find_runs(paths: Iterable[str | os.PathLike[str]]) -> list[Path]:
    """Report directories under ``paths``.

    A path is a report directory (has ``summary.json``), a ``summary.json`` file, or a folder searched
    recursively for report directories (hidden folders below it are not searched: they hold the rollback
    journal of a save in progress, ``.git``, editor backups). Other files (``runs/leaderboard.png`` matched
    by ``runs/*``) are skipped with a warning. Raises :class:`ReportError` when a named directory does not
    exist or nothing is found.
    """
    paths = list(paths)
    found: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_file():
            if p.name == SUMMARY_FILE:
                found.append(p.parent)
            else:
                warnings.warn(f"{p}: not a report directory; skipped", stacklevel=2)
        elif p.is_dir():
            if (p / SUMMARY_FILE).is_file():
                found.append(p)
            else:
                found.extend(sorted(s.parent for s in p.rglob(SUMMARY_FILE)
                                    if not any(part.startswith(".") for part in s.relative_to(p).parts)))
        else:
            raise ReportError(f"{p}: no such report directory")
    unique = list({f.resolve(): f for f in reversed(found)}.values())[::-1]  # dedupe, keep first spelling
    if not unique:
        raise ReportError(f"no report (a directory with {SUMMARY_FILE}) under {', '.join(map(str, paths))}")
    return unique


class SkippedRunWarning(UserWarning):
    """A run left out by ``skip_invalid=True``; the message names its directory and why it is invalid."""


def load_runs(paths: Iterable[str | os.PathLike[str]], *, skip_invalid: bool = False) -> list[tuple[Path, Report]]:
    """``(directory, Report)`` for every report under ``paths`` (see :func:`find_runs`).

    A run that does not load (:meth:`Report.load` raises) fails the whole call with an
    :class:`~placebench.errors.InvalidRunError` (a :class:`ReportError`) naming the run, unless
    ``skip_invalid``: then it is left out with one :class:`SkippedRunWarning`
    (``"<directory>: skipped: <reason>"``) and the others are returned; a :class:`ReportError` still says
    so when none is left.
    """
    paths = list(paths)
    runs, skipped = [], []
    for d in find_runs(paths):
        try:
            runs.append((d, Report.load(d)))
        except PlacebenchError as exc:
            reason = " ".join(str(exc).split())
            if not skip_invalid:
                raise InvalidRunError(d, f"run {d} is invalid: {reason}") from exc
            skipped.append(d)
            warnings.warn(SkippedRunWarning(f"{d}: skipped: {reason}"), stacklevel=2)
    if not runs:
        raise ReportError(f"no valid report under {', '.join(map(str, paths))}: all {len(skipped)} skipped")
    return runs


def _describe(value: Any) -> str:
    if value is None or value == {}:
        return "-"
    if isinstance(value, dict):
        if "name" in value and len(value) == 1:
            return str(value["name"])
        return json.dumps(value, sort_keys=True, separators=(",", ":"))
    return str(value)


def _protocol(md: dict[str, Any]) -> str:
    """What was scored: the protocol name, plus the episode length for sub-sequence protocols.

    Seed, episode count and number of vector envs change the sample, not what is measured, so they do not
    split groups.
    """
    protocol = md.get("protocol")
    if protocol is None:
        protocol = ((md.get("env") or {}).get("kwargs") or {}).get("protocol")
    if isinstance(protocol, dict) and "name" in protocol:
        name = str(protocol["name"])
        length = protocol.get("episode_length")
        return name if name == "full" or length is None else f"{name}(episode_length={length})"
    return _describe(protocol)


def _identity(report: Report) -> dict[str, Any]:
    md = report.metadata
    dataset = md.get("dataset") or {}
    gt = md.get("ground_truth") or {}
    rule = gt.get("rule") or ("tolerance=" + str(report.tolerance) if report.tolerance is not None else None)
    return {
        "localizer": report.localizer,
        "dataset": str(dataset.get("name", "?")),
        "ground_truth": _describe(rule),
        "protocol": _protocol(md),
        "fingerprint": str(dataset.get("fingerprint") or "-")[:12],
    }


def _incomplete_note(report: Report) -> str:
    info = report.metadata.get("incomplete") or {}
    where = (f" at episode {info['episode']}, frame {info['frame']}" if info.get("episode") is not None else "")
    return f"incomplete: {len(report)} frames, stopped{where} ({info.get('error') or info.get('reason', '?')})"


def _curve_note(report: Report) -> str:
    """Why a row's PR curve is not whole ("" when it is): see :attr:`Report.curve_complete`."""
    if report.curve_complete:
        return ""
    n = int(report.summary.get("n_no_guess", 0))
    if report.curve_complete is None:
        return (f"curve unknown: a format-1 report whose {n} abstentions recorded no candidate, so its curve-based "
                "metrics (max_f1, auprc, ...) may stop at the localizer's own threshold")
    return (f"curve incomplete: {n} abstentions name no candidate, so the curve-based metrics (max_f1, auprc, ...) "
            "stop at the localizer's own threshold and are not comparable with whole curves")


def check_complete(runs: Sequence[tuple[Path | str, Report]]) -> None:
    """Raise :class:`ReportError` naming every partial report among ``runs`` (see :attr:`Report.complete`)."""
    partial = [f"{path} ({_incomplete_note(report)})" for path, report in runs if not report.complete]
    if partial:
        raise ReportError(f"{len(partial)} run(s) are incomplete and are not ranked: {'; '.join(partial)}; rerun "
                          "them, or pass --include-incomplete (include_incomplete=True) to rank them anyway")


def check_metric_selection(metrics: Iterable[str]) -> list[str]:
    """``metrics`` as a list, each a registered metric (or a :data:`LATENCY_COLUMNS` name) named once: an
    unknown name raises :class:`UnknownNameError` listing the known ones, a name given twice
    :class:`MetricSelectionError` naming it (a table with two columns of one name cannot be sorted or plotted
    by that name)."""
    names = list(metrics)
    for name in names:
        if name not in M.METRICS and name not in LATENCY_COLUMNS:
            raise UnknownNameError("metric", name, [*M.METRICS, *LATENCY_COLUMNS])
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise MetricSelectionError(f"metrics {names}: {', '.join(map(repr, twice))} given more than once; "
                                   "name each metric once")
    return names


#: the columns of each shown metric ``M``: its mean over the row's runs, the 95% interval, the spread
STAT_SUFFIXES = ("", "_ci95_low", "_ci95_high", "_std")
#: columns after the metrics: distinct runs folded into the row, and byte-identical copies left out
COUNT_COLUMNS = ("runs", "duplicates")
DEFAULT_BOOTSTRAP = 1000
BOOTSTRAP_SEED = 0


def _value(report: Report, name: str) -> float:
    value = _latency(report, name) if name in LATENCY_COLUMNS else report.summary.get(name, math.nan)
    return math.nan if value is None else float(value)


def _row_runs(runs: Sequence[tuple[Path | str, Report]]) -> list[list[int]]:
    """Indices of ``runs`` per leaderboard row, in order of first appearance: runs of one localizer
    configuration on one environment definition (:mod:`placebench.aggregate`), a partial run alone."""
    rows: dict[Any, list[int]] = {}
    for i, (path, report) in enumerate(runs):
        ident = _identity(report)
        key: tuple[Any, ...] = (ident["dataset"], A.environment_definition(report), ident["ground_truth"],
                                ident["protocol"], A.localizer_configuration(report))
        if not report.complete:
            key = (*key, str(path))
        rows.setdefault(key, []).append(i)
    return list(rows.values())


def build_table(runs: Sequence[tuple[Path | str, Report]], *, metrics: Sequence[str] | None = None,
                sort: str = DEFAULT_SORT, ascending: bool | None = None,
                include_incomplete: bool = False, bootstrap: int = DEFAULT_BOOTSTRAP,
                bootstrap_seed: int = BOOTSTRAP_SEED) -> pd.DataFrame:
    """The leaderboard table from already-loaded ``(directory, Report)`` pairs (see :func:`leaderboard`).

    ``bootstrap``: resamples of each 95% interval (0: no intervals); ``bootstrap_seed`` fixes them, so the
    same runs always give the same table.
    """
    if not include_incomplete:
        check_complete(runs)
    if isinstance(bootstrap, bool) or not isinstance(bootstrap, int) or bootstrap < 0:
        raise ReportError(f"bootstrap must be a non-negative number of resamples, got {bootstrap!r}")
    explicit = metrics is not None
    names = check_metric_selection(metrics) if explicit else list(DEFAULT_METRICS)
    if not explicit:  # drop default metrics no run has (e.g. Recall@K without rankings); keep undefined ones
        names = [n for n in names if any(n in report.summary for _, report in runs)]
    rows, members = [], {}
    for indices in _row_runs(runs):
        distinct: dict[str, int] = {}
        for i in indices:
            distinct.setdefault(A.answers_digest(runs[i][1]), i)
        kept = list(distinct.values())
        twins = [i for i in indices if i not in kept]
        reports = [runs[i][1] for i in kept]
        first = reports[0]
        row = _identity(first)
        prints = {str((r.metadata.get("dataset") or {}).get("fingerprint") or "-") for r in reports}
        row["fingerprint"] = prints.pop()[:12] if len(prints) == 1 else f"{len(prints)} routes"
        row["definition"] = A.environment_definition(first)
        values = np.array([[_value(r, n) for n in names] for r in reports], dtype=np.float64).reshape(len(kept), -1)
        stats = A.row_statistics(values, names, report=first if len(kept) == 1 else None, resamples=bootstrap,
                                 seed=bootstrap_seed)
        for name in names:
            st = stats[name]
            row.update({name: st.mean, f"{name}_ci95_low": st.ci95[0], f"{name}_ci95_high": st.ci95[1],
                        f"{name}_std": st.std})
        row["runs"], row["duplicates"] = len(kept), len(twins)
        whole = [r.curve_complete for r in reports]
        row["curve_complete"] = False if False in whole else (None if None in whole else True)
        sizes = {len(r) for r in reports}
        row["n_queries"] = sizes.pop() if len(sizes) == 1 else float(np.mean([len(r) for r in reports]))
        latencies = [_latency(r, "step_ms_p50") for r in reports]
        row["step_ms_p50"] = math.nan if any(math.isnan(x) for x in latencies) else float(np.mean(latencies))
        row["run"] = str(runs[kept[0]][0])
        row["_notes"] = _row_notes(runs, kept, twins, names)
        rows.append(row)
        members[row["run"]] = [str(runs[i][0]) for i in kept]
    table = pd.DataFrame(rows)
    key_cols = ["dataset", "definition", "ground_truth", "protocol"]
    keys = table[key_cols].apply(tuple, axis=1)
    # group ids: dataset name plus a counter when the dataset has several ground truths
    group_of: dict[tuple, str] = {}
    for ds, sub in table.groupby("dataset", sort=True):
        distinct_keys = list(dict.fromkeys(keys[sub.index]))
        for j, key in enumerate(distinct_keys):
            group_of[key] = ds if len(distinct_keys) == 1 else f"{ds}#{j + 1}"
    table["group"] = [group_of[k] for k in keys]
    notes = []
    for i, key in enumerate(keys):
        parts = []
        for other in (k for k in group_of if k[0] == key[0] and k != key):
            diffs = "; ".join(f"{'fingerprint' if col == 'definition' else col} {b} there vs {a} here"
                              for col, a, b in zip(key_cols, key, other) if a != b)
            parts.append(f"not ranked with {group_of[other]} ({diffs})")
        same = (keys == key) & (table["localizer"] == table.at[i, "localizer"])
        if same.sum() > 1:
            parts.append(f"{int(same.sum())} rows of this localizer in this group (other configurations or partial "
                         "runs)")
        parts.extend(table.at[i, "_notes"])
        notes.append("; ".join(parts))
    table["note"] = notes
    tail = [c for c in TAIL_COLUMNS if c not in names]  # n_queries asked for as a metric: shown there, once
    columns = [*ID_COLUMNS, *(f"{n}{suffix}" for n in names for suffix in STAT_SUFFIXES), *COUNT_COLUMNS, *tail]
    if sort not in columns:
        raise UnknownNameError("sort column", sort, [c for c in columns if c not in ("note", "run")])
    if ascending is None:
        ascending = default_ascending(sort)
    table = table.sort_values(["group", sort], ascending=[True, ascending], na_position="last", kind="stable")
    table["rank"] = table.groupby("group", sort=False).cumcount() + 1
    out = table[columns].reset_index(drop=True)
    out.attrs["members"] = members
    out.attrs["bootstrap"] = {"resamples": bootstrap, "seed": bootstrap_seed}
    return out


def _row_notes(runs: Sequence[tuple[Path | str, Report]], kept: list[int], twins: list[int],
               names: Sequence[str]) -> list[str]:
    """What a row's note says about its own runs: how many routes, twins folded, partial, undefined."""
    parts = []
    reports = [runs[i][1] for i in kept]
    if len(kept) > 1:
        prints = {str((r.metadata.get("dataset") or {}).get("fingerprint")) for r in reports}
        seeds = sorted({str(A.route_seed(r)) for r in reports if A.route_seed(r) is not None})
        where = f" (route seeds {', '.join(seeds)})" if seeds else ""
        parts.append(f"mean of {len(kept)} runs over {len(prints)} route(s){where}")
    if twins:
        parts.append(f"{len(twins)} byte-identical duplicate run(s) folded in, not counted: "
                     f"{', '.join(str(runs[i][0]) for i in twins)}")
    for report in reports:
        if not report.complete:
            parts.append(_incomplete_note(report))
    scored = sum(1 for r in reports if r.metadata.get("scored_from_predictions"))  # placebench score: not run here
    if scored:
        of = f" ({scored} of {len(reports)} runs)" if len(reports) > 1 else ""
        parts.append(f"scored from predictions{of} (causality and latency not measured)")
    parts.extend(dict.fromkeys(note for note in map(_curve_note, reports) if note))
    undefined = sorted({n for r in reports for n in names if n in r.undefined})
    if undefined:  # "-" in the table; the reason is in the run's summary.json "undefined"
        parts.append(f"undefined (reason in summary.json): {', '.join(undefined)}")
    return parts


def row_members(table: pd.DataFrame, run: str) -> list[str]:
    """The directories of the distinct runs folded into the row whose ``run`` column is ``run`` (the row's
    first run); ``[run]`` for a table without that record."""
    return list((table.attrs.get("members") or {}).get(str(run), [str(run)]))


def default_ascending(column: str) -> bool:
    """Whether ``column`` ranks best first in ascending order: a registered metric by its direction
    (``higher_is_better``; its ``_ci95_low``/``_ci95_high``/``_std`` columns as the metric), latencies, identity
    columns and ``run`` ascending, any other column descending."""
    base = next((column[:-len(suffix)] for suffix in STAT_SUFFIXES[1:] if column.endswith(suffix)
                 and column[:-len(suffix)] in (*M.METRICS, *LATENCY_COLUMNS)), column)
    if base in M.METRICS:
        return not M.METRICS[base].higher_is_better
    return base in (*ID_COLUMNS, "run", *LATENCY_COLUMNS)


def _latency(report: Report, column: str) -> float:
    """A :data:`LATENCY_COLUMNS` value of one report (ms), NaN when the report did not record it."""
    part, q = LATENCY_COLUMNS[column]
    timings = report.metadata.get("timings") or {}
    where = timings.get("step_latency_ms") if part == "step" else (timings.get("steps_ms") or {}).get(part)
    value = (where or {}).get(q)
    return math.nan if value is None else float(value)


def leaderboard(paths: Iterable[str | os.PathLike[str]], *, metrics: Sequence[str] | None = None,
                sort: str = DEFAULT_SORT, ascending: bool | None = None,
                skip_invalid: bool = False, include_incomplete: bool = False,
                bootstrap: int = DEFAULT_BOOTSTRAP, bootstrap_seed: int = BOOTSTRAP_SEED) -> pd.DataFrame:
    """One row per localizer configuration and environment definition, ranked within comparable groups.

    Args:
        paths: report directories, or folders holding them (see :func:`find_runs`).
        metrics: registered metric names to show (:data:`placebench.metrics.METRICS`); default
            :data:`DEFAULT_METRICS` minus those no run has. Unknown names raise
            :class:`placebench.errors.UnknownNameError` listing the known ones, a name given twice
            :class:`placebench.errors.MetricSelectionError`.
        sort: the column to rank by within each group (default ``max_f1``: the row's mean).
        ascending: sort direction; default: best first by the metric's direction.
        skip_invalid: rank the runs that load and leave out the others, each with a
            :class:`SkippedRunWarning` naming it and the reason; default: one invalid run raises
            :class:`ReportError` naming it (see :func:`load_runs`).
        include_incomplete: rank partial reports too (runs that stopped early; each is a row of its own
            and its ``note`` says so); by default one raises :class:`placebench.errors.ReportError` naming them.
        bootstrap: resamples of each 95% interval (default 1,000; 0: none); ``bootstrap_seed`` fixes them.

    Rows: the runs of one localizer configuration (name, config, version) on one environment definition
    (dataset, ground-truth rule, protocol, and the dataset fingerprint or, for a generated route, the
    generator's inputs without the route seed: :func:`placebench.aggregate.environment_definition`) are one
    row; runs with byte-identical answers (:func:`placebench.aggregate.answers_digest`) count once.

    Columns: ``group`` (rows with the same group share dataset, definition, ground-truth rule and protocol;
    only they are ranked against each other), ``rank`` (within the group), ``localizer``, ``dataset``,
    ``ground_truth``, ``protocol``, ``fingerprint`` (first 12 characters, or ``"N routes"``); then for each
    metric ``M``: ``M`` (mean over the row's distinct runs), ``M_ci95_low``, ``M_ci95_high`` (95% percentile
    bootstrap interval: over the queries for one run, over the runs for several), ``M_std`` (standard
    deviation across runs, ``ddof = 1``; NaN for one run); ``runs`` (distinct runs), ``duplicates``
    (byte-identical copies folded in), ``curve_complete`` (:attr:`placebench.report.Report.curve_complete`
    of every run of the row: true when every abstention names a candidate, so the curve-based metrics are
    whole; false when some run's do not; empty (``?`` in markdown) when unknown, for format-1 reports),
    ``n_queries`` (per run), ``step_ms_p50`` (mean median per-step latency, when recorded), ``run`` (the
    row's first directory; :func:`row_members` lists all) and ``note`` (what differs from the dataset's
    other groups; the routes averaged; duplicates; a curve that is not whole; which shown metrics are
    undefined). An undefined metric (e.g. Recall@10 of a localizer that ranks 5 rows) is NaN here and ``-``
    in :func:`to_markdown`, never a stand-in value; its reason is in the report
    (:attr:`placebench.report.Report.undefined`, ``summary.json`` field ``undefined``). The definitions are
    in ``docs/comparisons.md``.
    """
    return build_table(load_runs(paths, skip_invalid=skip_invalid), metrics=metrics, sort=sort, ascending=ascending,
                       include_incomplete=include_incomplete, bootstrap=bootstrap, bootstrap_seed=bootstrap_seed)


def format_interval(mean: float, low: float, high: float, *, floatfmt: str = ".3f", cifmt: str = ".2f") -> str:
    """``0.838 [0.77, 0.90]``: a mean and its 95% interval; ``0.838`` without one, ``-`` when undefined."""
    if mean is None or math.isnan(mean):
        return "-"
    if low is None or high is None or math.isnan(low) or math.isnan(high):
        return format(mean, floatfmt)
    return f"{format(mean, floatfmt)} [{format(low, cifmt)}, {format(high, cifmt)}]"


def to_markdown(table: pd.DataFrame, *, floatfmt: str = ".3f") -> str:
    """A GitHub-flavoured markdown table (no dependency on ``tabulate``); NaN prints as ``-``. Text cells are
    :func:`~placebench.display.printable` (a newline, carriage return or terminal escape in a name is shown
    escaped) and ``|`` is escaped.

    A column ``M`` with ``M_ci95_low`` and ``M_ci95_high`` beside it (a :func:`build_table` metric) is one
    cell ``0.838 [0.77, 0.90]`` (:func:`format_interval`); those two columns and ``M_std`` are not printed
    (they are in the CSV).
    """
    from placebench.display import printable

    def cell(v: Any) -> str:
        if v is None:
            return "?"
        if isinstance(v, (bool, np.bool_)):
            return "yes" if v else "no"
        if isinstance(v, float):
            return "-" if math.isnan(v) else format(v, floatfmt)
        return printable(v).replace("|", "\\|")

    with_ci = [c for c in table.columns if f"{c}_ci95_low" in table.columns and f"{c}_ci95_high" in table.columns]
    hidden = {f"{c}{suffix}" for c in with_ci for suffix in STAT_SUFFIXES[1:]}
    shown = [c for c in table.columns if c not in hidden]
    header = [str(c) for c in shown]
    at = {c: j for j, c in enumerate(table.columns)}
    body = []
    for row in table.itertuples(index=False):  # keeps each column's type (an int column prints as ints)
        body.append([format_interval(float(row[at[c]]), float(row[at[f"{c}_ci95_low"]]),
                                     float(row[at[f"{c}_ci95_high"]]), floatfmt=floatfmt)
                     if c in with_ci else cell(row[at[c]]) for c in shown])
    numeric = [pd.api.types.is_numeric_dtype(table[c]) for c in shown]
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join("---:" if num else "---" for num in numeric) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines) + "\n"


def to_csv(table: pd.DataFrame) -> str:
    """The table as CSV (RFC 4180 quoting: a cell holding a comma or a quote is quoted, its quotes doubled),
    text cells :func:`~placebench.display.printable`: a name holding a comma, a quote, a newline or a terminal
    escape stays in its one cell and is shown escaped, so every row is one line."""
    from placebench.display import printable

    text = table.copy()
    for col in text.columns:
        if not pd.api.types.is_numeric_dtype(text[col]):
            text[col] = [v if isinstance(v, float) and math.isnan(v) else printable(v) for v in text[col]]
    return text.to_csv(index=False, lineterminator="\n")


__all__ = ["DEFAULT_METRICS", "DEFAULT_SORT", "SkippedRunWarning", "build_table", "check_complete",
           "check_metric_selection", "default_ascending", "find_runs",
           "format_interval", "leaderboard", "load_runs", "row_members", "to_csv", "to_markdown"]
