"""``placebench score``: predictions made elsewhere scored like a live run (placebench/scoring.py, predictions.py)."""

from __future__ import annotations

import json
import math
from collections import OrderedDict

import numpy as np
import pytest

from placebench.cli.main import main
from placebench.errors import PredictionsError, UnsafeFileError
from placebench.report import Report
from placebench.scoring import score_predictions

ENV = "placebench/Synthetic-v0"
KW = {"num_frames": 30, "image_size": (32, 48)}
NQ, NDB = 40, 30  # that route's query and database traverses


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        (isinstance(v, float) and math.isnan(v) and math.isnan(b[k])) or v == b[k] for k, v in a.items())


@pytest.fixture(scope="module")
def live() -> Report:
    import placebench
    from baselines.seqslam import SeqSLAMLocalizer

    # abstains where the uniqueness is low: the file holds answers, abstentions and rankings
    return placebench.evaluate(SeqSLAMLocalizer(min_uniqueness=1.05), ENV, progress=False, **KW)


def _write_csv(path, rows, header=("query", "match", "confidence", "ranking")) -> None:
    lines = [",".join(header)] + [",".join(str(v) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def _csv_from(report: Report, path) -> None:
    q = report.queries
    _write_csv(path, [(int(r.query), int(r.answer), repr(float(r.confidence)), int(r.candidate),
                       '"' + json.dumps(list(r.ranking)) + '"') for r in q.itertuples()],
               header=("query", "match", "confidence", "candidate", "ranking"))


def test_a_runs_own_answers_reproduce_its_metrics_exactly(live, tmp_path) -> None:
    assert (live.queries["answer"] == -1).any() and (live.queries["answer"] >= 0).any()
    assert (live.queries["candidate"] >= 0).any()  # abstentions that name their guess
    path = tmp_path / "pred.csv"
    _csv_from(live, path)
    scored = score_predictions(path, ENV, name="seqslam-elsewhere", env_kwargs=KW)
    assert _same(scored.summary, live.summary) and scored.undefined == live.undefined
    for col in ("query", "answer", "candidate", "confidence", "positives", "centre", "ranking", "outcome"):
        assert list(scored.queries[col]) == list(live.queries[col]), col
    info = scored.metadata["scored_from_predictions"]
    assert info["not_measured"] == ["causality", "latency"] and info["rows"] == len(live)
    assert "steps_ms" not in scored.metadata.get("timings", {})


def test_cli_writes_a_report_the_leaderboard_marks(live, tmp_path, capsys) -> None:
    from placebench.leaderboard import leaderboard

    path = tmp_path / "pred.csv"
    _csv_from(live, path)
    out = tmp_path / "runs" / "scored"
    args = ["score", str(path), "--env", ENV, "--env-arg", "num_frames=30", "--env-arg", "image_size=[32,48]",
            "--name", "elsewhere", "--out", str(out)]
    assert main(args) == 0
    loaded = Report.load(out)
    assert loaded.localizer == "elsewhere" and _same(loaded.summary, live.summary)
    table = leaderboard([tmp_path / "runs"])
    assert "scored from predictions (causality and latency not measured)" in table.loc[0, "note"]
    assert main(args) == 2  # the report is never overwritten without --overwrite
    assert "--overwrite" in capsys.readouterr().err


def test_a_score_matrix_gives_argmax_answers_and_rankings(tmp_path) -> None:
    rng = np.random.default_rng(0)
    scores = rng.random((NQ, NDB))
    path = tmp_path / "scores.npy"
    np.save(path, scores)
    report = score_predictions(path, ENV, name="matrix", env_kwargs=KW)
    assert list(report.queries["answer"]) == list(scores.argmax(axis=1))
    np.testing.assert_array_equal(report.queries["confidence"], scores.max(axis=1))
    assert list(report.queries.loc[3, "ranking"]) == list(np.argsort(-scores[3])[:20])


def _vprbench(path, n=NQ, n_db=NDB, vectors=None, extra=None) -> None:
    rng = np.random.default_rng(1)
    sim = rng.random((n, n_db)) if vectors is None else vectors
    data = np.empty(6, dtype=object)
    data[:] = [np.arange(n), sim.argmax(axis=1), sim.max(axis=1), sim, 0.25 if extra is None else extra, 0.004]
    np.save(path, data, allow_pickle=True)


def test_vprbench_file(tmp_path) -> None:
    path = tmp_path / "precomputed_data_corrected.npy"
    _vprbench(path)
    report = score_predictions(path, ENV, name="HOG (VPR-Bench)", format="vprbench", env_kwargs=KW)
    sim = np.load(path, allow_pickle=True)[3]
    assert list(report.queries["answer"]) == list(sim.argmax(axis=1))
    assert report.metadata["scored_from_predictions"]["reported_timings_s"] == {"encoding_mean": 0.25,
                                                                                "matching_mean": 0.004}


def test_vprbench_file_holding_anything_else_is_refused(tmp_path) -> None:
    path = tmp_path / "evil.npy"
    _vprbench(path, extra=OrderedDict(a=1))
    with pytest.raises(UnsafeFileError, match="OrderedDict"):
        score_predictions(path, ENV, name="x", format="vprbench", env_kwargs=KW)


# --- bad input: refused naming the row and the field ---------------------------------------------------
def _rows(n=NQ):
    return [(i, i % NDB, 0.5, "") for i in range(n)]


@pytest.mark.parametrize("edit, needle", [
    (lambda r: r.__setitem__(2, (40, 2, 0.5, "")), r"line 4: field 'query' = '40' is out of range: expected 0\.\.39"),
    (lambda r: r.pop(5), r"1 of 40 queries have no row \(missing field 'query' = \[5\]\)"),
    (lambda r: r.__setitem__(6, (5, 6, 0.5, "")), r"line 8: field 'query' = 5 is a duplicate: line 7"),
    (lambda r: r.__setitem__(0, (0, 0, "nan", "")), r"line 2: field 'confidence' = 'nan' is NaN"),
    (lambda r: r.__setitem__(1, (1, 30, 0.5, "")), r"line 3: field 'match' = '30' is out of range"),
    (lambda r: r.__setitem__(1, (1, 2.5, 0.5, "")), r"line 3: field 'match' = '2.5' is not an integer"),
    (lambda r: r.__setitem__(3, (3, 3, 0.5, '"[1, 1]"')), r"line 5: field 'ranking' .* repeats"),
    (lambda r: r.__setitem__(3, (3, 3, 0.5, '"[1, 99]"')), r"line 5: field 'ranking\[1\]' = 99 is out of range"),
])
def test_bad_csv_rows_are_refused_naming_row_and_field(tmp_path, edit, needle) -> None:
    rows = _rows()
    edit(rows)
    path = tmp_path / "bad.csv"
    _write_csv(path, rows)
    with pytest.raises(PredictionsError, match=needle):
        score_predictions(path, ENV, name="bad", env_kwargs=KW)


def test_candidate_column(tmp_path) -> None:
    path = tmp_path / "cand.csv"
    rows = [(i, -1, 0.1, 4) if i == 3 else (i, i % NDB, 0.5, "") for i in range(NQ)]
    _write_csv(path, rows, header=("query", "match", "confidence", "candidate"))
    report = score_predictions(path, ENV, name="cand", env_kwargs=KW)
    assert report.queries.loc[3, "answer"] == -1
    assert report.queries.loc[3, "candidate"] == 4 and report.queries.loc[2, "candidate"] == -1
    rows[4] = (4, 4, 0.5, 7)
    _write_csv(path, rows, header=("query", "match", "confidence", "candidate"))
    with pytest.raises(PredictionsError, match="line 6: field 'candidate' = '7' is given on a row that answers"):
        score_predictions(path, ENV, name="cand", env_kwargs=KW)


def test_bad_header_and_bad_arrays_are_refused(tmp_path) -> None:
    path = tmp_path / "hdr.csv"
    _write_csv(path, _rows(), header=("query", "answer", "confidence", "ranking"))
    with pytest.raises(PredictionsError, match=r"lacks the column\(s\) \['match'\].*unknown column\(s\) \['answer'\]"):
        score_predictions(path, ENV, name="x", env_kwargs=KW)
    matrix = np.random.default_rng(0).random((NQ, NDB))
    matrix[7, 3] = np.nan
    np.save(tmp_path / "nan.npy", matrix)
    with pytest.raises(PredictionsError, match=r"row 7: field 'scores\[3\]' = nan is NaN"):
        score_predictions(tmp_path / "nan.npy", ENV, name="x", env_kwargs=KW)
    np.save(tmp_path / "rows.npy", matrix[:-1])
    with pytest.raises(PredictionsError, match=r"the score matrix has 39 rows; the query traverse has 40"):
        score_predictions(tmp_path / "rows.npy", ENV, name="x", env_kwargs=KW)
    np.save(tmp_path / "short.npy", matrix[:, :NDB - 1])
    with pytest.raises(PredictionsError, match=r"row 0: field 'scores' = 'shape \(29,\)' has the wrong length"):
        score_predictions(tmp_path / "short.npy", ENV, name="x", env_kwargs=KW)
    _vprbench(tmp_path / "vpr.npy", n_db=NDB - 1)
    with pytest.raises(PredictionsError, match=r"row 0: field 'score vector \(entry 3\)' .* wrong length"):
        score_predictions(tmp_path / "vpr.npy", ENV, name="x", format="vprbench", env_kwargs=KW)


def test_the_protocol_is_always_full(tmp_path) -> None:
    from placebench.errors import EnvConfigError

    path = tmp_path / "p.csv"
    _write_csv(path, _rows())
    with pytest.raises(EnvConfigError, match="full protocol"):
        score_predictions(path, ENV, name="x", env_kwargs={**KW, "protocol": "random-starts"})
    with pytest.raises(PredictionsError, match="no such file"):
        score_predictions(tmp_path / "absent.csv", ENV, name="x", env_kwargs=KW)
