"""Output folders of the commands that write reports, checked before any work starts.

``placebench run`` (and any later command writing report folders, e.g. a sweep) calls
:func:`check_report_dir` first: a folder that cannot be written, or that already holds a report the user
did not ask to replace, fails at once, not after a long evaluation whose results would then be lost.
"""

from __future__ import annotations

import os
from pathlib import Path

from placebench.atomic import check_writable_target
from placebench.errors import ReportExistsError
from placebench.report import METADATA_FILE, QUERIES_FILE, SUMMARY_FILE

__all__ = ["check_report_dir", "holds_report"]


def holds_report(directory: str | os.PathLike[str]) -> bool:
    """Whether ``directory`` holds (part of) a saved report: any of its three files."""
    d = Path(directory)
    return any((d / name).exists() for name in (SUMMARY_FILE, QUERIES_FILE, METADATA_FILE))


def check_report_dir(path: str | os.PathLike[str], *, overwrite: bool = False, option: str = "--out") -> Path:
    """``Path(path)`` once it is known that a report can be saved there.

    Raises :class:`~placebench.errors.UnwritablePathError` (see :func:`placebench.atomic.check_writable_target`)
    and, unless ``overwrite``, :class:`~placebench.errors.ReportExistsError` when the folder already holds
    a report. Other files in the folder are fine (a report save leaves them alone).
    """
    target = check_writable_target(path, directory=True, what=option)
    if not overwrite and target.is_dir() and holds_report(target):
        raise ReportExistsError(f"{option} {str(target)!r} already holds a report; pass --overwrite to replace "
                                "it, or choose another folder")
    return target
