"""``DIR/sweep.json``: every cell of a sweep with its state, error and timings, and the engine that ran it.

Bookkeeping costs O(1) per state change, whatever the grid's size: ``sweep.json`` (the whole plan) is written
atomically (:func:`placebench.atomic.atomic_write`) when a sweep starts, when it ends or is interrupted, and
by ``placebench sweep --status`` when no driver holds the folder; between those, each change of one cell
appends one line to ``DIR/sweep.log.jsonl`` (``{"id": ..., "set": {...}}``). :meth:`SweepState.load` reads
``sweep.json`` and replays the lines of its own run (the log's first line names the run, as ``sweep.json``'s
field ``log_run`` does), so a driver killed at any moment leaves the last picture behind: a torn last line is
ignored, nothing else is. The reports themselves are the truth (a rerun re-checks each one); ``sweep.json``
is the record. Layout::

    {"format": "placebench-sweep", "format_version": 1, "spec": "grid.toml", "log_run": "3f2a...",
     "engine": {"name": "ray", "ray_version": "2.60.1", "address": "local", "resources": {"CPU": 2.0, ...},
                "max_parallel": 2, "cpus_per_cell": 1, "max_retries": 2},
     "driver": {"pid": 123, "host": "...", "started": "...", "updated": "...", "finished": null},
     "counts": {"done": 7, "failed": 1, "running": 0, "pending": 0},
     "cells": [{"id": "pixel-nn_Synthetic-v0_s0_3f2a...", "cell": {...}, "state": "done", "resumed": false,
                "error": null, "started": "...", "finished": "...", "timings": {...}, "metrics": {...}}, ...]}

States: ``pending`` (not started), ``running`` (submitted to the engine), ``done`` (report saved and valid;
``resumed: true`` when an earlier run had written it), ``failed`` (``error`` says why).
"""

from __future__ import annotations

import json
import os
import socket
import uuid
from collections.abc import Iterable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from placebench.atomic import atomic_write
from placebench.errors import PlacebenchError
from placebench.sweep.cells import Cell

__all__ = ["FORMAT", "LOG_FILE", "STATES", "STATE_FILE", "SweepState", "SweepStateError", "status_text"]

FORMAT, FORMAT_VERSION = "placebench-sweep", 1
STATE_FILE = "sweep.json"
LOG_FILE = "sweep.log.jsonl"
STATES = ("pending", "running", "done", "failed")
#: the fields of a cell entry and the JSON types each may hold (checked on load, so --status names a bad one)
CELL_FIELDS: dict[str, tuple[type, ...]] = {
    "id": (str,), "cell": (dict,), "state": (str,), "resumed": (bool,), "error": (str, type(None)),
    "started": (str, type(None)), "finished": (str, type(None)), "timings": (dict, type(None)),
    "metrics": (dict, type(None)),
}
DRIVER_FIELDS: dict[str, tuple[type, ...]] = {
    "pid": (int,), "host": (str,), "started": (str, type(None)), "updated": (str, type(None)),
    "finished": (str, type(None)),
}


class SweepStateError(PlacebenchError, ValueError):
    """``sweep.json`` (or its log) is missing or malformed; the message names the file and the field."""


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def _type_ok(value: Any, types: tuple[type, ...]) -> bool:
    return (bool in types) if isinstance(value, bool) else isinstance(value, types)


def _check_entry(entry: Any, where: str) -> None:
    if not isinstance(entry, dict):
        raise SweepStateError(f"{where} = {entry!r:.60}; expected an object (one cell)")
    for key, types in CELL_FIELDS.items():
        if key not in entry:
            raise SweepStateError(f"{where}: field {key!r} is missing")
        if not _type_ok(entry[key], types):
            raise SweepStateError(f"{where}.{key} = {entry[key]!r:.60}; expected "
                                  f"{' or '.join(t.__name__.replace('NoneType', 'null') for t in types)}")
    if entry["state"] not in STATES:
        raise SweepStateError(f"{where}.state = {entry['state']!r}; expected one of {list(STATES)}")


class SweepState:
    """The in-memory ``sweep.json`` of one sweep directory: :meth:`update` records one cell's change in O(1)
    (one appended log line), :meth:`save` writes the whole file atomically."""

    def __init__(self, directory: str | Path, data: dict[str, Any]) -> None:
        self.directory = Path(directory)
        self.data = data
        self._index = {c["id"]: c for c in data["cells"]}
        self._counts = dict.fromkeys(STATES, 0)
        for c in data["cells"]:
            self._counts[c["state"]] += 1
        self._log: Any = None  # the open log file of the driver (append mode), from the first update

    @property
    def path(self) -> Path:
        return self.directory / STATE_FILE

    @property
    def log_path(self) -> Path:
        return self.directory / LOG_FILE

    @classmethod
    def new(cls, directory: str | Path, cells: Iterable[Cell], *, spec: str, engine: dict[str, Any]) -> SweepState:
        entries = [{"id": c.id, "cell": c.to_dict(), "state": "pending", "resumed": False, "error": None,
                    "started": None, "finished": None, "timings": None, "metrics": None} for c in cells]
        data = {"format": FORMAT, "format_version": FORMAT_VERSION, "spec": spec, "log_run": uuid.uuid4().hex,
                "engine": engine,
                "driver": {"pid": os.getpid(), "host": socket.gethostname(), "started": _now(), "updated": None,
                           "finished": None},
                "counts": {}, "cells": entries}
        return cls(directory, data)

    @classmethod
    def load(cls, directory: str | Path) -> SweepState:
        """``sweep.json`` of ``directory`` with its log replayed; :class:`SweepStateError` names the file and
        the field of anything malformed."""
        path = Path(directory) / STATE_FILE
        if not path.is_file():
            raise SweepStateError(f"{path}: no such file; is {directory} a sweep directory (placebench sweep --out)?")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SweepStateError(f"{path}: not valid JSON ({exc})") from None
        except RecursionError:
            raise SweepStateError(f"{path}: nested too deeply to be a sweep.json") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise SweepStateError(f"{path}: field format is not {FORMAT!r}")
        if data.get("format_version") != FORMAT_VERSION:
            raise SweepStateError(f"{path}: field format_version = {data.get('format_version')!r}, expected "
                                  f"{FORMAT_VERSION}")
        cells = data.get("cells")
        if not isinstance(cells, list):
            raise SweepStateError(f"{path}: field cells = {cells!r:.60}; expected a list of cells")
        for i, entry in enumerate(cells):
            _check_entry(entry, f"{path}: cells[{i}]")
        ids = [c["id"] for c in cells]
        if len(set(ids)) != len(ids):
            twice = next(i for i in ids if ids.count(i) > 1)
            raise SweepStateError(f"{path}: field cells lists cell {twice!r} twice")
        driver = data.get("driver")
        if not isinstance(driver, dict):
            raise SweepStateError(f"{path}: field driver = {driver!r:.60}; expected an object")
        for key, types in DRIVER_FIELDS.items():
            if key in driver and not _type_ok(driver[key], types):
                raise SweepStateError(f"{path}: field driver.{key} = {driver[key]!r:.60}; expected "
                                      f"{' or '.join(t.__name__.replace('NoneType', 'null') for t in types)}")
        if not isinstance(data.get("log_run", ""), str):
            raise SweepStateError(f"{path}: field log_run = {data['log_run']!r:.60}; expected a string")
        state = cls(directory, data)
        state._replay()
        return state

    def _replay(self) -> None:
        """Apply this run's lines of the log (see the module docstring)."""
        run = self.data.get("log_run")
        if not run or not self.log_path.is_file():
            return
        with self.log_path.open("rb") as f:
            lines = f.read().split(b"\n")
        if lines and lines[-1] == b"":
            lines.pop()
        records = []
        for n, line in enumerate(lines, 1):
            try:
                records.append(json.loads(line))
            except (json.JSONDecodeError, UnicodeDecodeError, RecursionError):
                if n == len(lines):  # a line torn by a kill mid-write: the change it began did not happen
                    break
                raise SweepStateError(f"{self.log_path}: line {n} is not valid JSON") from None
        if not records or not isinstance(records[0], dict) or records[0].get("run") != run:
            return  # another run's log (the sweep.json of this run was written, its log not yet)
        for n, rec in enumerate(records[1:], 2):
            where = f"{self.log_path}: line {n}"
            if isinstance(rec, dict) and "driver" in rec and isinstance(rec["driver"], dict):
                self.data["driver"].update(rec["driver"])
                continue
            if not isinstance(rec, dict) or rec.get("id") not in self._index or not isinstance(rec.get("set"), dict):
                raise SweepStateError(f"{where}: expected {{\"id\": <a cell of {self.path.name}>, \"set\": {{...}}}}")
            entry = {**self._index[rec["id"]], **rec["set"]}
            _check_entry(entry, f"{where} (cell {rec['id']!r})")
            self._apply(rec["id"], rec["set"])
            if isinstance(rec.get("t"), str):
                self.data["driver"]["updated"] = rec["t"]

    def _apply(self, cell_id: str, fields: dict[str, Any]) -> None:
        entry = self._index[cell_id]
        if "state" in fields:
            self._counts[entry["state"]] -= 1
            self._counts[fields["state"]] += 1
        entry.update(fields)

    def cell(self, cell_id: str) -> dict[str, Any]:
        return self._index[cell_id]

    def update(self, cell_id: str, **fields: Any) -> None:
        """Change one cell's entry (state, error, timings...) and append the change to the log: O(1), whatever
        the number of cells. The log is flushed to the OS at once (a killed driver keeps it); it is fsynced
        with the next :meth:`save`."""
        if fields.get("state") == "running" and "started" not in fields:
            fields["started"] = _now()
        if fields.get("state") in ("done", "failed") and "finished" not in fields:
            fields["finished"] = _now()
        self._apply(cell_id, fields)
        self._append({"id": cell_id, "set": fields, "t": _now()})

    def _append(self, record: dict[str, Any]) -> None:
        if self._log is None:
            self._log = self.log_path.open("ab")
        self._log.write((json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n").encode())
        self._log.flush()

    def counts(self) -> dict[str, int]:
        return dict(self._counts)

    def save(self, *, finished: bool = False, touch: bool = True) -> Path:
        """Write the whole ``sweep.json`` atomically and start a fresh log for the changes after it.

        ``touch``: record now as the driver's last update (``False`` for ``--status``, which only folds the
        log of a stopped driver into the file); ``finished``: the sweep has ended."""
        self.data["counts"] = self.counts()
        if touch:
            self.data["driver"]["updated"] = _now()
        if finished:
            self.data["driver"]["finished"] = self.data["driver"]["updated"]
        if self._log is not None:
            self._log.close()
            self._log = None
        run = uuid.uuid4().hex
        self.data["log_run"] = run
        # sweep.json first (it holds every change so far), then the empty log it names: killed in between,
        # the old log names another run and is ignored, and nothing is lost
        path = atomic_write(self.path, _dump(self.data))
        atomic_write(self.log_path, json.dumps({"run": run}) + "\n")
        return path


def _dump(data: dict[str, Any]) -> str:
    """``data`` as JSON text: the header fields indented, then one line per cell. Each part goes through
    json's C encoder (``indent`` would switch the whole 10,000-cell file to the pure-Python one)."""
    head = json.dumps({k: v for k, v in data.items() if k != "cells"}, indent=1, allow_nan=False)
    cells = ",\n  ".join(json.dumps(c, allow_nan=False) for c in data["cells"])
    return f'{head[:-2]},\n "cells": [\n  {cells}\n ]\n}}\n' if data["cells"] else \
        f'{head[:-2]},\n "cells": []\n}}\n'


def _driver_alive(driver: dict[str, Any]) -> bool | None:
    """Whether the recorded driver still runs (``None``: it ran on another host, unknown)."""
    if driver.get("host") != socket.gethostname() or not isinstance(driver.get("pid"), int):
        return None
    try:
        os.kill(driver["pid"], 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def status_text(state: SweepState) -> str:
    """The ``placebench sweep --status`` text: counts, then the running and failed cells."""
    counts = state.counts()
    total = sum(counts.values())
    driver = state.data.get("driver", {})
    lines = [f"{state.directory}: {total} cells: {counts['done']} done, {counts['running']} running, "
             f"{counts['failed']} failed, {counts['pending']} pending"]
    if driver.get("finished"):
        lines.append(f"finished {driver['finished']}")
    elif _driver_alive(driver) is False:
        lines.append(f"interrupted: the driver (pid {driver.get('pid')}) is no longer running; rerun the same "
                     "command to resume (cells shown as running will run again)")
    else:
        lines.append(f"last update {driver.get('updated')} (driver pid {driver.get('pid')} on {driver.get('host')})")
    for c in state.data["cells"]:
        if c["state"] == "running":
            lines.append(f"  running  {c['id']}  since {c.get('started')}")
    for c in state.data["cells"]:
        if c["state"] == "failed":
            lines.append(f"  failed   {c['id']}: {c.get('error')}")
    return "\n".join(lines) + "\n"
