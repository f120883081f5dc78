"""A sweep through a Ray Client address (``ray://``): the token of a token-authenticated cluster travels with
the connection, and a refused connection says what to check.

The unit tests need no Ray; the ``slow`` one starts a real head node (``ray start --head --block`` in its own
process group, with a token in ``RAY_AUTH_TOKEN``, so Ray turns token authentication on) and runs
``placebench sweep`` against it from another process that holds the same token.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

import placebench.sweep.engine as engine


@pytest.fixture
def clean_auth_env(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    for name in (engine.AUTH_MODE_ENV, engine.TOKEN_ENV, engine.TOKEN_PATH_ENV):
        monkeypatch.setenv(name, "")  # recorded, so that whatever the code under test sets is undone after it
        monkeypatch.delenv(name)
    monkeypatch.setenv("HOME", str(tmp_path))
    return tmp_path


def test_a_client_address_with_a_token_at_hand_turns_token_mode_on(clean_auth_env: Path) -> None:
    token = clean_auth_env / ".ray" / "auth_token"
    token.parent.mkdir()
    token.write_text("0123456789abcdef")
    assert engine._client_auth("auto") is None  # not a client address: Ray finds its token by itself
    assert engine._client_auth("ray://head:10001") == f"token from {token}"
    assert os.environ[engine.AUTH_MODE_ENV] == "token"


def test_the_users_mode_and_a_missing_token_are_left_as_they_are(clean_auth_env: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    assert engine._client_auth("ray://head:10001").startswith("no token found")
    assert engine.AUTH_MODE_ENV not in os.environ
    (clean_auth_env / "empty").write_text("")
    monkeypatch.setenv(engine.TOKEN_PATH_ENV, str(clean_auth_env / "empty"))
    assert engine._client_auth("ray://head:10001").startswith("no token found")  # an empty file is no token
    monkeypatch.setenv(engine.TOKEN_ENV, "secret")
    assert engine._client_auth("ray://head:10001") == f"token from {engine.TOKEN_ENV}"
    monkeypatch.setenv(engine.AUTH_MODE_ENV, "disabled")
    assert engine._client_auth("ray://head:10001") == f"{engine.AUTH_MODE_ENV}=disabled (set by the user)"
    assert os.environ[engine.AUTH_MODE_ENV] == "disabled"


def test_a_client_timeout_names_the_token_and_the_port() -> None:
    hint = engine._connection_hint("ray://head:10001", ConnectionError("ray client connection timeout"))
    assert "ray get-auth-token" in hint and "~/.ray/auth_token" in hint and "port" in hint
    assert engine._connection_hint("auto", ConnectionError("timeout")) == ""
    assert engine._connection_hint("ray://head:10001", ValueError("bad address")) == ""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_a_sweep_through_ray_client_runs_every_cell_on_the_cluster(tmp_path: Path) -> None:
    pytest.importorskip("ray")
    ray_bin = Path(sys.executable).with_name("ray")
    if not ray_bin.exists():
        pytest.skip("the ray command is not installed beside this interpreter")
    import secrets

    # a cluster with token authentication: Ray 2.60 turns it on for `ray start` when a token is at hand
    token = secrets.token_hex(32)
    env = {**{k: v for k, v in os.environ.items() if not k.startswith("RAY_")}, "RAY_AUTH_TOKEN": token,
           "RAY_USAGE_STATS_ENABLED": "0"}
    gcs, client = _free_port(), _free_port()
    ray_tmp = tempfile.mkdtemp(prefix="pbray-", dir="/tmp")  # short: Ray's socket paths must fit AF_UNIX's 107 bytes
    log = (tmp_path / "head.log").open("w")
    head = subprocess.Popen([str(ray_bin), "start", "--head", "--block", "--num-cpus", "2", "--port", str(gcs),
                             "--ray-client-server-port", str(client), "--include-dashboard=false",
                             "--temp-dir", ray_tmp],
                            env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while True:  # the client server listens once the head is up
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", client)) == 0:
                    break
            try:  # wait on the head itself between tries: its death ends the wait at once
                head.wait(timeout=0.5)
            except subprocess.TimeoutExpired:
                if time.monotonic() < deadline:
                    continue
            pytest.fail(f"the Ray head did not start within 60 s (exit status {head.poll()}): "
                        f"{(tmp_path / 'head.log').read_text()[-2000:]}")
        spec = tmp_path / "grid.toml"
        spec.write_text('[fixed]\nenv = "placebench/Synthetic-v0"\n'
                        'env_args = { num_frames = 20, image_size = [32, 32] }\n'
                        '[axes]\nlocalizer = ["random", "pixel-nn"]\nseed = [0, 1]\n')
        out = tmp_path / "out"
        done = subprocess.run([sys.executable, "-m", "placebench.cli.main", "sweep", str(spec), "--out", str(out),
                               "--address", f"ray://127.0.0.1:{client}", "--no-progress"],
                              env=env, capture_output=True, text=True, timeout=240)
        assert done.returncode == 0, done.stderr[-2000:]
        state = json.loads((out / "sweep.json").read_text())
        assert state["engine"]["client_auth"] == "token from RAY_AUTH_TOKEN"
        assert [c["state"] for c in state["cells"]] == ["done"] * 4
        from placebench.report import Report

        for cell in state["cells"]:
            assert Report.load(out / cell["id"]).metadata["complete"] is True
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        log.close()
        shutil.rmtree(ray_tmp, ignore_errors=True)
