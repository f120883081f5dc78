"""The shape of a report's JSON: the types of the metadata fields placebench reads, and a nesting limit.

A report may come from someone else. Every field that the report, the leaderboard or the plots read is
checked here once, when the report is built or loaded, so a string where a number belongs or a list where
a table belongs is a :class:`~placebench.errors.ReportError` naming the file and the field, never a crash
later in code that trusted it. Fields placebench does not read (a localizer's ``config``, ``machine``) may
hold any JSON. Nesting deeper than :data:`MAX_DEPTH` is refused before any recursive code walks it.

:data:`METADATA_FIELDS` is the schema, as data: a dotted path (``*`` = every key of an object, ``[]`` = every
item of a list) and the JSON types allowed there. A field that is absent is not checked (all are optional).
"""

from __future__ import annotations

import json
from typing import Any

from placebench.errors import ReportError

__all__ = ["MAX_DEPTH", "METADATA_FIELDS", "check_depth", "check_metadata", "parse_json"]

#: deepest nesting of objects and lists a report's JSON may have (the runner writes about 5 levels)
MAX_DEPTH = 64

_NUMBER = (int, float)
_NULL = (type(None),)

#: dotted path -> the Python types (of the parsed JSON) allowed there; ``bool`` is allowed only where listed
METADATA_FIELDS: dict[str, tuple[type, ...]] = {
    "placebench_version": (str,),
    "env": (dict,),
    "env.id": (str, *_NULL),
    "env.kwargs": (dict,),
    "env.kwargs.protocol": (str, dict, *_NULL),
    "dataset": (dict,),
    "dataset.name": (str,),
    "dataset.fingerprint": (str, *_NULL),
    "localizer": (dict,),
    "localizer.name": (str,),
    "localizer.version": (str, int, *_NULL),
    "localizer.config": (dict,),
    "localizer.args": (dict,),
    "ground_truth": (dict,),
    "ground_truth.rule": (str, *_NULL),
    "ground_truth.tolerance": (int, *_NULL),
    "protocol": (dict, str, *_NULL),
    "protocol.name": (str,),
    "protocol.episode_length": (int, *_NULL),
    "timings": (dict,),
    "timings.build_s": (*_NUMBER, *_NULL),
    "timings.images_per_s": (*_NUMBER, *_NULL),
    "timings.step_latency_ms": (dict,),
    "timings.step_latency_ms.*": (*_NUMBER, *_NULL),
    "timings.steps_ms": (dict,),
    "timings.steps_ms.*": (dict,),
    "timings.steps_ms.*.*": (*_NUMBER, *_NULL),
    "scene_classes": (list,),
    "scene_classes[]": (str,),
    "complete": (bool,),
    "incomplete": (dict,),
    "incomplete.reason": (str,),
    "incomplete.phase": (str, *_NULL),
    "incomplete.error": (str, *_NULL),
    "incomplete.episode": (int, *_NULL),
    "incomplete.frame": (int, *_NULL),
    "incomplete.frames_scored": (int, *_NULL),
    "sweep": (dict,),
    "sweep.cell": (str,),
}

_TYPE_NAMES = {dict: "an object", list: "a list", str: "a string", int: "an integer", float: "a number",
               bool: "true or false", type(None): "null"}


def check_depth(value: Any, where: str) -> None:
    """:class:`ReportError` when ``value`` nests objects/lists deeper than :data:`MAX_DEPTH` (walked without
    recursion, so any depth is measured safely)."""
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        if isinstance(item, dict):
            children: Any = item.values()
        elif isinstance(item, (list, tuple)):
            children = item
        else:
            continue
        if depth >= MAX_DEPTH:
            raise ReportError(f"{where}: nested deeper than {MAX_DEPTH} levels; a report's JSON is a few levels "
                              f"deep (hand-made or damaged file?)")
        stack.extend((child, depth + 1) for child in children)


def parse_json(data: bytes, where: str) -> Any:
    """``json.loads(data)`` with every failure (invalid JSON, bad UTF-8, nesting that exhausts the parser's
    recursion, nesting deeper than :data:`MAX_DEPTH`) a :class:`ReportError` naming ``where``."""
    try:
        obj = json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ReportError(f"{where}: not valid JSON (truncated or hand-edited?): {exc}") from None
    except RecursionError:
        raise ReportError(f"{where}: nested deeper than {MAX_DEPTH} levels; a report's JSON is a few levels "
                          f"deep (hand-made or damaged file?)") from None
    check_depth(obj, where)
    return obj


def _allowed(value: Any, types: tuple[type, ...]) -> bool:
    if isinstance(value, bool):
        return bool in types
    return isinstance(value, types)


def _expected(types: tuple[type, ...]) -> str:
    names = [_TYPE_NAMES.get(t, t.__name__) for t in types if not (t is float and int in types)]
    names = ["a number" if n == "an integer" and float in types else n for n in names]
    return " or ".join(dict.fromkeys(names))


def _values_at(obj: Any, parts: list[str], prefix: str) -> list[tuple[str, Any]]:
    """Every ``(dotted path, value)`` that ``parts`` (keys, ``*``, ``name[]``) reaches in ``obj``."""
    found = [(prefix, obj)]
    for part in parts:
        step: list[tuple[str, Any]] = []
        items = part.endswith("[]")
        key = part[:-2] if items else part
        for path, value in found:
            if not isinstance(value, dict):
                continue
            keys = list(value) if key == "*" else [key] if key in value else []
            for k in keys:
                child, child_path = value[k], f"{path}.{k}" if path else str(k)
                if items:
                    if isinstance(child, list):
                        step.extend((f"{child_path}[{i}]", v) for i, v in enumerate(child))
                else:
                    step.append((child_path, child))
        found = step
    return found


def check_metadata(metadata: Any, where: str) -> None:
    """:class:`ReportError` naming ``where`` and the field when ``metadata`` is not an object, nests too
    deep, or holds a field of :data:`METADATA_FIELDS` of another type."""
    if not isinstance(metadata, dict):
        raise ReportError(f"{where}: expected a JSON object at the top level, got {type(metadata).__name__}")
    check_depth(metadata, where)
    for pattern, types in METADATA_FIELDS.items():
        for path, value in _values_at(metadata, pattern.split("."), ""):
            if not _allowed(value, types):
                raise ReportError(f"{where}: field {path!r} = {value!r:.80}; expected {_expected(types)}")
