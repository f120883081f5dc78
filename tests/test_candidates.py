"""Answers keep their best guess: ``Answer.candidate`` through the action, the metrics, ``queries.csv``, the
report format (format 1 still loads and says what it lacks) and the leaderboard."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from placebench import metrics as M
from placebench.env.core import parse_action
from placebench.errors import InvalidActionError, LocalizerError, MetricInputError, ReportError
from placebench.evaluation import answer_to_action
from placebench.localizer import Answer
from placebench.report import Report
from placebench.testing import check_answer

# four queries, positives {q}; q0 answered right (conf 3), q1 abstains with the right candidate (conf 2),
# q2 abstains with a wrong candidate (conf 1), q3 answered wrong (conf 0.5)
ANSWERS = np.array([0, -1, -1, 0])
CANDIDATES = np.array([-1, 1, 0, -1])
CONF = np.array([3.0, 2.0, 1.0, 0.5])
POS = [[0], [1], [2], [3]]


def test_an_answer_is_a_decision_or_an_abstention_with_a_guess() -> None:
    assert Answer.abstain(1.5, candidate=4).candidate == 4
    assert Answer(None, 1.0).candidate is None
    with pytest.raises(LocalizerError, match=r"give candidate= only with match=None"):
        Answer(2, 1.0, candidate=3)
    check_answer(Answer.abstain(1.0, candidate=2), n_db=3)
    with pytest.raises(LocalizerError, match=r"Answer\.candidate = 3 is out of range"):
        check_answer(Answer.abstain(1.0, candidate=3), n_db=3)
    with pytest.raises(LocalizerError, match=r"Answer\.candidate must be an int"):
        check_answer(Answer.abstain(1.0, candidate=1.0), n_db=3)  # type: ignore[arg-type]


def test_the_action_carries_the_candidate_and_ignores_it_beside_a_match() -> None:
    action = answer_to_action(Answer.abstain(1.0, candidate=2), n_db=3, ranking_k=2, scene_classes=())
    assert action["candidate"] == 2 and action["match"] == -1
    assert parse_action(action, n_db=3, ranking_k=2, n_classes=0)[4] == 2
    assert parse_action({"match": 1, "candidate": 2}, n_db=3, ranking_k=2, n_classes=0)[4] == -1
    assert parse_action(1, n_db=3, ranking_k=2, n_classes=0)[4] == -1
    with pytest.raises(InvalidActionError, match="candidate 3 is out of range"):
        parse_action({"match": -1, "candidate": 3}, n_db=3, ranking_k=2, n_classes=0)


def test_the_curve_sweeps_every_guess_and_the_operating_point_is_the_decisions() -> None:
    s = M.localization_summary(answers=ANSWERS, confidences=CONF, positives=POS, candidates=CANDIDATES)
    # operating point: TP = 1 (q0), FP = 1 (q3), FN = 2 (q1, q2): P = 1/2, R = 1/4, R_paper = 1/3
    assert (s["operating_precision"], s["operating_recall"], s["operating_recall_paper"]) == (0.5, 0.25, 1 / 3)
    assert s["operating_f1"] == s["f1"] == pytest.approx(2 * 0.5 * 0.25 / 0.75)
    assert s["precision"] == 0.5 and s["n_candidates"] == 2 and s["n_no_guess"] == 0
    # the sweep over guesses: q0 TP, q1 TP, q2 FP, q3 FP -> best F1 at threshold 2: P = 1, R = 2/4
    curve = M.pr_curve(answers=ANSWERS, confidences=CONF, positives=POS, candidates=CANDIDATES)
    assert curve.tp.tolist() == [0, 1, 2, 2, 2] and curve.fp.tolist() == [0, 0, 0, 1, 2]
    assert s["max_f1"] == pytest.approx(2 * 1.0 * 0.5 / 1.5) and s["recall_at_100p"] == 0.5
    # without candidates the curve stops at the decisions (q1 and q2 never become predictions)
    cut = M.localization_summary(answers=ANSWERS, confidences=CONF, positives=POS)
    assert cut["n_no_guess"] == 2 and cut["recall_at_100p"] == 0.25 and cut["max_f1"] < s["max_f1"]
    # another operating point, read off the guesses: "keep confidence > 1.5" = q0, q1 predicted
    op = M.operating_point(answers=ANSWERS, confidences=CONF, positives=POS, candidates=CANDIDATES, threshold=1.5)
    assert (op["tp"], op["fp"], op["precision"]) == (2, 0, 1.0)


CURVE_KEYS = ("max_f1", "max_f1_paper", "auprc", "auprc_paper", "recall_at_100p", "recall_paper_at_100p",
              "precision_at_top", "extended_precision")


@st.composite
def abstaining_runs(draw):
    n_db = draw(st.integers(1, 6))
    n = draw(st.integers(0, 20))
    answers = draw(st.lists(st.integers(-1, n_db - 1), min_size=n, max_size=n))
    guesses = draw(st.lists(st.integers(-1, n_db - 1), min_size=n, max_size=n))
    candidates = [g if a < 0 else -1 for a, g in zip(answers, guesses)]
    conf = draw(st.lists(st.sampled_from([0.0, 1.0, 1.2, 2.0, float("inf")]), min_size=n, max_size=n))
    positives = [draw(st.lists(st.integers(0, n_db - 1), max_size=2, unique=True)) for _ in range(n)]
    return {"answers": answers, "candidates": candidates, "confidences": conf, "positives": positives, "n_db": n_db}


@settings(max_examples=60, deadline=None)
@given(abstaining_runs())
def test_the_curve_is_the_one_of_answering_every_guess_and_the_point_is_the_decisions(run) -> None:
    s = M.localization_summary(**run)
    guesses = [a if a >= 0 else c for a, c in zip(run["answers"], run["candidates"])]
    everything = M.localization_summary(answers=guesses, confidences=run["confidences"],
                                        positives=run["positives"], n_db=run["n_db"])
    decisions = M.localization_summary(answers=run["answers"], confidences=run["confidences"],
                                       positives=run["positives"], n_db=run["n_db"])
    assert all(s[k] == everything[k] for k in CURVE_KEYS)
    assert all(s[f"operating_{k}"] == s[k] == decisions[k] for k in M.OPERATING_NAMES)
    assert all(s[k] == decisions[k] for k in ("tp", "fp", "fn", "tn", "f1_paper", "n_answered"))
    assert s["n_candidates"] + s["n_no_guess"] == s["fn"] + s["tn"]


@pytest.mark.parametrize(("candidates", "message"), [
    ([-1, 1, 0], r"candidates has 3 entries but answers has 4"),
    ([-1, 1, 4, -1], r"candidates\[2\] = 4 is neither -1 \(none\) nor a database index in \[0, 4\)"),
    ([0, 1, 0, -1], r"candidates\[0\] = 0 but answers\[0\] = 0: a candidate is the guess of an abstention"),
])
def test_bad_candidates_are_refused_naming_the_entry(candidates, message) -> None:
    with pytest.raises(MetricInputError, match=message):
        M.localization_summary(answers=ANSWERS, confidences=CONF, positives=POS, candidates=candidates, n_db=4)


def _records(candidates=CANDIDATES) -> list[dict]:
    return [{"episode": 0, "query": i, "answer": int(a), "candidate": int(c), "confidence": float(f),
             "positives": p} for i, (a, c, f, p) in enumerate(zip(ANSWERS, candidates, CONF, POS))]


def test_queries_csv_has_the_candidate_column_and_curve_complete_is_saved(tmp_path) -> None:
    whole = Report.from_records(_records(), n_db=4)
    cut = Report.from_records(_records(np.full(4, -1)), n_db=4)
    assert whole.curve_complete is True and cut.curve_complete is False and cut.lacks == {}
    for name, rep in (("whole", whole), ("cut", cut)):
        rep.save(tmp_path / name)
        table = pd.read_csv(tmp_path / name / "queries.csv")
        assert table["candidate"].tolist() == rep.queries["candidate"].tolist()
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        assert summary["format_version"] == 2 and summary["curve_complete"] is rep.curve_complete
        assert Report.load(tmp_path / name) == rep
    with pytest.raises(MetricInputError, match=r"candidates\[0\] = 1 but answers\[0\] = 0"):
        Report.from_records([{**_records()[0], "candidate": 1}], n_db=4)


def _rewrite_summary(directory, change) -> None:
    path = directory / "summary.json"
    summary = json.loads(path.read_text())
    change(summary)
    path.write_text(json.dumps(summary))


def _as_format_1(directory) -> None:
    """Rewrite a saved report as placebench wrote format 1: no candidate column, no new metrics or fields."""
    table = pd.read_csv(directory / "queries.csv", dtype=str, keep_default_na=False).drop(columns=["candidate"])
    data = table.to_csv(index=False, lineterminator="\n").encode()
    (directory / "queries.csv").write_bytes(data)

    def old(summary):
        summary["format_version"] = 1
        for key in ("curve_complete", "lacks"):
            del summary[key]
        for key in ("operating_precision", "operating_recall", "operating_recall_paper", "operating_f1",
                    "n_candidates", "n_no_guess"):
            del summary["metrics"][key]
        summary["files"]["queries.csv"] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    _rewrite_summary(directory, old)


def test_a_format_1_report_loads_and_says_what_it_lacks(tmp_path) -> None:
    cut = Report.from_records(_records(np.full(4, -1)), n_db=4)
    cut.save(tmp_path / "old")
    _as_format_1(tmp_path / "old")
    old = Report.load(tmp_path / "old")
    assert old.summary["max_f1"] == cut.summary["max_f1"] and old.summary["precision"] == cut.summary["precision"]
    assert old.curve_complete is None and not old.candidates_recorded
    assert set(old.lacks) == {"candidate", "curve_complete"} and "format 1" in old.lacks["candidate"]
    old.save(tmp_path / "again")  # saved again: format 2, still saying what it lacks
    again = Report.load(tmp_path / "again")
    assert again == old and again.curve_complete is None
    assert json.loads((tmp_path / "again" / "summary.json").read_text())["lacks"] == old.lacks
    # a format-1 report that never abstains has a whole curve, known
    answered = Report.from_records([{**r, "answer": 0, "candidate": -1} for r in _records()], n_db=4)
    answered.save(tmp_path / "answered")
    _as_format_1(tmp_path / "answered")
    assert Report.load(tmp_path / "answered").curve_complete is True


def test_a_hand_edited_curve_complete_is_refused(tmp_path) -> None:
    Report.from_records(_records(np.full(4, -1)), n_db=4).save(tmp_path / "run")
    _rewrite_summary(tmp_path / "run", lambda s: s.__setitem__("curve_complete", True))
    with pytest.raises(ReportError, match="field curve_complete = True but the per-query data"):
        Report.load(tmp_path / "run")


def test_the_leaderboard_shows_whether_each_curve_is_whole(tmp_path) -> None:
    from placebench.leaderboard import leaderboard, to_markdown

    meta = {"localizer": {"name": "x"}, "dataset": {"name": "d", "fingerprint": "f"}}
    Report.from_records(_records(), n_db=4, metadata={**meta, "localizer": {"name": "whole"}}).save(tmp_path / "a")
    Report.from_records(_records(np.full(4, -1)), n_db=4,
                        metadata={**meta, "localizer": {"name": "cut"}}).save(tmp_path / "b")
    table = leaderboard([tmp_path])
    rows = {r.localizer: r for r in table.itertuples()}
    assert rows["whole"].curve_complete is True and rows["cut"].curve_complete is False
    assert "curve incomplete: 2 abstentions name no candidate" in rows["cut"].note
    assert "curve" not in rows["whole"].note
    text = to_markdown(table)
    assert "curve_complete" in text.splitlines()[0] and "| yes |" in text and "| no |" in text
