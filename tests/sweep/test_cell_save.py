"""A sweep cell whose report folder refuses the save keeps its report elsewhere and fails saying where."""

from __future__ import annotations

import errno
import os
import pickle
import subprocess
import tempfile
from pathlib import Path

import pytest

from placebench import atomic
from placebench.errors import ReportSaveError
from placebench.report import Report
from placebench.sweep.cells import Cell, cell_is_done, run_cell

CELL = Cell("random", env_args={"num_frames": 12, "image_size": [24, 32]})


def test_a_cell_whose_folder_is_full_saves_its_report_elsewhere(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    system_tmp = tmp_path / "tmp"
    system_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(system_tmp))
    out = tmp_path / "sweep" / CELL.id
    real = atomic.atomic_write

    def full_disk(path, data):
        if Path(path).resolve().parent == out.resolve():
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real(path, data)

    monkeypatch.setattr(atomic, "atomic_write", full_disk)
    with pytest.raises(ReportSaveError) as err:
        run_cell(CELL, out)
    [fallback] = list(system_tmp.iterdir())
    assert err.value.rescued == fallback and err.value.target == out
    assert f"could not be saved to {out} (ENOSPC" in str(err.value) and f"saved instead to {fallback}" in str(err.value)
    assert "\n" not in str(err.value)  # one line in sweep.json
    again = pickle.loads(pickle.dumps(err.value))  # it crosses from a Ray worker to the driver
    assert str(again) == str(err.value) and again.rescued == fallback
    assert Report.load(fallback).metadata["sweep"]["cell"] == CELL.id
    monkeypatch.undo()
    subprocess.run(str(err.value).split("move it there with: ", 1)[1], shell=True, check=True)
    assert cell_is_done(CELL, out) == (True, "done")  # moved into place, the next run of the sweep skips it
