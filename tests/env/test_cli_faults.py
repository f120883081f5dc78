"""Issue 14: ``placebench run`` never loses work and fails in plain words.

Bad ``--out`` folders and existing reports fail before anything is built; a localizer that raises (or
calls ``sys.exit``), or a Ctrl-C, ends the run with one line and a non-zero status and keeps the frames
scored so far as a partial report, which the leaderboard ranks only when asked.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

from placebench import Answer, Localizer, registry
from placebench.cli.main import main
from placebench.leaderboard import leaderboard
from placebench.report import Report

SYNTH = ["--env", "placebench/Synthetic-v0", "--env-arg", "num_frames=12", "--env-arg", "image_size=[24, 32]",
         "--no-progress"]


class Flaky(Localizer):
    """Answers 0 until frame ``fail_at`` of episode ``episode`` (counted over the run), then raises ``error``
    in ``where`` (``localize`` or ``build``)."""

    name = "flaky"
    built = 0

    def __init__(self, fail_at: int = 5, error: str = "ValueError", where: str = "localize") -> None:
        self.fail_at, self.error, self.where, self.t = fail_at, error, where, 0

    def _raise(self) -> None:
        if self.error == "SystemExit":
            sys.exit(3)
        if self.error == "KeyboardInterrupt":
            raise KeyboardInterrupt
        raise {"ValueError": ValueError, "RuntimeError": RuntimeError}[self.error]("boom")

    def build(self, database) -> None:
        Flaky.built += 1
        if self.where == "build":
            self._raise()

    def localize(self, observation) -> Answer:
        if self.t == self.fail_at:
            self._raise()
        self.t += 1
        return Answer(0, 0.5)


@pytest.fixture
def flaky(monkeypatch: pytest.MonkeyPatch) -> type[Flaky]:
    """Register ``flaky`` beside the installed localizers (entry points come from installed metadata)."""
    real = registry.localizer_factory
    monkeypatch.setattr(registry, "localizer_factory", lambda name: Flaky if name == "flaky" else real(name))
    Flaky.built = 0
    return Flaky


def _err_lines(capsys: pytest.CaptureFixture[str]) -> list[str]:
    return capsys.readouterr().err.strip().splitlines()


# --- 1. --out is checked before anything is built --------------------------------------------------------
def test_bad_out_fails_before_anything_is_built(tmp_path, capsys, flaky):
    a_file = tmp_path / "file.txt"
    a_file.write_text("not a folder")
    cases = [(a_file, "is a file"), (a_file / "sub", "which is a file"), (Path("/proc/placebench-run"), "cannot write")]
    for out, needle in cases:
        assert main(["run", "flaky", *SYNTH, "--out", str(out)]) == 2
        lines = _err_lines(capsys)
        assert len(lines) == 1 and lines[0].startswith("placebench run: error: --out ") and needle in lines[0], lines
    assert flaky.built == 0 and a_file.read_text() == "not a folder"


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into a read-only folder")
def test_unwritable_out_folder_fails_before_the_run(tmp_path, capsys, flaky):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        assert main(["run", "flaky", *SYNTH, "--out", str(locked / "run")]) == 2
    finally:
        locked.chmod(0o755)
    assert "cannot write" in capsys.readouterr().err and flaky.built == 0


def test_an_empty_out_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "random", *SYNTH, "--out", ""])
    assert exc.value.code == 2 and "--out: expected a directory, got an empty path" in capsys.readouterr().err


# --- 2. an existing report is replaced only with --overwrite ---------------------------------------------
def test_an_existing_report_is_not_replaced_without_overwrite(tmp_path, capsys, flaky):
    out = tmp_path / "run"
    assert main(["run", "random", *SYNTH, "--out", str(out)]) == 0
    before = (out / "summary.json").read_bytes()
    capsys.readouterr()
    assert main(["run", "flaky", *SYNTH, "--out", str(out)]) == 2
    lines = _err_lines(capsys)
    assert lines == [f"placebench run: error: --out {str(out)!r} already holds a report; pass --overwrite to "
                     "replace it, or choose another folder"]
    assert flaky.built == 0 and (out / "summary.json").read_bytes() == before
    assert main(["run", "random", *SYNTH, "--reset-seed", "4", "--out", str(out), "--overwrite"]) == 0
    assert Report.load(out).metadata["protocol"]["reset_seed"] == 4


# --- 3. a localizer that raises, sys.exit, Ctrl-C: one line, non-zero status, the frames kept -------------
def test_a_localizer_that_raises_keeps_the_frames_scored(tmp_path, capsys, flaky):
    out = tmp_path / "run"
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=5", "--out", str(out)]) == 1
    lines = _err_lines(capsys)
    assert lines[0] == ("placebench run: error: flaky raised ValueError at episode 0, frame 5: boom "
                        "(--debug shows the traceback)")
    assert "Traceback" not in "\n".join(lines) and "partial report" in lines[1] and str(out) in lines[1]
    partial = Report.load(out)
    assert len(partial) == 5 and not partial.complete
    assert partial.metadata["incomplete"] == {"reason": "error", "phase": "localize", "error": "ValueError: boom",
                                              "episode": 0, "frame": 5, "frames_scored": 5}
    assert partial.metadata["localizer"]["args"] == {"fail_at": 5}


def test_debug_shows_the_traceback(tmp_path, capsys, flaky):
    for argv in (["--debug", "run", "flaky", *SYNTH], ["run", "flaky", *SYNTH, "--debug"]):
        out = tmp_path / str(len(argv)) / argv[0]
        assert main([*argv, "--out", str(out)]) == 1
        err = capsys.readouterr().err
        assert "Traceback" in err and 'raise {"ValueError"' in err and "(--debug" not in err
        assert err.strip().splitlines()[-2].startswith("placebench run: error: flaky raised ValueError")


def test_build_failure_is_one_line_and_writes_nothing(tmp_path, capsys, flaky):
    out = tmp_path / "run"
    assert main(["run", "flaky", *SYNTH, "--arg", "where=build", "--arg", "error=RuntimeError",
                 "--out", str(out)]) == 1
    assert _err_lines(capsys) == [
        "placebench run: error: flaky raised RuntimeError in build(): boom (--debug shows the traceback)",
        "placebench run: no frame was scored, so no report was written"]
    assert not out.exists()


def test_sys_exit_inside_localize_is_a_localizer_error(tmp_path, capsys, flaky):
    out = tmp_path / "run"
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=2", "--arg", "error=SystemExit", "--out", str(out)]) == 1
    assert _err_lines(capsys)[0] == ("placebench run: error: flaky raised SystemExit at episode 0, frame 2: "
                                     "sys.exit(3) (--debug shows the traceback)")
    assert len(Report.load(out)) == 2


def test_ctrl_c_keeps_the_frames_and_exits_130(tmp_path, capsys, flaky):
    out = tmp_path / "run"
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=4", "--arg", "error=KeyboardInterrupt",
                 "--out", str(out)]) == 130
    lines = _err_lines(capsys)
    assert lines[0] == "placebench run: interrupted (Ctrl-C) at episode 0, frame 4" and "partial report" in lines[1]
    partial = Report.load(out)
    assert len(partial) == 4 and partial.metadata["incomplete"]["reason"] == "interrupted"


def test_a_vector_run_names_the_failing_stream(tmp_path, capsys, flaky):
    out = tmp_path / "run"
    assert main(["run", "flaky", *SYNTH, "--num-envs", "2", "--episodes", "2", "--arg", "fail_at=3",
                 "--out", str(out)]) == 1
    line = _err_lines(capsys)[0]
    assert line.startswith("placebench run: error: flaky raised ValueError at episode 0, frame 3: boom")
    assert len(Report.load(out)) == 3 + 3  # both streams scored frames 0-2 before stream 0 raised


def test_a_failed_overwrite_keeps_the_earlier_report(tmp_path, capsys, flaky):
    out = tmp_path / "run"
    assert main(["run", "random", *SYNTH, "--out", str(out)]) == 0
    before = Report.load(out)
    capsys.readouterr()
    assert main(["run", "flaky", *SYNTH, "--out", str(out), "--overwrite"]) == 1
    note = _err_lines(capsys)[1]
    sibling = Path(str(out.resolve()) + ".incomplete")
    assert f"saved to {sibling}" in note and f"{out} keeps its earlier report" in note
    assert Report.load(out) == before and len(Report.load(sibling)) == 5


# --- the leaderboard ranks a partial report only when asked -----------------------------------------------
def test_the_leaderboard_refuses_incomplete_runs_unless_asked(tmp_path, capsys, flaky):
    assert main(["run", "random", *SYNTH, "--out", str(tmp_path / "runs" / "random")]) == 0
    assert main(["run", "flaky", *SYNTH, "--out", str(tmp_path / "runs" / "flaky")]) == 1
    capsys.readouterr()
    assert main(["leaderboard", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert "1 run(s) are incomplete and are not ranked" in err and "flaky" in err and "--include-incomplete" in err
    assert main(["leaderboard", str(tmp_path / "runs"), "--include-incomplete"]) == 0
    assert "incomplete: 5 frames, stopped at episode 0, frame 5 (ValueError: boom)" in capsys.readouterr().out
    with pytest.raises(Exception, match="incomplete"):
        leaderboard([tmp_path / "runs"])
    table = leaderboard([tmp_path / "runs"], include_incomplete=True)
    assert sorted(table["localizer"]) == ["flaky", "random"]


# --- 6. constructor and argument errors are one line ------------------------------------------------------
@pytest.mark.parametrize(("argv", "needle"), [
    (["pixel-nn", *SYNTH, "--arg", "size=[0,0]"],
     "pixel-nn: size must be 2 integers >= 1, got list [0, 0]"),
    (["pixel-nn", *SYNTH, "--arg", "size=[32, 64"], "--arg size: '[32, 64' is neither JSON"),
    (["random", "--env", "placebench/Synthetic-v0", "--env-arg", "image_size=16"],
     "image_size must be (H, W), two integers, got int 16"),
    (["random", "--env", "CartPole-v1"], "is it a placebench environment?"),
])
def test_constructor_errors_are_one_line(tmp_path, capsys, argv, needle):
    assert main(["run", *argv, "--out", str(tmp_path / "x")]) == 2
    lines = _err_lines(capsys)
    assert len(lines) == 1 and lines[0].startswith("placebench run: error: ") and needle in lines[0], lines
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize(("flag", "value", "needle"), [
    ("--seed", "-1", "argument --seed: expected an integer >= 0, got -1"),
    ("--num-envs", "0", "argument --num-envs: expected an integer >= 1, got 0"),
    ("--episodes", "0", "argument --episodes: expected an integer >= 1, got 0"),
])
def test_bad_numbers_are_usage_errors(tmp_path, capsys, flag, value, needle):
    with pytest.raises(SystemExit) as exc:
        main(["run", "random", *SYNTH, flag, value, "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and needle in capsys.readouterr().err


def test_an_unexpected_error_is_one_line_with_exit_status_1(tmp_path, capsys, monkeypatch):
    from placebench.cli import run as run_command

    def broken(args):
        raise OSError("disk on fire")

    monkeypatch.setattr(run_command, "run", broken)
    assert main(["run", "random", *SYNTH, "--out", str(tmp_path / "x")]) == 1
    assert _err_lines(capsys) == ["placebench run: error: unexpected OSError: disk on fire "
                                  "(--debug shows the traceback)"]


# --- 7. the oracle is told the run's environment ----------------------------------------------------------
def test_oracle_needs_only_the_env(tmp_path):
    out = tmp_path / "oracle"
    assert main(["run", "oracle", *SYNTH, "--env-arg", "episode_length=4", "--protocol", "random-starts",
                 "--episodes", "2", "--out", str(out)]) == 0
    report = Report.load(out)
    assert report.summary["precision"] == 1.0 and report.summary["recall"] == 1.0 and len(report) == 8
    assert report.metadata["localizer"]["bound_environment"] is True


# --- 4. the finished run's report is never lost when --out refuses the save ------------------------------
def _refuse_writes(monkeypatch: pytest.MonkeyPatch, *folders: Path, everywhere: bool = False,
                   code: str = "ENOSPC") -> None:
    """Make every atomic write into ``folders`` (or into any folder) fail with ``errno.<code>`` (ENOSPC: a
    full disk; EACCES / EROFS: a folder made read-only after the run started)."""
    import errno

    from placebench import atomic

    real = atomic.atomic_write
    refused = {f.resolve() for f in folders}

    def write(path, data):
        folder = Path(path).resolve().parent
        if everywhere or any(f == folder or f in folder.parents for f in refused):
            raise OSError(getattr(errno, code), os.strerror(getattr(errno, code)), str(path))
        return real(path, data)

    monkeypatch.setattr(atomic, "atomic_write", write)


@pytest.fixture
def system_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The system temp folder of the test: where the fallback folder goes."""
    import tempfile

    folder = tmp_path / "system-tmp"
    folder.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def _fallbacks(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if "placebench-unsaved-" in p.name)


def test_a_full_disk_at_the_end_saves_the_report_elsewhere(tmp_path, capsys, flaky, monkeypatch, system_tmp):
    import json
    import subprocess

    expected = tmp_path / "expected"
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=99", "--out", str(expected)]) == 0
    capsys.readouterr()
    out = tmp_path / "run"
    _refuse_writes(monkeypatch, out)
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=99", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    [fallback] = _fallbacks(system_tmp)
    assert len(lines) == 1 and "Traceback" not in captured.err, lines
    assert lines[0].startswith(f"placebench run: error: the report could not be saved to {out} (ENOSPC: No space "
                               f"left on device ({out / 'queries.csv'})); it was saved instead to {fallback} "), lines
    assert "precision" in captured.out  # the figures are printed whatever happens to the save
    assert not (out / "summary.json").exists()
    rescued = Report.load(fallback)
    want = Report.load(expected)
    assert json.dumps(rescued.summary, sort_keys=True) == json.dumps(want.summary, sort_keys=True)  # NaN == NaN
    assert rescued.undefined == want.undefined and len(rescued) == len(want) and rescued.complete
    assert rescued.metadata["localizer"]["args"] == {"fail_at": 99}
    monkeypatch.undo()  # the disk has room again: the printed command moves the report into place
    move = lines[0].split("move it there with: ", 1)[1]
    subprocess.run(move, shell=True, check=True)
    assert Report.load(out) == rescued


@pytest.mark.parametrize(("code", "text"), [("EACCES", "Permission denied"), ("EROFS", "Read-only file system")])
def test_a_folder_made_unwritable_saves_the_report_elsewhere(tmp_path, capsys, flaky, monkeypatch, system_tmp,
                                                             code, text):
    out = tmp_path / "run"
    _refuse_writes(monkeypatch, out, code=code)
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=99", "--out", str(out)]) == 1
    [line] = _err_lines(capsys)
    [fallback] = _fallbacks(system_tmp)
    assert f"could not be saved to {out} ({code}: {text}" in line and f"saved instead to {fallback}" in line
    assert len(Report.load(fallback)) == 21


def test_a_folder_locked_by_another_writer_saves_the_report_elsewhere(tmp_path, capsys, flaky, system_tmp):
    from placebench.atomic import folder_lock

    out = tmp_path / "run"
    with folder_lock(out):  # another writer holds --out while the run ends
        assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=99", "--out", str(out)]) == 1
    lines = _err_lines(capsys)
    [fallback] = _fallbacks(system_tmp)
    assert len(lines) == 1 and "FolderLockedError" in lines[0] and f"saved instead to {fallback}" in lines[0]
    assert len(Report.load(fallback)) == 21


def test_the_report_goes_beside_out_when_the_temp_folder_refuses_it_too(tmp_path, capsys, flaky, monkeypatch,
                                                                         system_tmp):
    out = tmp_path / "run"
    _refuse_writes(monkeypatch, out, system_tmp)
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=99", "--out", str(out)]) == 1
    [fallback] = _fallbacks(tmp_path)
    assert fallback.name.startswith("run.placebench-unsaved-") and _fallbacks(system_tmp) == []
    assert f"saved instead to {fallback}" in _err_lines(capsys)[0] and len(Report.load(fallback)) == 21


def test_when_no_folder_takes_the_report_its_summary_is_printed(tmp_path, capsys, flaky, monkeypatch, system_tmp):
    import json

    out = tmp_path / "run"
    _refuse_writes(monkeypatch, everywhere=True)
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=99", "--out", str(out)]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "nor to a fallback folder" in lines[0] and "summary follows on stdout" in lines[0]
    summary = json.loads(captured.out.strip().splitlines()[-1])
    assert summary["localizer"] == "flaky" and summary["n_rows"] == 21 and set(summary["metrics"]) >= {"max_f1"}
    assert _fallbacks(system_tmp) == [] and _fallbacks(tmp_path) == []  # no empty fallback folder left behind


def test_a_partial_report_that_out_refuses_is_saved_elsewhere(tmp_path, capsys, flaky, monkeypatch, system_tmp):
    out = tmp_path / "run"
    _refuse_writes(monkeypatch, out)
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=5", "--out", str(out)]) == 1
    lines = _err_lines(capsys)
    [fallback] = _fallbacks(system_tmp)
    assert lines[0].startswith("placebench run: error: flaky raised ValueError at episode 0, frame 5: boom")
    assert lines[1].startswith("placebench run: 5 frames were scored before it, but the report could not be saved "
                               f"to {out} (ENOSPC") and f"saved instead to {fallback}" in lines[1]
    partial = Report.load(fallback)
    assert len(partial) == 5 and not partial.complete


def test_ctrl_c_during_the_final_save_still_keeps_the_report(tmp_path, capsys, flaky, monkeypatch, system_tmp):
    from placebench import atomic

    out = tmp_path / "run"
    real = atomic.atomic_write

    def interrupted(path, data):
        if Path(path).resolve().parent == out.resolve():
            raise KeyboardInterrupt
        return real(path, data)

    monkeypatch.setattr(atomic, "atomic_write", interrupted)
    assert main(["run", "flaky", *SYNTH, "--arg", "fail_at=99", "--out", str(out)]) == 130
    lines = _err_lines(capsys)
    [fallback] = _fallbacks(system_tmp)
    assert lines[0] == f"placebench run: interrupted (Ctrl-C) while saving the report to {out}"
    assert lines[1].startswith(f"placebench run: the report could not be saved to {out} (interrupted by Ctrl-C); "
                               f"it was saved instead to {fallback}")
    assert len(Report.load(fallback)) == 21 and not (out / "summary.json").exists()
