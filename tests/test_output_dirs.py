"""Issue 14 (1, 2): output folders checked before work starts (placebench.atomic, placebench.cli.output)."""

from __future__ import annotations

import os

import pytest

from placebench.atomic import check_writable_target
from placebench.cli.output import check_report_dir, holds_report
from placebench.errors import ReportExistsError, UnwritablePathError
from placebench.report import Report


def test_a_creatable_folder_passes_and_nothing_is_created(tmp_path):
    target = tmp_path / "a" / "b" / "run"
    assert check_writable_target(target, directory=True) == target
    assert list(tmp_path.iterdir()) == []  # neither the folders nor the probe file are left behind
    assert check_writable_target(tmp_path, directory=True) == tmp_path and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("make", "needle"), [
    (lambda d: (d / "f").write_text("x") and d / "f", "is a file; expected a folder"),
    (lambda d: (d / "f").write_text("x") and d / "f" / "sub" / "run", "lies under"),
    (lambda d: os.symlink(d / "nowhere", d / "link") or d / "link", "dangling symbolic link"),
    (lambda d: " ", "an empty path"),
])
def test_unusable_outputs_are_refused_naming_them(tmp_path, make, needle):
    with pytest.raises(UnwritablePathError, match=needle) as err:
        check_writable_target(make(tmp_path), what="--out", directory=True)
    assert str(err.value).startswith("--out")
    assert isinstance(err.value, OSError)


def test_proc_is_refused():
    if not os.path.isdir("/proc"):
        pytest.skip("no /proc on this system")
    with pytest.raises(UnwritablePathError, match="cannot write in '/proc'"):
        check_writable_target("/proc/placebench", directory=True)


def test_an_existing_report_needs_overwrite(tmp_path):
    report = Report.from_records([{"episode": 0, "query": 0, "answer": 0, "confidence": 1.0, "positives": [0]}],
                                 n_db=1)
    report.save(tmp_path / "r")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("a folder with other files is fine")
    assert holds_report(tmp_path / "r") and not holds_report(tmp_path / "other")
    with pytest.raises(ReportExistsError, match="already holds a report; pass --overwrite"):
        check_report_dir(tmp_path / "r")
    assert check_report_dir(tmp_path / "r", overwrite=True) == tmp_path / "r"
    assert check_report_dir(tmp_path / "other") == tmp_path / "other"
