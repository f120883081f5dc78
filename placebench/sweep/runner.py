""":func:`run_sweep`: check the spec, skip the finished cells, run the others on Ray, write the summary.

Order of work (each step's output is durable before the next starts):

1. every cell is checked (:func:`placebench.sweep.spec.check_cells`): a bad spec fails before Ray starts;
2. each cell whose report in ``DIR/<cell id>/`` loads, validates and is not marked ``complete: false`` is
   done already (``resumed``) unless ``overwrite``; the others are to run;
3. ``DIR/sweep.json`` lists every cell; with ``shards``, databases are extracted first as sharded Ray tasks
   (:func:`placebench.sharded_extraction.extract_sharded`, one per distinct localizer x database);
4. cells run as Ray tasks (:func:`placebench.sweep.engine.run_cells`); each one's start and end is one line
   appended to ``DIR/sweep.log.jsonl`` (O(1), see :mod:`placebench.sweep.state`), a tqdm bar counts them;
5. ``DIR/leaderboard.md`` and ``DIR/leaderboard.png`` (PR curves per comparable group and a bar chart) are
   written from the done cells' reports (:mod:`placebench.leaderboard_table`, :mod:`placebench.plots`), and with
   ``[output] html = true`` the leaderboard web site ``DIR/site/`` (:func:`placebench.site.write_site`; its
   folder is checked in step 1, before any cell runs).
"""

from __future__ import annotations

import sys
import time
import warnings
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from placebench.progress import show_progress
from placebench.sweep.cells import Cell, cell_is_done
from placebench.sweep.engine import EngineConfig, run_cells, start_engine, stop_engine
from placebench.sweep.spec import SweepSpec, check_cells
from placebench.sweep.state import SweepState

__all__ = ["SweepResult", "run_sweep", "write_leaderboard"]

LEADERBOARD_FILE, PLOT_FILE, SITE_DIR = "leaderboard.md", "leaderboard.png", "site"


@dataclass
class SweepResult:
    """What a sweep did: the cells run now, those resumed, those that failed (id -> error)."""

    state: SweepState
    ran: list[str] = field(default_factory=list)
    resumed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    extraction: list[dict[str, Any]] = field(default_factory=list)
    leaderboard: Path | None = None
    plot: Path | None = None
    site: Path | None = None

    @property
    def ok(self) -> bool:
        return not self.failed


def write_leaderboard(out: Path, cells: list[Cell], axes: list[str], *, html: bool = False,
                      progress: bool = False) -> tuple[Path | None, Path | None, Path | None]:
    """``leaderboard.md`` and ``leaderboard.png`` (:func:`placebench.sweep.plot.sweep_figure`) of the given
    (done) cells' reports, and with ``html`` the site ``site/`` (its ``index.html`` is returned third);
    ``(None, None, None)`` when there is none."""
    from placebench.atomic import atomic_write
    from placebench.leaderboard_table import build_table, load_runs, to_markdown
    from placebench.sweep.plot import cell_labels, sweep_figure

    if not cells:
        return None, None, None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        runs = load_runs([out / c.id for c in cells])
    table = build_table(runs)
    md = atomic_write(out / LEADERBOARD_FILE, to_markdown(table))
    png = sweep_figure(runs, table, cell_labels(cells, axes), out / PLOT_FILE)
    site = None
    if html:
        from placebench.site import write_site

        site = write_site(runs, table, out / SITE_DIR, sources=[str(out)], progress=progress)
    return md, png, site


def run_sweep(spec: SweepSpec, out: str | Path, config: EngineConfig, *, overwrite: bool = False,
              shards: int | None = None, progress: bool = True) -> SweepResult:
    """Run the sweep of ``spec`` into ``out`` (see the module docstring); returns what happened.

    Failed cells do not raise: they are in :attr:`SweepResult.failed` and ``sweep.json``.
    """
    out = Path(out)
    cells = list(spec.cells)
    check_cells(cells, source=spec.path)
    if spec.html:
        from placebench.site import check_site_folder

        check_site_folder(out / SITE_DIR)
    with lock_sweep(out):
        return _run_locked(spec, cells, out, config, overwrite=overwrite, shards=shards, progress=progress)


def lock_sweep(out: Path) -> ExitStack:
    """``out``'s writer lock (:func:`placebench.atomic.folder_lock`), taken now and held until the returned
    stack closes: a second sweep into the same folder is refused at once with
    :class:`~placebench.errors.FolderLockedError` naming the process that holds it, before it runs a cell or
    touches ``sweep.json``."""
    from placebench.atomic import folder_lock
    from placebench.errors import FolderLockedError

    stack = ExitStack()
    try:
        stack.enter_context(folder_lock(out))
    except FolderLockedError as exc:
        raise FolderLockedError(f"another sweep is running into {out}: {exc}; wait for it, or watch it with "
                                f"placebench sweep --status {out}") from None
    return stack


def _run_locked(spec: SweepSpec, cells: list[Cell], out: Path, config: EngineConfig, *, overwrite: bool,
                shards: int | None, progress: bool) -> SweepResult:
    from tqdm.auto import tqdm

    todo, resumed = [], []
    for cell in cells:
        done, _ = (False, "overwrite") if overwrite else cell_is_done(cell, out / cell.id)
        (resumed if done else todo).append(cell)
    engine = start_engine(config)
    state = SweepState.new(out, cells, spec=spec.path, engine=engine)
    for cell in resumed:
        state.update(cell.id, state="done", resumed=True, finished=None)
    state.save()
    result = SweepResult(state=state, resumed=[c.id for c in resumed])
    if shards and todo:
        from placebench.sharded_extraction import extract_for_cells

        result.extraction = extract_for_cells(todo, shards=shards, engine=engine, progress=progress)
    bar = tqdm(total=len(cells), initial=len(resumed), desc="sweep", unit="cell", disable=not show_progress(progress),
               file=sys.stderr)
    t0: dict[str, float] = {}

    def on_start(cell: Cell) -> None:
        t0[cell.id] = time.perf_counter()
        state.update(cell.id, state="running", error=None)

    def on_done(cell: Cell, info: dict[str, Any]) -> None:
        timings = {**info.get("timings", {}), "wall_s": time.perf_counter() - t0[cell.id]}
        state.update(cell.id, state="done", resumed=False, timings=timings, metrics=info.get("metrics"))
        result.ran.append(cell.id)
        bar.update(1)

    def on_fail(cell: Cell, error: str) -> None:
        state.update(cell.id, state="failed", error=error, timings={"wall_s": time.perf_counter() - t0[cell.id]})
        result.failed[cell.id] = error
        bar.update(1)
        bar.write(f"placebench sweep: cell {cell.id} failed: {error}", file=sys.stderr)

    try:
        run_cells(todo, out, engine, on_start=on_start, on_done=on_done, on_fail=on_fail)
    except BaseException:
        for entry in state.data["cells"]:  # interrupted: what was in flight did not finish
            if entry["state"] == "running":
                state.update(entry["id"], state="pending")
        state.save()
        stop_engine(engine)
        raise
    finally:
        bar.close()
    done = [c for c in cells if state.cell(c.id)["state"] == "done"]
    result.leaderboard, result.plot, result.site = write_leaderboard(out, done, list(spec.axes), html=spec.html,
                                                                          progress=progress)
    state.save(finished=True)
    return result
