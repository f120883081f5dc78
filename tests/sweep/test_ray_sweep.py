"""``placebench sweep`` on a local Ray instance (``num_cpus=2``, started once for the module).

Tiny synthetic envs (20 frames of 32 x 32) and the ``random`` / ``pixel-nn`` localizers keep each cell well
under a second; the fault tests use the localizers of :mod:`placebench.sweep.testing`, named by
``module:attribute``.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

from placebench.cli.main import main  # noqa: E402
from placebench.report import Report  # noqa: E402
from placebench.sweep.engine import EngineConfig  # noqa: E402
from placebench.sweep.runner import run_sweep  # noqa: E402
from placebench.sweep.spec import load_spec, parse_spec  # noqa: E402
from placebench.sweep.state import SweepState  # noqa: E402

TINY = {"num_frames": 20, "image_size": [32, 32]}
TESTING = "placebench.sweep.testing"


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray instance for the module; the sweeps below find it initialised and use it."""
    if ray.is_initialized():
        ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             object_store_memory=200 * 1024 * 1024)
    yield
    ray.shutdown()


def files_stat(directory: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(directory)): (p.stat().st_ino, p.stat().st_mtime_ns)
            for p in sorted(directory.rglob("*")) if p.is_file()}


def sweep(spec_text: str, out: Path, **kwargs):
    spec_path = out.parent / f"{out.name}.toml"
    spec_path.write_text(spec_text)
    return run_sweep(load_spec(spec_path), out, EngineConfig(), progress=False, **kwargs)


def test_eight_cell_sweep_writes_every_report_the_state_and_the_leaderboard(grid: str, tmp_path: Path) -> None:
    out = tmp_path / "grid"
    result = sweep(grid, out)
    assert result.ok and len(result.ran) == 8 and result.resumed == []
    state = json.loads((out / "sweep.json").read_text())
    assert state["counts"] == {"done": 8, "failed": 0, "running": 0, "pending": 0}
    assert state["engine"]["name"] == "ray" and state["engine"]["ray_version"] == ray.__version__
    assert state["engine"]["resources"]["CPU"] == 2.0 and state["driver"]["finished"]
    for entry in state["cells"]:
        report = Report.load(out / entry["id"])
        assert report.metadata["sweep"] == {"cell": entry["id"], "spec": entry["cell"]}
        assert report.metadata["env"]["kwargs"]["preset"] == entry["cell"]["env_args"]["preset"]
        assert entry["timings"]["wall_s"] > 0 and entry["metrics"]["max_f1"] == report.summary["max_f1"]
    board = (out / "leaderboard.md").read_text()
    # `seed` is the reset seed: under the `full` protocol the two seeds' cells are byte-identical twins, one
    # row each (2 localizers x 2 presets) with the twin counted as a duplicate, not as a second run
    assert board.count("pixel-nn") >= 2 and board.count("| random |") == 2
    assert board.count("1 byte-identical duplicate run(s) folded in, not counted") == 4
    assert (out / "leaderboard.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_reruns_only_the_missing_partial_or_incomplete_reports(grid: str, tmp_path: Path) -> None:
    out = tmp_path / "grid"
    first = sweep(grid, out)
    ids = [c.id for c in load_spec(out.parent / "grid.toml").cells]
    assert sorted(first.ran) == sorted(ids)
    deleted, torn, incomplete = ids[1], ids[4], ids[6]
    import shutil

    shutil.rmtree(out / deleted)
    (out / torn / "queries.csv").write_text("episode,step\n")  # a torn file: its SHA-256 no longer matches
    report = Report.load(out / incomplete)
    report.metadata["complete"] = False  # a run that says it did not finish
    report.save(out / incomplete)
    untouched = {i: files_stat(out / i) for i in ids if i not in (deleted, torn, incomplete)}
    second = sweep(grid, out)
    assert sorted(second.ran) == sorted([deleted, torn, incomplete])
    assert sorted(second.resumed) == sorted(untouched)
    for cell_id, before in untouched.items():
        assert files_stat(out / cell_id) == before  # same inodes, same mtimes: not rewritten
    for cell_id in (deleted, torn, incomplete):
        assert Report.load(out / cell_id).metadata.get("complete") is not False
    state = SweepState.load(out)
    assert state.counts()["done"] == 8 and sum(c["resumed"] for c in state.data["cells"]) == 5


def test_a_cell_that_raises_fails_and_the_others_finish(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "faulty.toml"
    spec.write_text(f'[fixed]\nenv_args = {{ num_frames = 20, image_size = [32, 32] }}\n'
                    f'[axes]\nlocalizer = ["random", "{TESTING}:FailingLocalizer", "pixel-nn"]\n')
    out = tmp_path / "faulty"
    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 1
    captured = capsys.readouterr()
    state = SweepState.load(out)
    failed = [c for c in state.data["cells"] if c["state"] == "failed"]
    assert len(failed) == 1 and failed[0]["cell"]["localizer"].endswith(":FailingLocalizer")
    assert "SweepTestError" in failed[0]["error"] and "fails at build, as asked" in failed[0]["error"]
    assert f"failed {failed[0]['id']}" in captured.err
    assert state.counts()["done"] == 2
    assert main(["sweep", "--status", str(out)]) == 1
    status = capsys.readouterr().out
    assert "3 cells: 2 done, 0 running, 1 failed, 0 pending" in status and failed[0]["id"] in status


def test_a_killed_worker_is_retried_and_the_cell_done(tmp_path: Path) -> None:
    marker = tmp_path / "killed-once"
    spec = (f'[fixed]\nlocalizer = "{TESTING}:KillOnceLocalizer"\nargs = {{ marker = "{marker}" }}\n'
            f'env_args = {{ num_frames = 20, image_size = [32, 32] }}\n')
    result = sweep(spec, tmp_path / "retry")
    assert result.ok and len(result.ran) == 1
    assert marker.is_file() and int(marker.read_text()) != os.getpid()  # the first attempt's worker died
    assert Report.load(tmp_path / "retry" / result.ran[0]).metadata["sweep"]["cell"] == result.ran[0]


def test_a_worker_that_dies_on_every_attempt_is_marked_failed(tmp_path: Path) -> None:
    marker = tmp_path / "killed-once"
    spec = (f'[fixed]\nenv_args = {{ num_frames = 20, image_size = [32, 32] }}\n[axes]\n'
            f'localizer = ["{TESTING}:KillOnceLocalizer"]\nseed = [0, 1]\n'
            f'[fixed.args]\nmarker = "{marker}"\n')
    out = tmp_path / "noretry"
    out.parent.joinpath("noretry.toml").write_text(spec)
    result = run_sweep(load_spec(out.parent / "noretry.toml"), out, EngineConfig(max_retries=0, max_parallel=1),
                       progress=False)
    # the first cell's only attempt kills its worker; the second finds the marker and finishes
    assert len(result.failed) == 1 and len(result.ran) == 1
    error = next(iter(result.failed.values()))
    assert "WorkerCrashedError" in error and "1 attempt(s)" in error


@pytest.mark.parametrize("signal_name", ["SIGKILL", "SIGINT"])
def test_a_driver_killed_mid_sweep_loses_nothing_and_the_rerun_completes(tmp_path: Path, signal_name: str,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    pid_file = tmp_path / "driver.pid"
    spec = tmp_path / "killdriver.toml"
    spec.write_text(f'[fixed]\nlocalizer = "{TESTING}:KillProcessLocalizer"\n'
                    f'env_args = {{ num_frames = 20, image_size = [32, 32] }}\n'
                    f'[fixed.args]\npid_file = "{pid_file}"\nsignal_name = "{signal_name}"\n'
                    f'[axes]\n"args.kill" = [false, true]\nreset_seed = [0, 1]\n')
    out = tmp_path / "killdriver"
    cmd = [sys.executable, "-m", "placebench.cli.main", "sweep", str(spec), "--out", str(out), "--num-cpus", "2",
           "--max-parallel", "1", "--no-progress"]
    # SIGINT at its default in the driver: a shell runs background jobs (a CI script started with `&`) with
    # SIGINT ignored, and a child inherits that, so the Ctrl-C would never arrive
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env={**os.environ},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    pid_file.write_text(str(proc.pid))  # the cell with kill = true SIGKILLs this process
    _, err = proc.communicate(timeout=240)
    state = SweepState.load(out)
    cells = load_spec(spec).cells
    if signal_name == "SIGKILL":
        assert proc.returncode == -signal.SIGKILL, err.decode()[-2000:]
        assert state.cell(cells[2].id)["state"] == "running"  # what was in flight when it died
        main(["sweep", "--status", str(out)])
        assert "interrupted: the driver (pid" in capsys.readouterr().out
    else:  # Ctrl-C: a clean exit that says how to resume, nothing left marked running
        assert proc.returncode == 130, err.decode()[-2000:]
        assert "rerun the same command to resume" in err.decode()
        assert state.counts()["running"] == 0 and state.cell(cells[2].id)["state"] == "pending"
    survivors = [c.id for c in cells[:2]]  # kill = false, run first (grid order, one at a time)
    assert [state.cell(i)["state"] for i in survivors] == ["done", "done"]
    before = {i: files_stat(out / i) for i in survivors}
    for i in survivors:
        Report.load(out / i)
    assert main(["sweep", str(spec), "--out", str(out), "--no-progress"]) == 0
    after = SweepState.load(out)
    assert after.counts()["done"] == 4 and after.data["driver"]["finished"]
    assert {i: files_stat(out / i) for i in survivors} == before
    # the reports written before the kill are kept (the killing cell's worker may even have finished its own)
    assert set(survivors) <= {c["id"] for c in after.data["cells"] if c["resumed"]}


def test_workers_get_the_threads_of_their_cpus(tmp_path: Path) -> None:
    spec = parse_spec({"fixed": {"localizer": "random", "env_args": dict(TINY)}}, source="threads")
    result = run_sweep(spec, tmp_path / "threads", EngineConfig(cpus_per_cell=2), progress=False)
    machine = Report.load(tmp_path / "threads" / result.ran[0]).metadata["machine"]
    assert machine["threads"] == {"OMP_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}
    again = run_sweep(spec, tmp_path / "threads", EngineConfig(), progress=False)
    assert again.resumed == result.ran and again.ran == []
    forced = run_sweep(spec, tmp_path / "threads", EngineConfig(), overwrite=True, progress=False)
    assert forced.ran == result.ran and forced.resumed == []


@contextlib.contextmanager
def one_thread():
    import faiss
    import torch
    from threadpoolctl import threadpool_limits

    before = torch.get_num_threads(), faiss.omp_get_max_threads()
    torch.set_num_threads(1)
    faiss.omp_set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(before[0])
        faiss.omp_set_num_threads(before[1])


def test_sharded_extraction_equals_the_unsharded_build(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    import gymnasium

    from baselines.unified.localizer import UnifiedLocalizer

    small = {"weights": "random", "num_clusters": 8, "input_size": 32, "cluster_iterations": 10,
             "progress": False, "batch_size": 4}
    sharded_cache = tmp_path / "sharded"
    args = [f"--arg={k}={json.dumps(v)}" for k, v in small.items()]
    assert main(["extract", "unified", "--env-arg", "num_frames=20", "--env-arg", "image_size=[32, 32]",
                 *args, f"--arg=cache_dir={json.dumps(str(sharded_cache))}", "--shards", "3"]) == 0
    stored = sorted(sharded_cache.glob("unified-*.npy"))
    assert len(stored) == 1
    database = gymnasium.make("placebench/Synthetic-v0", **TINY).unwrapped.database
    reuse = UnifiedLocalizer(cache_dir=sharded_cache, **small)
    reuse.build(database)
    assert reuse.extracted == 0 and sorted(reuse.cache_hits) == ["clusters", "descriptors"]
    plain = UnifiedLocalizer(cache_dir=tmp_path / "plain", **small)
    with one_thread():  # what each shard task ran with (--cpus-per-shard 1): float sums depend on threads
        plain.build(database)
    assert plain.extracted > 0
    (unsharded,) = sorted((tmp_path / "plain").glob("unified-*.npy"))
    assert unsharded.name == stored[0].name  # the same cache key: same model fit, same database
    assert np.array_equal(np.load(stored[0]), np.load(unsharded))


def test_sweep_option_extracts_sharded_before_the_cells(tmp_path: Path) -> None:
    spec = parse_spec({"fixed": {"localizer": "pixel-nn", "env_args": dict(TINY)}, "axes": {"seed": [0, 1]}},
                      source="shards")
    result = run_sweep(spec, tmp_path / "shards", EngineConfig(), shards=2, progress=False)
    assert result.ok and len(result.ran) == 2
    (info,) = result.extraction  # two cells, one database: one extraction, skipped (pixel-nn has no protocol)
    assert "does not implement the sharded extraction protocol" in info["skipped"]
