"""The three files of a saved :class:`~placebench.report.Report` (the layout: :mod:`placebench.report`): their
names and format versions, their JSON encoding, and every check a load makes on their bytes before a report is
built from them: the summary's fields, each file's size and SHA-256, the per-query CSV table cell by cell, and
the metadata's completeness. Each failure is a :class:`~placebench.errors.ReportError` naming the file and
field."""

from __future__ import annotations

import hashlib
import io
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from placebench import metrics as M
from placebench.errors import ReportError
from placebench.report_records import COLUMNS, RECORD_KEYS, coerce
from placebench.report_schema import parse_json

__all__ = ["FORMAT", "FORMAT_VERSION", "MAX_SUMMARY_BYTES", "METADATA_FILE", "NEW_IN_VERSION_2", "NO_CANDIDATES",
           "QUERIES_FILE", "READABLE_VERSIONS", "REPORT_FILES", "SUMMARY_FILE", "check_completeness", "check_files",
           "dumps", "jsonable", "read_queries", "sha256", "size_limit", "summary_fields"]

FORMAT = "placebench-report"
FORMAT_VERSION = 2
#: the format versions :meth:`Report.load` reads (see the module docstring)
READABLE_VERSIONS = (1, 2)
#: metrics format 1 did not store (a format-1 ``summary.json`` is checked without them)
NEW_IN_VERSION_2 = frozenset({*(f"operating_{k}" for k in M.OPERATING_NAMES), "n_candidates", "n_no_guess"})
#: why a format-1 report has no candidates (:attr:`Report.lacks`)
NO_CANDIDATES = ("written in report format 1, which has no candidate column: its abstentions name no candidate "
                  "(their best guess was not recorded), so its PR curve covers only the answered queries")
SUMMARY_FILE, QUERIES_FILE, METADATA_FILE = "summary.json", "queries.csv", "metadata.json"


def jsonable(value: Any, where: str) -> Any:
    """A JSON-safe deep copy: numpy scalars/arrays -> Python, tuples -> lists, non-finite floats -> None."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [jsonable(v, f"{where}[{i}]") for i, v in enumerate(list(value))]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Path):
        return str(value)
    raise ReportError(f"metadata field {where} = {value!r} ({type(value).__name__}) is not JSON-serialisable; "
                      "expected numbers, strings, lists or dicts")


def dumps(obj: Any) -> bytes:
    """``obj`` as the report's JSON files hold it: indented, sorted keys, no NaN, a final newline."""
    return (json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n").encode("utf-8")


def sha256(data: bytes) -> str:
    """The hex SHA-256 ``summary.json`` records for a file's bytes."""
    return hashlib.sha256(data).hexdigest()


def check_completeness(md: Mapping[str, Any], where: Any) -> None:
    """``complete``, when present, is a boolean; a ``false`` one comes with an ``incomplete`` object."""
    if "complete" not in md:
        return
    if not isinstance(md["complete"], bool):
        raise ReportError(f"{where}: field 'complete' = {md['complete']!r}; expected true or false")
    if md["complete"] is False and not isinstance(md.get("incomplete"), dict):
        raise ReportError(f"{where}: field 'complete' is false but field 'incomplete' = "
                          f"{md.get('incomplete')!r}; expected an object saying why the run stopped")


REPORT_FILES = (QUERIES_FILE, METADATA_FILE, SUMMARY_FILE)  # writing order: summary.json commits the set


def _read_json(path: Path, data: bytes | None) -> dict[str, Any]:
    if data is None:
        raise ReportError(f"{path}: not found; expected a report directory written by Report.save")
    obj = parse_json(data, str(path))
    if not isinstance(obj, dict):
        raise ReportError(f"{path}: expected a JSON object at the top level, got {type(obj).__name__}")
    return obj


#: the largest ``summary.json`` read (the runner writes a few kilobytes)
MAX_SUMMARY_BYTES = 16 << 20


def size_limit(name: str, read: Mapping[str, bytes | None]) -> int:
    """How many bytes of ``name`` a load reads: ``summary.json`` up to :data:`MAX_SUMMARY_BYTES`; the others
    up to the size ``summary.json`` records for them (``files.<name>.bytes``), so a file that is larger, or a
    link to an endless one, is never read whole (its hash then fails to match); 0 when it records none."""
    if name == SUMMARY_FILE:
        return MAX_SUMMARY_BYTES
    try:
        size = json.loads(read.get(SUMMARY_FILE) or b"")["files"][name]["bytes"]
    except (ValueError, TypeError, KeyError, IndexError, RecursionError):
        return 0
    return size if type(size) is int and size >= 0 else 0


def summary_fields(d: Path, raw: Mapping[str, bytes | None]) -> dict[str, Any]:
    """``summary.json``'s fields, type-checked, from its bytes in ``raw``."""
    path = d / SUMMARY_FILE
    summary = _read_json(path, raw[SUMMARY_FILE])
    _field(summary, "format", str, path, lambda v: v == FORMAT, f"{FORMAT!r}")
    readable = " or ".join(map(str, READABLE_VERSIONS))
    version = _field(summary, "format_version", int, path, lambda v: v in READABLE_VERSIONS,
                     f"{readable} (this placebench reads formats {readable})")
    lacks = summary.get("lacks", {}) if version >= 2 else {"candidate": NO_CANDIDATES}
    if not isinstance(lacks, dict):
        raise ReportError(f"{path}: field 'lacks' = {lacks!r}; expected an object")
    return {
        "format_version": version,
        "candidates_recorded": "candidate" not in lacks,
        "curve_complete": summary.get("curve_complete"),
        "n_db": _field(summary, "n_db", int, path, lambda v: v > 0, "a positive integer"),
        "tolerance": _field(summary, "tolerance", (int, type(None)), path, lambda v: v is None or v >= 0,
                            "a non-negative integer or null"),
        "n_rows": _field(summary, "n_rows", int, path, lambda v: v >= 0, "a non-negative integer"),
        "metrics": _field(summary, "metrics", dict, path, lambda v: True, "an object"),
        "files": _field(summary, "files", dict, path, lambda v: True, "an object"),
    }


def check_files(d: Path, raw: Mapping[str, bytes | None]) -> ReportError | None:
    """``None`` when ``raw`` is one complete report (``summary.json`` valid and naming the others' bytes)."""
    try:
        files = summary_fields(d, raw)["files"]
    except ReportError as exc:
        return exc
    for name in (QUERIES_FILE, METADATA_FILE):
        data = raw[name]
        if data is None:
            return ReportError(f"{d / name}: missing (summary.json names it); the report directory is incomplete")
        entry = files.get(name) if isinstance(files.get(name), dict) else {}
        size = entry.get("bytes")
        if type(size) is not int or size < 0:
            return ReportError(f"{d / SUMMARY_FILE}: field files.{name}.bytes = {size!r}; expected the size of "
                               f"{name} in bytes")
        if len(data) > size:
            return ReportError(f"{d / name}: larger than the {size} bytes {SUMMARY_FILE} records for it (file "
                               f"edited or replaced, or a link to another file); only that much was read")
        if entry.get("sha256") != sha256(data):
            return ReportError(f"{d / name}: its SHA-256 does not match field files.{name}.sha256 in "
                               f"{d / SUMMARY_FILE} (file edited, or written by another save)")
    return None


def _field(obj: Mapping[str, Any], key: str, types: Any, path: Path, ok: Any, expected: str) -> Any:
    if key not in obj:
        raise ReportError(f"{path}: field {key!r} is missing; expected {expected}")
    value = obj[key]
    bad_type = isinstance(value, bool) or not isinstance(value, types)
    if bad_type or not ok(value):
        raise ReportError(f"{path}: field {key!r} = {value!r}; expected {expected}")
    return value


def read_queries(path: Path, data: bytes, version: int = FORMAT_VERSION) -> pd.DataFrame:
    """The per-query table parsed from ``data`` (the bytes of ``path`` that were hashed); format 1 has no
    ``candidate`` column (every row then names none)."""
    try:
        table = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ReportError(f"{path}: not a readable CSV table ({exc})") from None
    columns = [c for c in COLUMNS if version >= 2 or c != "candidate"]
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise ReportError(f"{path}: column(s) {missing} missing")
    out: dict[str, Any] = {}
    for col in columns[:-1]:
        kind = RECORD_KEYS[col][1]
        cells = table[col].tolist()
        try:  # fast path: the whole column at once
            if kind == "int":
                out[col] = np.array(cells, dtype=np.int64)
            elif kind == "float":
                out[col] = np.array(cells, dtype=np.float64)
            else:
                parsed = json.loads("[" + ",".join(cells) + "]")
                if len(parsed) != len(cells) or not all(type(v) is list for v in parsed):
                    raise ValueError
                out[col] = [coerce(v, kind, f"{path}: column {col!r}") for v in parsed]
            continue
        except (ValueError, TypeError, OverflowError, json.JSONDecodeError, ReportError):
            pass
        for row, cell in enumerate(cells):  # slow path: find and name the bad cell
            where = f"{path}: row {row + 1} column {col!r}"
            if kind == "int":
                try:
                    int(cell)
                except ValueError:
                    raise ReportError(f"{where} = {cell!r}; expected an integer") from None
                continue
            if kind == "float":
                try:
                    float(cell)
                except ValueError:
                    raise ReportError(f"{where} = {cell!r}; expected a number") from None
                continue
            try:
                value = json.loads(cell)
            except json.JSONDecodeError:
                raise ReportError(f"{where} = {cell!r}; expected a JSON array") from None
            if not isinstance(value, list):
                raise ReportError(f"{where} = {cell!r}; expected a JSON array")
            coerce(value, kind, where)
        raise ReportError(f"{path}: column {col!r} cannot be read")  # pragma: no cover - defensive
    return pd.DataFrame(out)
