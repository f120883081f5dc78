"""One cell of a sweep: one ``placebench run`` (localizer + args, env + env args, protocol, episodes, reset seed).

A cell's id is stable from its content: a readable prefix (localizer, env, seed) and the first 12 hex digits
of the SHA-256 of its canonical JSON (keys sorted, no whitespace, every default filled in), so the same run
gets the same directory in every sweep that contains it, whichever spec or axis order produced it.

:func:`run_cell` is what a worker executes: build the localizer (:func:`make_localizer`), call
:func:`placebench.evaluation.evaluate`, record the cell in the metadata (``metadata["sweep"]``) and write
the report with :meth:`Report.save` (atomic). :func:`cell_is_done` is the resume test.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from placebench.errors import LocalizerError, ReportError

__all__ = ["Cell", "cell_is_done", "check_localizer_args", "localizer_factory_for", "make_localizer", "run_cell"]

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


@dataclass(frozen=True)
class Cell:
    """One run of a sweep (every field filled in; see :mod:`placebench.sweep.spec` for the defaults)."""

    localizer: str
    args: dict[str, Any] = field(default_factory=dict)
    env: str = "placebench/Synthetic-v0"
    env_args: dict[str, Any] = field(default_factory=dict)
    protocol: str = "full"
    episodes: int = 1
    #: the seed of the first reset (``placebench run --reset-seed``); the route is ``env_args["seed"]``
    reset_seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        """The cell as JSON data (what is hashed, recorded in ``sweep.json`` and in the report's metadata)."""
        return json.loads(_canonical({"localizer": self.localizer, "args": self.args, "env": self.env,
                                      "env_args": self.env_args, "protocol": self.protocol,
                                      "episodes": self.episodes, "reset_seed": self.reset_seed}))

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Cell:
        """The cell of :meth:`to_dict`'s data; ``seed``, the key's name before ``reset_seed``, is read as it."""
        data = dict(data)
        if "seed" in data and "reset_seed" not in data:
            data["reset_seed"] = data.pop("seed")
        return cls(**data)

    @property
    def digest(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`to_dict`, with ``reset_seed`` under its former key ``seed``
        (so a cell's id, and the resume of a sweep, are the same as before the key was renamed)."""
        data = self.to_dict()
        data["seed"] = data.pop("reset_seed")
        return hashlib.sha256(_canonical(data).encode("ascii")).hexdigest()

    @property
    def id(self) -> str:
        """``<localizer>_<env>[_seed<route seed>]_s<reset seed>_<sha12>``, filesystem-safe: the cell's directory
        name (``_seed<N>`` when ``env_args`` sets the route seed)."""
        loc = self.localizer.rsplit(":", 1)[-1]
        env = self.env.rsplit("/", 1)[-1]
        route = f"_seed{self.env_args['seed']}" if "seed" in self.env_args else ""
        prefix = _UNSAFE.sub("-", f"{loc}_{env}{route}_s{self.reset_seed}").strip("-")[:60]
        return f"{prefix}_{self.digest[:12]}"

    def database_key(self) -> str:
        """What decides the database descriptors: the localizer configuration and the environment's data
        (cells that share it can share one extraction; the protocol, episodes and reset seed do not enter)."""
        return hashlib.sha256(_canonical({"localizer": self.localizer, "args": self.args, "env": self.env,
                                          "env_args": self.env_args}).encode("ascii")).hexdigest()[:16]


def localizer_factory_for(spec: str) -> Any:
    """The factory a cell's ``localizer`` names: a registered name (entry point ``placebench.localizers``), or
    ``package.module:attribute`` for a factory that is not registered (a plugin under development, a test
    localizer). An import path must resolve to a :class:`~placebench.localizer.Localizer` subclass or a
    factory declared with :func:`~placebench.localizer.declare_factory`: a spec may come from someone else,
    and anything else it names (``os:system``) is refused here, before it is called.
    Raises :class:`placebench.errors.UnknownNameError` / :class:`LocalizerError`."""
    if ":" not in spec:
        from placebench.registry import localizer_factory

        return localizer_factory(spec)
    module, _, attr = spec.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise LocalizerError(f"localizer {spec!r}: cannot import {attr!r} from module {module!r} ({exc})") from exc
    from placebench.localizer import is_localizer_factory

    if not is_localizer_factory(obj):
        what = f"class {obj.__qualname__}" if isinstance(obj, type) else type(obj).__name__
        raise LocalizerError(f"localizer {spec!r} is a {what}, not a placebench.Localizer subclass or a factory "
                             f"declared with @placebench.localizer.declare_factory; refused without calling it")
    return obj


def check_localizer_args(spec: str, args: dict[str, Any]) -> None:
    """The localizer exists and its signature accepts ``args`` (imports its module, builds nothing)."""
    if ":" not in spec:
        from placebench.errors import UnknownNameError
        from placebench.registry import available_localizers

        known = available_localizers()
        if spec not in known:
            raise UnknownNameError("localizer", spec, known)
    from placebench.registry import check_arguments

    check_arguments(spec, localizer_factory_for(spec), args)


def make_localizer(spec: str, args: dict[str, Any]) -> Any:
    """A new localizer for a cell (registered names go through :func:`placebench.registry.create_localizer`)."""
    if ":" not in spec:
        from placebench.registry import create_localizer

        return create_localizer(spec, **args)
    check_localizer_args(spec, args)
    return localizer_factory_for(spec)(**args)


def cell_is_done(cell: Cell, directory: str | Path) -> tuple[bool, str]:
    """Whether ``directory`` holds this cell's finished report, and why not.

    Done means: :meth:`Report.load` succeeds (all three files present, SHA-256s match, metrics recompute),
    the metadata does not say ``"complete": false``, and ``metadata["sweep"]["cell"]`` is this cell's id.
    """
    from placebench.report import SUMMARY_FILE, Report

    d = Path(directory)
    if not (d / SUMMARY_FILE).is_file():
        return False, "no report"
    try:
        report = Report.load(d)
    except (ReportError, OSError) as exc:
        return False, f"report does not load: {exc}"
    if report.metadata.get("complete") is False:
        return False, "report metadata says complete = false"
    recorded = (report.metadata.get("sweep") or {}).get("cell")
    if recorded != cell.id:
        return False, f"report belongs to cell {recorded!r}, not {cell.id!r}"
    return True, "done"


def run_cell(cell: Cell, directory: str | Path, *, threads: int | None = None) -> dict[str, Any]:
    """Run one cell and save its report to ``directory`` (atomically, :meth:`Report.save`).

    A report ``directory`` refuses (disk full, locked) is saved into a fallback folder and the cell fails
    with :class:`placebench.errors.ReportSaveError` saying where it is and how to move it
    (:func:`placebench.report_rescue.save_report`): moved into place, the next run of the sweep finds the
    cell done.

    ``threads``: the CPU threads this cell may use (its Ray ``num_cpus``); set with
    :func:`placebench.threads.configure_threads` before the localizer is built. Returns the cell's
    timings and headline metrics for ``sweep.json``. Errors propagate (the engine records them).
    """
    from placebench.errors import EvaluationInterrupted, LocalizerError
    from placebench.evaluation import evaluate
    from placebench.report_rescue import save_report

    t0 = time.perf_counter()
    if threads is not None:
        from placebench.threads import configure_threads

        configure_threads(threads)
    localizer = make_localizer(cell.localizer, cell.args)
    built = time.perf_counter()
    try:
        report = evaluate(localizer, cell.env, protocol=cell.protocol, episodes=cell.episodes,
                          reset_seed=cell.reset_seed,
                          progress=False, localizer_name=cell.localizer, **cell.env_args)
    except EvaluationInterrupted as exc:  # the one-line message; the cause (a plugin's class) may not unpickle
        raise LocalizerError(str(exc)) from None
    report.metadata["localizer"]["args"] = json.loads(_canonical(cell.args))
    report.metadata["sweep"] = {"cell": cell.id, "spec": cell.to_dict()}
    evaluated = time.perf_counter()
    save_report(report, directory)  # refused: saved elsewhere, and the cell fails saying where (ReportSaveError)
    done = time.perf_counter()
    summary = {k: report.summary.get(k) for k in ("precision", "recall", "max_f1", "auprc")}
    return {"timings": {"construct_s": built - t0, "evaluate_s": evaluated - built, "save_s": done - evaluated,
                        "total_s": done - t0},
            "metrics": summary, "frames": len(report)}
