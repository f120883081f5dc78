"""``DIR/sweep.json``: every cell of a sweep with its state, error and timings, and the engine that ran it.

Written atomically (:func:`placebench.atomic.atomic_write`) at the start of a sweep and again each time a
cell changes state, so a driver killed at any moment leaves the last consistent picture behind; the reports
themselves are the truth (a rerun re-checks each one), ``sweep.json`` is the record. Layout::

    {"format": "placebench-sweep", "format_version": 1, "spec": "grid.toml",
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
from collections.abc import Iterable
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from placebench.atomic import atomic_write
from placebench.errors import PlacebenchError
from placebench.sweep.cells import Cell

__all__ = ["FORMAT", "STATES", "STATE_FILE", "SweepState", "SweepStateError", "status_text"]

FORMAT, FORMAT_VERSION = "placebench-sweep", 1
STATE_FILE = "sweep.json"
STATES = ("pending", "running", "done", "failed")


class SweepStateError(PlacebenchError, ValueError):
    """``sweep.json`` is missing or malformed."""


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class SweepState:
    """The in-memory ``sweep.json`` of one sweep directory; :meth:`save` writes it atomically."""

    def __init__(self, directory: str | Path, data: dict[str, Any]) -> None:
        self.directory = Path(directory)
        self.data = data
        self._index = {c["id"]: c for c in data["cells"]}

    @property
    def path(self) -> Path:
        return self.directory / STATE_FILE

    @classmethod
    def new(cls, directory: str | Path, cells: Iterable[Cell], *, spec: str, engine: dict[str, Any]) -> SweepState:
        entries = [{"id": c.id, "cell": c.to_dict(), "state": "pending", "resumed": False, "error": None,
                    "started": None, "finished": None, "timings": None, "metrics": None} for c in cells]
        data = {"format": FORMAT, "format_version": FORMAT_VERSION, "spec": spec, "engine": engine,
                "driver": {"pid": os.getpid(), "host": socket.gethostname(), "started": _now(), "updated": None,
                           "finished": None},
                "counts": {}, "cells": entries}
        return cls(directory, data)

    @classmethod
    def load(cls, directory: str | Path) -> SweepState:
        path = Path(directory) / STATE_FILE
        if not path.is_file():
            raise SweepStateError(f"{path}: no such file; is {directory} a sweep directory (placebench sweep --out)?")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise SweepStateError(f"{path}: not valid JSON ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise SweepStateError(f"{path}: field format is not {FORMAT!r}")
        if data.get("format_version") != FORMAT_VERSION:
            raise SweepStateError(f"{path}: field format_version = {data.get('format_version')!r}, expected "
                                  f"{FORMAT_VERSION}")
        cells = data.get("cells")
        if not isinstance(cells, list) or not all(isinstance(c, dict) and c.get("state") in STATES for c in cells):
            raise SweepStateError(f"{path}: field cells must be a list of cells with a state in {STATES}")
        return cls(directory, data)

    def cell(self, cell_id: str) -> dict[str, Any]:
        return self._index[cell_id]

    def update(self, cell_id: str, **fields: Any) -> None:
        """Change one cell's entry (state, error, timings...) and write the file."""
        entry = self._index[cell_id]
        entry.update(fields)
        if fields.get("state") == "running" and "started" not in fields:
            entry["started"] = _now()
        if fields.get("state") in ("done", "failed") and "finished" not in fields:
            entry["finished"] = _now()
        self.save()

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(STATES, 0)
        for c in self.data["cells"]:
            out[c["state"]] += 1
        return out

    def save(self, *, finished: bool = False) -> Path:
        self.data["counts"] = self.counts()
        self.data["driver"]["updated"] = _now()
        if finished:
            self.data["driver"]["finished"] = self.data["driver"]["updated"]
        return atomic_write(self.path, json.dumps(self.data, indent=1, sort_keys=False, allow_nan=False) + "\n")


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
