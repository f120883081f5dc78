"""Saving a finished report so that its results are never lost, even when its folder refuses the save.

``placebench run`` checks ``--out`` before it starts (:func:`placebench.cli.output.check_report_dir`), but
the folder can still refuse the save minutes later: the disk filled up (``ENOSPC``), the folder became
read-only or was removed, or another process is writing into it (:class:`~placebench.errors.FolderLockedError`).
:func:`save_report` then saves the same report into a fresh fallback folder instead, the first of

1. ``tempfile.mkdtemp(prefix="placebench-unsaved-")`` in the system temp folder (``$TMPDIR``, usually
   another filesystem than the results disk), and
2. ``<target>.placebench-unsaved-XXXXXXXX`` beside the target (when the temp folder is unusable too),

that accepts it, and raises :class:`~placebench.errors.ReportSaveError` saying what failed, where the report
is now (``.rescued``) and how to move it into place. When no fallback accepts it either, ``.rescued`` is
``None`` and ``.summary_json`` holds the headline figures (``placebench run`` prints them on stdout), so
they survive the run at least on the terminal. The fallback folder holds the very report that was to be
saved (``Report.load`` of it ``==`` the report: same rows, metadata and metrics), so it can be moved into
place, ranked where it lies by ``placebench leaderboard``, or loaded as is.
"""

from __future__ import annotations

import errno
import json
import os
import shlex
import shutil
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from placebench.errors import ReportSaveError

if TYPE_CHECKING:
    from placebench.report import Report

__all__ = ["FALLBACK_PREFIX", "fallback_folders", "save_report", "summary_json"]

#: name prefix of a fallback folder
FALLBACK_PREFIX = "placebench-unsaved-"


def _describe(exc: BaseException) -> str:
    """``ENOSPC: No space left on device (path)`` for an OS error, else ``Type: message``."""
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted by Ctrl-C"
    if isinstance(exc, OSError) and exc.errno is not None and exc.strerror:
        code = errno.errorcode.get(exc.errno, type(exc).__name__)
        return f"{code}: {exc.strerror}" + (f" ({exc.filename})" if exc.filename else "")
    return f"{type(exc).__name__}: {exc}"


def fallback_folders(target: Path) -> list[Path]:
    """Where a report that ``target`` refused may go, in order of preference (see the module docstring);
    the folders are not created."""
    folders = []
    try:
        folders.append(Path(tempfile.gettempdir()))
    except OSError:  # no usable temp folder at all (gettempdir raises FileNotFoundError then)
        pass
    folders.append(target.absolute().parent)
    return list(dict.fromkeys(folders))


def _fresh_folder(parent: Path, target: Path) -> Path:
    if parent == target.absolute().parent:
        return Path(tempfile.mkdtemp(prefix=f"{target.name}.{FALLBACK_PREFIX}", dir=parent))
    return Path(tempfile.mkdtemp(prefix=FALLBACK_PREFIX, dir=parent))


def summary_json(report: Report) -> str:
    """The report's headline figures as one line of JSON (localizer, dataset, rows, metrics, undefined);
    an undefined metric is ``null`` with its reason under ``"undefined"``."""
    from placebench.report_files import jsonable

    return json.dumps({"localizer": report.localizer, "dataset": report.dataset, "n_rows": len(report),
                       "n_db": report.n_db, "complete": report.complete,
                       "metrics": jsonable(report.summary, "metrics"), "undefined": dict(report.undefined)},
                      sort_keys=True, allow_nan=False)


def save_report(report: Report, directory: str | os.PathLike[str]) -> Path:
    """``report.save(directory)``; when that fails, save it into a fallback folder and raise
    :class:`~placebench.errors.ReportSaveError` (``.target``, ``.rescued``, ``.summary_json``).

    Any exception of the save (``OSError`` such as ``ENOSPC`` or ``EACCES``,
    :class:`~placebench.errors.FolderLockedError`, a bug) is caught. A Ctrl-C during the save stops the
    save, not the rescue: the report is saved into a fallback folder all the same and a
    ``KeyboardInterrupt`` is raised with a note (PEP 678) saying where it is. The target keeps what it held
    before (:meth:`Report.save` is all-or-nothing). Returns the target folder.
    """
    target = Path(directory)
    interrupted = False
    try:
        return report.save(target)
    except KeyboardInterrupt as exc:
        failure: BaseException = exc
        interrupted = True
    except Exception as exc:
        failure = exc
    rescued, attempts = _rescue(report, target)
    if interrupted:
        stop = KeyboardInterrupt(f"interrupted (Ctrl-C) while saving the report to {target}")
        note = (_message(target, failure, rescued) if rescued is not None else
                f"the report could not be saved anywhere ({'; '.join(attempts)}); its summary: "
                f"{summary_json(report)}")
        stop.__notes__ = [note]  # what placebench.cli.main prints under the error line
        raise stop from None
    if rescued is not None:
        raise ReportSaveError(_message(target, failure, rescued), target=target, rescued=rescued,
                              summary_json=summary_json(report)) from failure
    raise ReportSaveError(f"the report could not be saved to {target} ({_describe(failure)}), nor to a fallback "
                          f"folder ({'; '.join(attempts)}); its summary follows on stdout as JSON, the per-query "
                          "results are lost", target=target, rescued=None,
                          summary_json=summary_json(report)) from failure


def _rescue(report: Report, target: Path) -> tuple[Path | None, list[str]]:
    """Save ``report`` into the first fallback folder that takes it: ``(folder or None, why each failed)``;
    a fallback folder that did not take it is removed."""
    attempts: list[str] = []
    for parent in fallback_folders(target):
        folder: Path | None = None
        try:
            folder = _fresh_folder(parent, target)
            report.save(folder)
        except Exception as exc:
            attempts.append(f"{parent}: {_describe(exc)}")
            if folder is not None:
                shutil.rmtree(folder, ignore_errors=True)
            continue
        return folder, attempts
    return None, attempts


def _message(target: Path, failure: BaseException, rescued: Path) -> str:
    # the folder holds just the three files: the glob moves summary.json (which commits the set) last
    return (f"the report could not be saved to {target} ({_describe(failure)}); it was saved instead to "
            f"{rescued} (complete: placebench leaderboard and Report.load read it there). Once {target} can be "
            f"written, move it there with: mkdir -p {shlex.quote(str(target))} && "
            f"mv {shlex.quote(str(rescued))}/* {shlex.quote(str(target))}/")
