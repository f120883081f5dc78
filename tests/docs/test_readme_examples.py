"""The README's ``evaluate`` example runs as written, and the localizer it defines passes the contract checker."""

from __future__ import annotations

import math
import re
from pathlib import Path

import placebench

README = Path(__file__).resolve().parents[2] / "README.md"


def _evaluate_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Evaluating a localizer"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_evaluate_example_runs_and_prints_three_metrics(capsys) -> None:
    code = _evaluate_example()
    assert len(code.strip().splitlines()) <= 20  # the front page's example stays short
    namespace: dict = {"__name__": "__readme__"}
    exec(compile(code, "README.md (evaluate example)", "exec"), namespace)
    printed = [float(x) for x in capsys.readouterr().out.split()]
    assert len(printed) == 3 and all(0.0 <= x <= 1.0 and not math.isnan(x) for x in printed)
    report = namespace["report"]
    assert report.summary["precision"] == printed[0] and len(report.queries) > 0
    placebench.check_localizer(namespace["MeanColour"]())  # what the README says to run next
