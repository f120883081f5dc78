"""Issue 21, item 11: every report folder, however odd its JSON, loads or raises a PlacebenchError naming it.

Hypothesis takes a valid saved report and replaces one field of ``metadata.json`` or ``summary.json`` (at any
depth) with random JSON (strings where numbers belong, lists where tables belong, deep nesting), keeping
``summary.json``'s hashes right so the change reaches the parsers; then :meth:`Report.load` must load or raise
a :class:`~placebench.errors.PlacebenchError`, and the leaderboard (``skip_invalid``) must rank the run or skip
it naming its folder. No other exception type may escape.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import warnings
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from placebench import leaderboard_table as LB
from placebench.errors import PlacebenchError
from placebench.report import Report
from tests import json_documents as documents

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                         HealthCheck.function_scoped_fixture])

json_values = documents.json_values(text_size=6, max_leaves=8,
                                    extra=(st.integers(-2, 5), st.just("$x^2$"), st.just(2**64 - 1)))


DEEP = "@@deep@@"


#: a JSON value, or ("deep", N): N nested lists, spliced into the file's text (no Python object is that deep)
odd_values = st.one_of(json_values, st.tuples(st.just("deep"), st.sampled_from([60, 900, 5000])))


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    recs = [{"episode": 0, "query": i, "answer": i if i % 3 else -1, "confidence": 0.1 * i,
             "ranking": [i, (i + 1) % 6], "positives": [i], "latency_s": 0.01, "centre": i} for i in range(6)]
    md = {"localizer": {"name": "toy", "config": {"k": 1}, "version": "1"},
          "dataset": {"name": "toyset", "fingerprint": "fp"}, "protocol": {"name": "full"},
          "env": {"id": "placebench/Synthetic-v0", "kwargs": {"protocol": "full"}}, "seed": 0}
    path = tmp_path_factory.mktemp("tpl") / "run"
    Report.from_records(recs, n_db=6, metadata=md, tolerance=0).save(path)
    return path


def _dumps(obj: object, depth: int) -> str:
    return json.dumps(obj).replace(json.dumps(DEEP), "[" * depth + "1" + "]" * depth)


def _write(run: Path, metadata: object, summary: object, depth: int) -> None:
    data = _dumps(metadata, depth).encode()
    (run / "metadata.json").write_bytes(data)
    if isinstance(summary, dict) and isinstance(summary.get("files"), dict) and \
            isinstance(summary["files"].get("metadata.json"), dict):
        summary["files"]["metadata.json"]["sha256"] = hashlib.sha256(data).hexdigest()
    (run / "summary.json").write_text(_dumps(summary, depth))


def _check(run: Path) -> None:
    try:
        Report.load(run)
    except PlacebenchError as exc:
        assert str(run) in str(exc), f"the error does not name the run's folder: {exc}"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            LB.leaderboard([run], skip_invalid=True)
        except PlacebenchError:
            pass
    for w in caught:
        if issubclass(w.category, LB.SkippedRunWarning):
            assert str(run) in str(w.message)


@SETTINGS
@given(data=st.data(), which=st.sampled_from(["metadata.json", "summary.json"]), value=odd_values)
def test_one_odd_field_loads_or_is_a_typed_error(template, data, which, value):
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "run"
        shutil.copytree(template, run)
        metadata = json.loads((run / "metadata.json").read_text())
        summary = json.loads((run / "summary.json").read_text())
        doc = metadata if which == "metadata.json" else summary
        path = data.draw(st.sampled_from(list(documents.paths(doc))))
        depth = value[1] if isinstance(value, tuple) else 0
        doc = documents.replaced(doc, path, DEEP if depth else value)
        if which == "metadata.json":
            metadata = doc
        else:
            summary = doc
        _write(run, metadata, summary, depth)
        _check(run)
