"""``sweep.json`` and its log (issue 21, items 8, 9, 12): O(1) bookkeeping per change, a replay that survives a
kill, one sweep per folder, and a malformed file named by its field."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from placebench.atomic import folder_lock
from placebench.cli.main import main
from placebench.errors import FolderLockedError, PlacebenchError
from placebench.sweep.cells import Cell
from placebench.sweep.state import LOG_FILE, STATE_FILE, SweepState, SweepStateError
from tests import json_documents as documents

ENGINE = {"name": "test"}


def plan(n: int) -> list[Cell]:
    return [Cell(localizer="random", reset_seed=i) for i in range(n)]


def test_a_state_change_appends_one_line_and_never_rewrites_sweep_json(tmp_path: Path) -> None:
    state = SweepState.new(tmp_path, plan(50), spec="s.toml", engine=ENGINE)
    state.save()
    before = (tmp_path / STATE_FILE).read_bytes()
    ids = [c["id"] for c in state.data["cells"]]
    for i in ids[:20]:
        state.update(i, state="running")
        state.update(i, state="done", metrics={"max_f1": 0.5})
    state.update(ids[20], state="failed", error="boom")
    assert (tmp_path / STATE_FILE).read_bytes() == before  # the plan is not rewritten per change
    assert len((tmp_path / LOG_FILE).read_text().splitlines()) == 1 + 41
    assert state.counts() == {"pending": 29, "running": 0, "done": 20, "failed": 1}
    loaded = SweepState.load(tmp_path)  # what a reader (--status) sees while the driver runs
    assert loaded.counts() == state.counts() and loaded.cell(ids[3])["metrics"] == {"max_f1": 0.5}
    assert loaded.cell(ids[20])["error"] == "boom" and loaded.cell(ids[21])["state"] == "pending"
    state.save(finished=True)  # the end: sweep.json is the whole picture, the log starts empty
    data = json.loads((tmp_path / STATE_FILE).read_text())
    assert data["counts"] == state.counts() and data["driver"]["finished"]
    assert len((tmp_path / LOG_FILE).read_text().splitlines()) == 1
    assert SweepState.load(tmp_path).counts() == state.counts()


def test_a_torn_last_line_is_ignored_and_another_runs_log_is_not_replayed(tmp_path: Path) -> None:
    state = SweepState.new(tmp_path, plan(3), spec="s.toml", engine=ENGINE)
    state.save()
    ids = [c["id"] for c in state.data["cells"]]
    state.update(ids[0], state="running")
    with (tmp_path / LOG_FILE).open("ab") as f:
        f.write(b'{"id": "' + ids[1].encode() + b'", "se')  # killed mid-write
    assert SweepState.load(tmp_path).counts() == {"pending": 2, "running": 1, "done": 0, "failed": 0}
    other_run = [{"run": "someone else"}, {"id": ids[2], "set": {"state": "done"}}]
    (tmp_path / LOG_FILE).write_text("".join(json.dumps(line) + "\n" for line in other_run))
    assert SweepState.load(tmp_path).counts()["done"] == 0


def test_status_folds_a_stopped_drivers_log_into_sweep_json(tmp_path: Path, capsys) -> None:
    state = SweepState.new(tmp_path, plan(2), spec="s.toml", engine=ENGINE)
    state.save()
    ids = [c["id"] for c in state.data["cells"]]
    state.update(ids[0], state="done")
    state._log.close()  # the driver dies here
    assert json.loads((tmp_path / STATE_FILE).read_text())["counts"]["done"] == 0
    assert main(["sweep", "--status", str(tmp_path)]) == 0
    assert "1 done" in capsys.readouterr().out
    assert json.loads((tmp_path / STATE_FILE).read_text())["counts"]["done"] == 1


def test_a_second_sweep_into_the_same_folder_is_refused_naming_the_holder(tmp_path: Path, grid: str) -> None:
    """Two sweeps into one --out: the second is refused at once (no cell run, sweep.json untouched)."""
    from placebench.sweep.engine import EngineConfig
    from placebench.sweep.runner import run_sweep
    from placebench.sweep.spec import parse_spec

    out = tmp_path / "out"
    spec = parse_spec({"fixed": {"localizer": "random", "env_args": {"num_frames": 12}}}, source="s.toml")
    with folder_lock(out):  # the first sweep (this process holds the lock, as its driver would)
        with pytest.raises(FolderLockedError, match=rf"another sweep is running into .*process {os.getpid()}"):
            run_sweep(spec, out, EngineConfig(), progress=False)
    assert sorted(p.name for p in out.iterdir()) == []


@pytest.mark.parametrize(("change", "field"), [
    (lambda d: d["cells"][0].update(state="exploded"), "cells[0].state = 'exploded'"),
    (lambda d: d["cells"][1].update(error=3), "cells[1].error = 3"),
    (lambda d: d["cells"][0].pop("id"), "cells[0]: field 'id' is missing"),
    (lambda d: d.update(cells={"a": 1}), "field cells = {'a': 1}"),
    (lambda d: d.update(driver=[1]), "field driver = [1]"),
    (lambda d: d["driver"].update(pid="12"), "field driver.pid = '12'"),
    (lambda d: d["cells"].append(d["cells"][0]), "twice"),
])
def test_status_on_a_malformed_sweep_json_names_the_field(tmp_path: Path, capsys, change, field) -> None:
    state = SweepState.new(tmp_path, plan(2), spec="s.toml", engine=ENGINE)
    state.save()
    data = json.loads((tmp_path / STATE_FILE).read_text())
    change(data)
    (tmp_path / STATE_FILE).write_text(json.dumps(data))
    with pytest.raises(SweepStateError, match=re.escape(field)):
        SweepState.load(tmp_path)
    assert main(["sweep", "--status", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "sweep.json" in err


json_values = documents.json_values(text_size=5, max_leaves=8)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), value=json_values, log_line=st.one_of(st.none(), json_values))
def test_any_sweep_json_loads_or_is_a_typed_error(tmp_path: Path, data, value, log_line) -> None:
    """Hypothesis: a valid sweep.json with one field replaced by random JSON (and a random log line):
    ``SweepState.load`` and ``status_text`` work or raise a PlacebenchError, nothing else."""
    from placebench.sweep.state import status_text

    run = tmp_path / f"s{data.draw(st.integers(0, 10**9))}"
    state = SweepState.new(run, plan(2), spec="s.toml", engine=ENGINE)
    state.save()
    doc = json.loads((run / STATE_FILE).read_text())
    doc = documents.replaced(doc, data.draw(st.sampled_from(list(documents.paths(doc)))), value)
    (run / STATE_FILE).write_text(json.dumps(doc))
    if log_line is not None:
        with (run / LOG_FILE).open("a") as f:
            f.write(json.dumps(log_line) + "\n")
    try:
        status_text(SweepState.load(run))
    except PlacebenchError:
        pass
