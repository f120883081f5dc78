"""The per-query records of a :class:`~placebench.report.Report`: the keys a record has and of which kind, their
defaults, and the coercion that checks every value (a :class:`~placebench.errors.ReportError` naming the field
and what was expected otherwise), for records handed in by a runner and for cells read back from a file."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from placebench.errors import ReportError

__all__ = ["ABSENT_CENTRE", "COLUMNS", "LIST_COLUMNS", "NO_CANDIDATE", "RECORD_KEYS", "coerce", "default_value",
           "int64"]

#: record key -> (required, kind); kinds: int, float, list (of ints), labels (ints or names)
RECORD_KEYS: dict[str, tuple[bool, str]] = {
    "episode": (True, "int"),
    "query": (True, "int"),
    "answer": (True, "int"),
    "candidate": (False, "int"),
    "confidence": (True, "float"),
    "positives": (True, "list"),
    "ranking": (False, "list"),
    "scenes": (False, "labels"),
    "scene_labels": (False, "labels"),
    "step": (False, "int"),
    "centre": (False, "int"),
    "latency_s": (False, "float"),
}
#: column order of the per-query table (``outcome`` is derived)
COLUMNS = ("episode", "step", "query", "answer", "candidate", "confidence", "ranking", "scenes", "positives",
           "scene_labels", "centre", "latency_s", "outcome")
LIST_COLUMNS = ("ranking", "scenes", "positives", "scene_labels")
ABSENT_CENTRE = -1
NO_CANDIDATE = -1


def default_value(key: str, rec: Mapping[str, Any], steps: Mapping[int, int]) -> Any:
    """The value of an optional key a record leaves out (``steps``: each episode's next step number)."""
    kind = RECORD_KEYS[key][1]
    if key == "step":
        return steps.get(int(rec.get("episode", 0)), 0)
    if key == "centre":
        return ABSENT_CENTRE
    if key == "candidate":
        return NO_CANDIDATE
    if kind == "float":
        return math.nan
    return ()


INT64_MIN, INT64_MAX = -(2 ** 63), 2 ** 63 - 1


def int64(value: int) -> int:
    """``value`` if an ``int64`` holds it, else ``OverflowError``: checked before any cast, so ``2**64 - 1``
    (a ``uint64`` index) is refused by its own value instead of wrapping to ``-1`` (padding)."""
    if not INT64_MIN <= value <= INT64_MAX:
        raise OverflowError(value)
    return value


def coerce(value: Any, kind: str, where: str) -> Any:
    """``value`` as a record of ``kind`` stores it (int, float, a tuple of int64 indices, or of labels), or a
    :class:`~placebench.errors.ReportError` naming ``where`` and what was expected."""
    # fast paths for the common, already-clean types (the general path below validates everything)
    t = type(value)
    if kind == "int" and t is int and INT64_MIN <= value <= INT64_MAX:
        return value
    if kind == "float" and t is float:
        return value
    if kind == "list" and (t is list or t is tuple):
        arr = np.asarray(value)
        if arr.ndim == 1 and arr.dtype.kind == "i":  # a signed dtype numpy chose: every entry fits int64
            return tuple(arr.tolist())
    try:
        if kind == "int":
            if isinstance(value, (bool, np.bool_)) or int(value) != value:
                raise ValueError
            return int64(int(value))
        if kind == "float":
            return float(value)
        items = list(np.asarray(value).ravel().tolist() if isinstance(value, np.ndarray) else value)
        if isinstance(value, (str, bytes)):
            raise ValueError
        if kind == "list":
            if any(isinstance(v, (bool, str)) or int(v) != v for v in items):
                raise ValueError
            return tuple(int64(int(v)) for v in items)
        out = []
        for v in items:
            if isinstance(v, str):
                out.append(v)
            elif isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)):
                out.append(int64(int(v)))
            else:
                raise ValueError
        return tuple(out)
    except (TypeError, ValueError, OverflowError):
        expected = {"int": "a 64-bit integer", "float": "a number", "list": "a list of 64-bit integer indices",
                    "labels": "a list of class indices or class names"}[kind]
        raise ReportError(f"{where} = {value!r}; expected {expected}") from None
