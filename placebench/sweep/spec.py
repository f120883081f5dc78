"""The sweep spec: a TOML file whose ``[fixed]`` values and ``[axes]`` alternatives define a grid of cells.

::

    [fixed]                                  # one value each, applied to every cell
    env = "placebench/Synthetic-v0"
    env_args = { num_frames = 40, image_size = [32, 32] }
    [axes]                                   # lists of alternatives; the cells are their cartesian product
    localizer = ["random", "pixel-nn"]
    "env_args.preset" = ["easy", "hard"]     # a dotted key addresses one field of args / env_args
    "env_args.seed" = [0, 1]                 # the synthetic route: two routes, two samples
    [output]                                 # optional: what the sweep writes besides the reports
    html = true                              # also the leaderboard web site, DIR/site/ (default false)

The keys are those of :data:`KEYS` (one ``placebench run`` each): ``localizer`` (a registered name, or
``module:attribute`` for a Localizer subclass or declared factory not registered as an entry point),
``args`` (the localizer's keyword arguments), ``env`` (a Gymnasium id), ``env_args`` (its keyword
arguments, ``seed`` among them: the synthetic route, ``placebench run --env-arg seed=N``), ``protocol``,
``episodes`` and ``reset_seed`` (the seed of the first reset, ``placebench run --reset-seed``: where
``random-starts`` episodes begin; it changes nothing under ``full``). ``seed`` is the deprecated spelling
of ``reset_seed`` (accepted with a ``FutureWarning``; it never chose the route, so cells that differ only by
it are twins under ``full``).

Everything is checked by :func:`parse_spec` before any cell runs: an unknown table or key, a value of the
wrong type, an empty axis, a field given twice; :func:`check_cells` then checks that every localizer and
environment exists and accepts its arguments. The ``[output]`` keys are those of :data:`OUTPUT_KEYS`.
Errors are :class:`SweepSpecError` naming the file, the key and the value.
"""

from __future__ import annotations

import itertools
import math
import sys
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from placebench.errors import PlacebenchError
from placebench.sweep.cells import Cell

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = ["DEFAULTS", "KEYS", "OUTPUT_KEYS", "SweepSpec", "SweepSpecError", "check_cells", "load_spec", "parse_spec"]


class SweepSpecError(PlacebenchError, ValueError):
    """A sweep spec is malformed (unknown key, wrong type, empty axis) or names a localizer/env that does not
    exist; raised before any cell runs."""


#: spec key -> (expected Python type(s), description for messages)
KEYS: dict[str, tuple[tuple[type, ...], str]] = {
    "localizer": ((str,), "a localizer name or module:attribute"),
    "args": ((dict,), "a table of localizer keyword arguments"),
    "env": ((str,), "a Gymnasium environment id"),
    "env_args": ((dict,), "a table of environment keyword arguments"),
    "protocol": ((str,), "a protocol name"),
    "episodes": ((int,), "an integer >= 1"),
    "reset_seed": ((int,), "an integer >= 0"),
}
#: deprecated spellings of spec keys -> the key they mean (a FutureWarning says so)
DEPRECATED_KEYS: dict[str, str] = {"seed": "reset_seed"}
#: the keys whose fields a dotted axis key ("env_args.preset") may address
TABLE_KEYS = ("args", "env_args")
#: values of keys a spec leaves out (those of ``placebench run``)
DEFAULTS: dict[str, Any] = {"args": {}, "env": "placebench/Synthetic-v0", "env_args": {}, "protocol": "full",
                            "episodes": 1, "reset_seed": 0}
#: ``[output]`` key -> (expected type, description): what the sweep writes besides reports and leaderboard
OUTPUT_KEYS: dict[str, tuple[type, str]] = {
    "html": (bool, "true or false: also write the leaderboard web site into DIR/site/ "
                   "(placebench leaderboard --html)"),
}
_TABLES = ("fixed", "axes", "output")


@dataclass(frozen=True)
class SweepSpec:
    """A parsed spec: where it came from and its cells, in grid order (the last axis varies fastest);
    ``html``: ``[output] html = true``, the sweep also writes the leaderboard site ``DIR/site/``."""

    path: str
    fixed: dict[str, Any]
    axes: dict[str, list[Any]]
    cells: tuple[Cell, ...]
    html: bool = False


def load_spec(path: str | Path) -> SweepSpec:
    """Read and parse a spec file; :class:`SweepSpecError` names the file when it is absent or not TOML."""
    p = Path(path)
    if not p.is_file():
        raise SweepSpecError(f"{p}: no such sweep spec file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SweepSpecError(f"{p}: not valid TOML ({exc})") from None
    return parse_spec(data, source=str(p))


def _json_value(value: Any, where: str) -> Any:
    """A TOML value as plain JSON data (TOML dates/times have no JSON form: refused)."""
    if isinstance(value, Mapping):
        return {str(k): _json_value(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, list):
        return [_json_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, float) and not math.isfinite(value):
        raise SweepSpecError(f"{where} = {value!r}: non-finite numbers cannot be recorded in a report")
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise SweepSpecError(f"{where} = {value!r} ({type(value).__name__}): expected a number, string, boolean, "
                         "array or table")


def _check_value(key: str, value: Any, where: str) -> Any:
    types, expected = KEYS[key]
    if isinstance(value, bool) or not isinstance(value, types):
        raise SweepSpecError(f"{where} = {value!r} ({type(value).__name__}): expected {expected}")
    if (key == "episodes" and value < 1) or (key == "reset_seed" and value < 0):
        raise SweepSpecError(f"{where} = {value!r}: expected {expected}")
    if key in ("localizer", "env", "protocol") and not value.strip():
        raise SweepSpecError(f"{where} is empty: expected {expected}")
    if key in TABLE_KEYS:
        for field in value:
            if not str(field).isidentifier():
                raise SweepSpecError(f"{where}.{field}: a keyword argument name must be a Python identifier")
    return _json_value(value, where)


def _split_key(key: str, where: str) -> tuple[str, str | None]:
    head, dot, field = key.partition(".")
    if head in DEPRECATED_KEYS:
        new = DEPRECATED_KEYS[head]
        warnings.warn(f"{where}: the spec key {head!r} is deprecated: it is the seed of the first reset, spelled "
                      f"{new!r} now (it never chose the synthetic route: vary \"env_args.seed\" for that)",
                      FutureWarning, stacklevel=3)
        head = new
    if head not in KEYS:
        raise SweepSpecError(f"{where}: unknown key {head!r}; known: {', '.join(KEYS)}")
    if not dot:
        return head, None
    if head not in TABLE_KEYS:
        raise SweepSpecError(f"{where}: a dotted key addresses a field of {' or '.join(TABLE_KEYS)}, not of {head!r}")
    if not field.isidentifier():
        raise SweepSpecError(f"{where}: field {field!r} must be a Python identifier (one level: 'env_args.preset')")
    return head, field


def parse_spec(data: Mapping[str, Any], *, source: str = "<spec>") -> SweepSpec:
    """The cells of a spec given as parsed TOML data (see the module docstring for the format)."""
    for table in data:
        if table not in _TABLES:
            raise SweepSpecError(f"{source}: unknown table [{table}]; a spec has [fixed], [axes] and [output]")
    fixed_raw, axes_raw, output_raw = data.get("fixed", {}), data.get("axes", {}), data.get("output", {})
    for name, table in (("fixed", fixed_raw), ("axes", axes_raw), ("output", output_raw)):
        if not isinstance(table, Mapping):
            raise SweepSpecError(f"{source}: [{name}] must be a table, got {type(table).__name__}")
    fixed: dict[str, Any] = {}
    for key, value in fixed_raw.items():
        where = f"{source}: fixed.{key}"
        head, field = _split_key(key, where)
        if field is not None:
            raise SweepSpecError(f"{where}: in [fixed] give the whole table ({head} = {{ {field} = ... }})")
        if head in fixed:
            raise SweepSpecError(f"{where}: {head!r} is given twice (seed is the deprecated spelling of reset_seed)")
        fixed[head] = _check_value(head, value, where)
    axes: dict[str, list[Any]] = {}
    split: dict[str, tuple[str, str | None]] = {}
    for key, values in axes_raw.items():
        where = f"{source}: axes.{key}"
        head, field = split[key] = _split_key(key, where)
        if not isinstance(values, list) or not values:
            raise SweepSpecError(f"{where} = {values!r}: an axis is a non-empty array of alternatives")
        if field is None and head in fixed:
            raise SweepSpecError(f"{where}: {head!r} is also in [fixed]; give it in one place")
        if field is None and sum(1 for h, f in split.values() if (h, f) == (head, None)) > 1:
            raise SweepSpecError(f"{where}: {head!r} is given twice (seed is the deprecated spelling of reset_seed)")
        if field is not None and field in fixed.get(head, {}):
            raise SweepSpecError(f"{where}: field {field!r} is also set by fixed.{head}; give it in one place")
        if field is not None and head in axes_raw:
            raise SweepSpecError(f"{where}: axis {head!r} gives whole tables; it cannot be combined with {key!r}")
        checked = []
        for i, v in enumerate(values):
            w = f"{where}[{i}]"
            checked.append(_json_value(v, w) if field is not None else _check_value(head, v, w))
        axes[key] = checked
    if "localizer" not in fixed and "localizer" not in axes:
        raise SweepSpecError(f"{source}: no localizer; set fixed.localizer or the axis axes.localizer")
    cells: list[Cell] = []
    seen: dict[str, int] = {}
    for combo in itertools.product(*axes.values()):
        values = {k: (dict(v) if isinstance(v, dict) else v) for k, v in DEFAULTS.items()}
        values.update({k: (dict(v) if isinstance(v, dict) else v) for k, v in fixed.items()})
        for key, value in zip(axes, combo):
            head, field = split[key]
            if field is None:
                values[head] = dict(value) if isinstance(value, dict) else value
            else:
                values[head][field] = value
        cell = Cell(**values)
        if cell.id in seen:  # e.g. an axis that lists the same value twice
            raise SweepSpecError(f"{source}: cells {seen[cell.id]} and {len(cells)} are the same run ({cell.id}); "
                                 "an axis lists a value twice")
        seen[cell.id] = len(cells)
        cells.append(cell)
    return SweepSpec(path=source, fixed=fixed, axes=axes, cells=tuple(cells), **_output(output_raw, source))


def _output(table: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The ``[output]`` table checked against :data:`OUTPUT_KEYS` (absent keys: false)."""
    out = {}
    for key, value in table.items():
        if key not in OUTPUT_KEYS:
            raise SweepSpecError(f"{source}: output.{key}: unknown key; known: {', '.join(OUTPUT_KEYS)}")
        kind, expected = OUTPUT_KEYS[key]
        if not isinstance(value, kind):
            raise SweepSpecError(f"{source}: output.{key} = {value!r} ({type(value).__name__}): expected {expected}")
        out[key] = value
    return out


def check_cells(cells: tuple[Cell, ...] | list[Cell], *, source: str = "<spec>") -> None:
    """Every localizer exists and accepts its ``args``, every env id exists, every protocol is known, and
    every distinct environment configuration can be made: the checks that need imports, done once per
    distinct value before any cell runs. :class:`SweepSpecError` names the cell and the underlying error."""
    import gymnasium

    from placebench.env.core import PROTOCOLS
    from placebench.evaluation import resolve_env_id
    from placebench.sweep.cells import check_localizer_args

    done: set[str] = set()
    for cell in cells:
        try:
            if cell.protocol not in PROTOCOLS:
                raise SweepSpecError(f"protocol {cell.protocol!r} is unknown; known: {', '.join(PROTOCOLS)}")
            if "protocol" in cell.env_args:
                raise SweepSpecError("give the protocol with the key 'protocol', not env_args.protocol")
            key = repr(("loc", cell.localizer, sorted(cell.args.items())))
            if key not in done:
                check_localizer_args(cell.localizer, cell.args)
                done.add(key)
            key = repr(("env", cell.env, sorted(cell.env_args.items()), cell.protocol))
            if key not in done:
                resolve_env_id(cell.env)
                gymnasium.make(cell.env, protocol=cell.protocol, **cell.env_args).close()
                done.add(key)
        except PlacebenchError as exc:
            raise SweepSpecError(f"{source}: cell {cell.id}: {exc}") from exc
        except TypeError as exc:  # an environment that rejects a keyword argument
            raise SweepSpecError(f"{source}: cell {cell.id}: env {cell.env!r} with env_args {cell.env_args}: "
                                 f"{exc}") from exc
