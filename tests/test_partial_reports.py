"""Issue 14: the ``complete`` flag of a report (partial reports of runs that stopped early)."""

from __future__ import annotations

import hashlib
import json

import pytest

from placebench.errors import ReportError
from placebench.leaderboard_table import build_table
from placebench.report import Report

RECORDS = [{"episode": 0, "query": i, "answer": i, "confidence": 1.0, "positives": [i]} for i in range(4)]
STOPPED = {"reason": "error", "phase": "localize", "error": "ValueError: boom", "episode": 0, "frame": 4,
           "frames_scored": 4}


def _rewrite_metadata(directory, metadata) -> None:
    """Replace metadata.json and the hash summary.json holds for it (what a writer of another version does)."""
    data = (json.dumps(metadata, indent=2, sort_keys=True) + "\n").encode()
    (directory / "metadata.json").write_bytes(data)
    summary = json.loads((directory / "summary.json").read_text())
    summary["files"]["metadata.json"] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    (directory / "summary.json").write_text(json.dumps(summary))


def test_reports_without_the_field_are_complete(tmp_path):
    old = Report.from_records(RECORDS, n_db=4)
    assert "complete" not in old.metadata and old.complete
    old.save(tmp_path / "old")
    assert Report.load(tmp_path / "old").complete


def test_a_partial_report_round_trips(tmp_path):
    partial = Report.from_records(RECORDS, n_db=4, metadata={"complete": False, "incomplete": STOPPED})
    partial.save(tmp_path / "partial")
    loaded = Report.load(tmp_path / "partial")
    assert not loaded.complete and loaded.metadata["incomplete"] == STOPPED and loaded == partial


@pytest.mark.parametrize(("metadata", "needle"), [
    ({"complete": "no"}, "field 'complete' = 'no'; expected true or false"),
    ({"complete": False}, "field 'complete' is false but field 'incomplete' = None"),
])
def test_a_malformed_complete_field_is_refused(tmp_path, metadata, needle):
    with pytest.raises(ReportError, match=needle):
        Report.from_records(RECORDS, n_db=4, metadata=metadata)
    Report.from_records(RECORDS, n_db=4).save(tmp_path / "r")
    md = json.loads((tmp_path / "r" / "metadata.json").read_text())
    _rewrite_metadata(tmp_path / "r", {**md, **metadata})
    with pytest.raises(ReportError, match=needle) as err:
        Report.load(tmp_path / "r")
    assert "metadata.json" in str(err.value)


def test_build_table_refuses_partial_reports_unless_asked():
    complete = Report.from_records(RECORDS, n_db=4, metadata={"localizer": {"name": "a"}})
    partial = Report.from_records(RECORDS[:2], n_db=4, metadata={"localizer": {"name": "b"}, "complete": False,
                                                                 "incomplete": {**STOPPED, "frame": 2}})
    with pytest.raises(ReportError, match=r"1 run\(s\) are incomplete and are not ranked: runs/b \(incomplete: 2 "
                                          r"frames, stopped at episode 0, frame 2 \(ValueError: boom\)\)"):
        build_table([("runs/a", complete), ("runs/b", partial)])
    table = build_table([("runs/a", complete), ("runs/b", partial)], include_incomplete=True)
    notes = dict(zip(table["localizer"], table["note"]))
    assert notes["a"] == "" and notes["b"].startswith("incomplete: 2 frames")


def test_a_stopped_run_pickles_with_its_fields():
    """Ray and multiprocessing move exceptions by pickle; the keyword-only constructor must not break that."""
    import pickle

    from placebench.errors import EvaluationCancelled, EvaluationInterrupted

    for cls in (EvaluationInterrupted, EvaluationCancelled):
        exc = cls("x raised ValueError at episode 0, frame 3: boom", partial_report=None, localizer="x",
                  phase="localize", episode=0, frame=3, cause=ValueError("boom"))
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is cls and str(back) == str(exc)
        assert (back.localizer, back.phase, back.episode, back.frame) == ("x", "localize", 0, 3)
        assert isinstance(back.cause, ValueError) and str(back.cause) == "boom"
