"""The leaderboard page's content: the :func:`placebench.leaderboard.build_table` DataFrame cut into one table
per comparable group, each cell carrying the exact text of ``--format csv`` for sorting and checking.

Nothing here is HTML (the template, ``templates/leaderboard.html.j2``, does the markup and Jinja2 escapes
every string); this module decides what the page says:

- one :class:`Group` per value of the table's ``group`` column, in the table's order. The columns that
  describe a group (``dataset``, ``fingerprint``, ``ground_truth``, ``protocol``) are stated once above its
  table when they have one value in all its rows; every other column of the DataFrame is a table column, in
  the DataFrame's order, whatever columns it has.
- a column ``X`` with companions ``X_ci95_low`` and ``X_ci95_high`` (a mean and its 95% interval) shows
  ``mean [low, high]`` in one cell (as the markdown table: ``0.838 [0.77, 0.90]``); the three raw numbers
  stay in the cell's data (``value``, ``low``, ``high``).
- every cell keeps :attr:`Cell.value`, the cell's text in the table's CSV (:func:`placebench.leaderboard.to_csv`,
  what ``placebench leaderboard --format csv`` prints), so the page sorts on, and can be checked against, exactly
  the CSV's numbers; the shown text is :func:`placebench.leaderboard.to_markdown`'s (numbers to ``.3f``,
  booleans ``yes``/``no``), an undefined number (an empty CSV cell) ``-`` with its reason when the report
  gives one.
- each row has its details from the report its ``run`` names (the first of the runs it averages, all of
  which are listed): localizer configuration, environment, placebench version, machine, latency parts, why
  a metric is undefined, the report's folder name.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from placebench import metrics as M
from placebench.leaderboard_table import (
    LATENCY_COLUMNS,
    LATENCY_PARTS,
    default_ascending,
    format_interval,
    row_members,
    to_csv,
)
from placebench.report import Report

__all__ = ["GROUP_COLUMNS", "INTERVAL_SUFFIXES", "Cell", "Column", "Detail", "Group", "Row", "build_groups",
           "csv_cells"]

#: the columns that describe a comparable group, shown above its table when one value fits all its rows
GROUP_COLUMNS: tuple[str, ...] = ("group", "dataset", "fingerprint", "ground_truth", "protocol")
#: ``X_ci95_low`` / ``X_ci95_high`` beside a column ``X``: its 95% interval, shown in ``X``'s cell
INTERVAL_SUFFIXES: tuple[str, str] = ("_ci95_low", "_ci95_high")
FLOAT_FORMAT = ".3f"
_BOOLEAN_TEXT = {"True": "yes", "False": "no"}
UNDEFINED = "-"


@dataclass(frozen=True)
class Column:
    """A table column: its DataFrame name, whether it sorts as numbers, the direction of its first sort
    (best first: :func:`placebench.leaderboard.default_ascending`), a description for its header's tooltip,
    and the names of its interval columns when it has them."""

    name: str
    numeric: bool
    first_ascending: bool
    description: str = ""
    interval: tuple[str, str] | None = None
    boolean: bool = False


@dataclass(frozen=True)
class Cell:
    """One cell: ``text`` as shown, ``value`` the CSV's text of the cell (``""`` when undefined), and for
    an interval column ``low``/``high`` the CSV's text of its bounds; ``reason`` why it is undefined."""

    text: str
    value: str
    low: str | None = None
    high: str | None = None
    reason: str = ""

    @property
    def undefined(self) -> bool:
        return self.value == ""


@dataclass(frozen=True)
class Detail:
    """A line of a row's details: a label and its text, ``pre`` for multi-line JSON shown as written,
    or a small table (``rows``: header first)."""

    label: str
    text: str = ""
    pre: bool = False
    rows: tuple[tuple[str, ...], ...] = ()


@dataclass(frozen=True)
class Row:
    """One leaderboard row: its cells (in :attr:`Group.columns` order) and its details."""

    cells: tuple[Cell, ...]
    details: tuple[Detail, ...]
    label: str


@dataclass(frozen=True)
class Group:
    """One comparable group: its name, the values of :data:`GROUP_COLUMNS`, its columns and rows (in the
    table's order, ranked by ``sort``), the direction of that ranking, the run directories of its rows, and
    the column whose cells head their rows (``<th scope="row">``)."""

    id: str
    name: str
    key: tuple[tuple[str, str], ...]
    columns: tuple[Column, ...]
    rows: tuple[Row, ...]
    sort: str
    ascending: bool
    runs: tuple[str, ...] = field(default=())
    row_header: str = "localizer"


def csv_cells(table: pd.DataFrame) -> list[list[str]]:
    """The table's CSV (:func:`placebench.leaderboard.to_csv`, what ``placebench leaderboard --format csv``
    prints: text cells :func:`~placebench.display.printable`), header first, as lists of cell strings."""
    return list(csv.reader(io.StringIO(to_csv(table))))


def _number_text(value: str) -> str:
    if value == "":
        return UNDEFINED
    number = float(value)
    if math.isnan(number):
        return UNDEFINED
    return value if number.is_integer() and "." not in value and "e" not in value.lower() else \
        format(number, FLOAT_FORMAT)


def _interval_text(value: str, low: str, high: str) -> str:
    """``mean [low, high]`` as the markdown table prints it (:func:`placebench.leaderboard.format_interval`:
    ``0.838 [0.77, 0.90]``); the mean alone when a bound is undefined, ``-`` when the mean is."""
    def number(text: str) -> float:
        return math.nan if text == "" else float(text)

    return format_interval(number(value), number(low), number(high), floatfmt=FLOAT_FORMAT)


def _columns(table: pd.DataFrame) -> list[Column]:
    names = [str(c) for c in table.columns]
    bounds = {f"{n}{s}" for n in names for s in INTERVAL_SUFFIXES
              if all(f"{n}{t}" in names for t in INTERVAL_SUFFIXES)}
    out = []
    for name in names:
        if name == "group" or name in bounds:
            continue
        dtype = table[name].dtype
        numeric = pd.api.types.is_numeric_dtype(dtype) and not pd.api.types.is_bool_dtype(dtype)
        low, high = (f"{name}{s}" for s in INTERVAL_SUFFIXES)
        metric = M.METRICS.get(name)
        description = metric.description if metric else _DESCRIPTIONS.get(name, "")
        out.append(Column(name=name, numeric=numeric, first_ascending=default_ascending(name),
                          description=description, interval=(low, high) if low in bounds else None,
                          boolean=pd.api.types.is_bool_dtype(dtype)))
    return out


_DESCRIPTIONS = {
    "rank": "position within the group by the sorted column",
    "localizer": "the localizer's registered name",
    "n_queries": "queries scored",
    "run": "the report's directory",
    "note": "what differs from the dataset's other groups; duplicates; undefined metrics",
    **{name: f"{part} latency, {q} (ms)" for name, (part, q) in LATENCY_COLUMNS.items()},
}


def _json(value: Any) -> str:
    return json.dumps(value, indent=2, sort_keys=True, ensure_ascii=False, default=str)


def _mapping(value: Any) -> Mapping[str, Any]:
    """``value`` when it is a JSON object, else ``{}`` (metadata is any JSON; the page never fails on it)."""
    return value if isinstance(value, Mapping) else {}


def _latency_rows(timings: Mapping[str, Any]) -> tuple[tuple[str, ...], ...]:
    """The step and its parts (``timings.step_latency_ms``, ``timings.steps_ms.<part>``): a header row, then
    one row per part with p50, p90, p99 and mean (ms); empty when none is recorded."""
    steps = _mapping(timings.get("steps_ms"))
    parts = [("step", timings.get("step_latency_ms"))]
    parts += [(p, steps.get(p)) for p in LATENCY_PARTS]
    parts += [(str(p), v) for p, v in steps.items() if p not in LATENCY_PARTS]
    stats = ("p50", "p90", "p99", "mean")
    rows = [(p, *(_ms(v.get(s)) for s in stats)) for p, v in parts if isinstance(v, Mapping) and v]
    return (("part", *stats), *rows) if rows else ()


def _ms(value: Any) -> str:
    """A latency from a report's metadata as shown: a number to :data:`FLOAT_FORMAT`, absent as ``-``, and
    anything else (hand-edited metadata) as it was written, never dropped."""
    if value is None:
        return UNDEFINED
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return format(float(value), FLOAT_FORMAT)
    return str(value)


def _details(run: str, report: Report | None) -> tuple[Detail, ...]:
    folder = Path(run).name
    if report is None:
        return (Detail("report folder", folder), Detail("run", run),
                Detail("report", "no single report: this row does not name one loaded run directory"))
    md = report.metadata
    loc = _mapping(md.get("localizer"))
    machine = md.get("machine") or {}
    out = [Detail("report folder", folder), Detail("run", run),
           Detail("localizer", " ".join(str(x) for x in (loc.get("name", report.localizer),
                                                         f"(class {loc['class']})" if loc.get("class") else "",
                                                         f"version {loc['version']}" if loc.get("version") else "")
                                        if x)),
           Detail("localizer configuration", _json({k: loc[k] for k in ("config", "args") if k in loc}), pre=True),
           Detail("environment", _json(md.get("env") or {}), pre=True),
           Detail("protocol", _json(md.get("protocol") or {}), pre=True),
           Detail("placebench version", str(md.get("placebench_version", UNDEFINED))),
           Detail("machine", _json(machine), pre=True) if machine else Detail("machine", "not recorded")]
    timings = md.get("timings")
    latency = _latency_rows(_mapping(timings))
    out.append(Detail("latency (ms)", rows=latency) if latency else Detail("latency (ms)", "not recorded"))
    other = {k: v for k, v in _mapping(timings).items() if k not in ("step_latency_ms", "steps_ms")} \
        if isinstance(timings, Mapping) else timings
    if other:  # build time, throughput, wall time; or timings not in the usual form, shown as written
        out.append(Detail("timings", _json(other), pre=True))
    if report.undefined:
        out.append(Detail("undefined metrics", "\n".join(f"{k}: {v}" for k, v in sorted(report.undefined.items())),
                          pre=True))
    if not report.complete:
        out.append(Detail("incomplete", _json(md.get("incomplete") or {}), pre=True))
    return tuple(out)


def build_groups(table: pd.DataFrame, runs: Sequence[tuple[Path | str, Report]], *, sort: str,
                 ascending: bool | None = None) -> list[Group]:
    """The page's groups from a :func:`placebench.leaderboard.build_table` DataFrame and the
    ``(directory, Report)`` pairs it was built from; ``sort``/``ascending`` are those it was built with.

    Of :data:`GROUP_COLUMNS`, those with one value in all of a group's rows are stated above its table; one
    whose values differ within the group (a fingerprint per route, ``"3 routes"`` for a row averaging three)
    stays a column of that group's table.
    """
    header, *body = csv_cells(table)
    if len(body) != len(table):  # a cell holding a line break still parses as one record; anything else is a bug
        raise AssertionError(f"the table's CSV has {len(body)} records for {len(table)} rows")
    index = {name: i for i, name in enumerate(header)}
    all_columns = _columns(table)
    by_dir = {str(d): r for d, r in runs}
    if ascending is None:
        ascending = default_ascending(sort)
    groups: dict[str, list[tuple[int, list[str]]]] = {}
    for i, record in enumerate(body):
        groups.setdefault(record[index["group"]], []).append((i, record))
    out = []
    for k, (name, members) in enumerate(groups.items()):
        first = members[0][1]
        constant = {c for c in GROUP_COLUMNS if c in index and len({r[index[c]] for _, r in members}) == 1}
        columns = [c for c in all_columns if c.name not in constant]
        names = [c.name for c in columns]
        row_header = "localizer" if "localizer" in names else (names[0] if names else "")
        rows = []
        for i, record in members:
            run = record[index["run"]] if "run" in index else ""
            member_runs = row_members(table, run) if run else []
            reports = [by_dir[m] for m in member_runs if m in by_dir]
            report = reports[0] if len(reports) == 1 else None  # one report: its undefined reasons apply
            cells = []
            for col in columns:
                value = record[index[col.name]]
                reason = report.undefined.get(col.name, "") if report is not None and value == "" else ""
                if col.interval is not None:
                    low, high = (record[index[b]] for b in col.interval)
                    cells.append(Cell(text=_interval_text(value, low, high), value=value, low=low, high=high,
                                      reason=reason))
                elif col.numeric:
                    cells.append(Cell(text=_number_text(value), value=value, reason=reason))
                elif col.boolean:  # as the markdown table prints it; the CSV's True / False stays the value
                    cells.append(Cell(text=_BOOLEAN_TEXT.get(value, value), value=value))
                else:
                    cells.append(Cell(text=value, value=value))
            label = str(table.iloc[i]["localizer"]) if "localizer" in table.columns else run
            details = _details(run, reports[0] if reports else None)
            if len(member_runs) > 1:
                details = (Detail("runs in this row", "\n".join(member_runs), pre=True),
                           *(d for d in details if d.label != "run"))
            rows.append(Row(cells=tuple(cells), details=details, label=label))
        key = tuple((c, first[index[c]]) for c in GROUP_COLUMNS if c in constant and c != "group")
        out.append(Group(id=f"group-{k + 1}", name=name, key=key, columns=tuple(columns), rows=tuple(rows),
                         sort=sort, ascending=bool(ascending),
                         runs=tuple(record[index["run"]] for _, record in members) if "run" in index else (),
                         row_header=row_header))
    return out
