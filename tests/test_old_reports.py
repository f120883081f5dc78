"""Reports saved before ``unified`` ranked 20 rows (``ranking_k=20``) hold 5-row rankings: they still load,
keep their Recall@1/5, and state Recall@10/20 as undefined (null + reason; "-" on the leaderboard), never
a stand-in. A regression test: this worked when it was written."""

from __future__ import annotations

import csv
import io
import json
import math

from placebench.cli.main import main
from placebench.report import Report

ENV = ["--env", "placebench/Synthetic-v0", "--env-arg", "num_frames=40", "--env-arg", "image_size=[24, 32]",
       "--arg", "size=[12, 16]", "--arg", "patch=4", "--no-progress"]
SHALLOW_KS = ("recall_at_10_with_positive", "recall_at_10_all_queries", "recall_at_20_with_positive",
              "recall_at_20_all_queries")


def test_a_report_with_5_row_rankings_loads_and_states_recall_beyond_5_as_undefined(tmp_path, capsys):
    old, new = tmp_path / "old-5-rows", tmp_path / "new-20-rows"
    assert main(["run", "pixel-nn", *ENV, "--arg", "ranking_k=5", "--out", str(old)]) == 0
    assert main(["run", "pixel-nn", *ENV, "--arg", "ranking_k=20", "--out", str(new)]) == 0
    capsys.readouterr()
    shallow, deep = Report.load(old), Report.load(new)
    assert {len(r) for r in shallow.queries["ranking"]} == {5}
    for name in ("recall_at_1_with_positive", "recall_at_5_with_positive", "recall_at_1_all_queries",
                 "recall_at_5_all_queries"):  # the top 5 rows are the same: so are R@1 and R@5
        assert shallow.summary[name] == deep.summary[name], name
    misses = sum(1 for ranking, pos in zip(shallow.queries["ranking"], shallow.queries["positives"])
                 if pos and not set(ranking) & set(pos))
    assert misses > 0  # else R@10 would be decided by the 5 rows (every positive query hit in its top 5)
    for name in SHALLOW_KS:
        assert math.isnan(shallow.summary[name]) and not math.isnan(deep.summary[name]), name
        assert f"{misses} of {len(shallow)} queries rank fewer than" in shallow.undefined[name]
    on_disk = json.loads((old / "summary.json").read_text())
    assert all(on_disk["metrics"][n] is None for n in SHALLOW_KS) and set(SHALLOW_KS) <= set(on_disk["undefined"])

    metrics = "recall_at_1_with_positive,recall_at_5_with_positive,recall_at_10_with_positive," \
              "recall_at_20_with_positive"
    assert main(["leaderboard", str(old), str(new), "--metrics", metrics, "--format", "csv",
                 "--sort", "recall_at_1_with_positive"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    old_row = next(row for row in rows if row["run"].endswith("old-5-rows"))
    assert old_row["recall_at_10_with_positive"] == "" and old_row["recall_at_20_with_positive"] == ""
    assert float(old_row["recall_at_5_with_positive"]) == shallow.summary["recall_at_5_with_positive"]
    assert main(["leaderboard", str(old), "--metrics", metrics, "--sort", "recall_at_1_with_positive"]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "pixel-nn" in ln)
    assert line.count("| - |") == 1 and "| - | - |" in line  # R@10 and R@20: "-", not R@5 copied
