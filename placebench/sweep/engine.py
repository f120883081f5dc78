"""The Ray engine: a sweep's cells as Ray tasks, on a local instance (default) or an existing cluster.

Ray is imported only here, lazily (:func:`ray_module`): without it ``placebench sweep`` says in one line how
to install it. :func:`start_engine` connects (``address=None``: a new local instance sized by ``num_cpus``;
``"auto"`` or ``"ray://host:port"``: an existing cluster; a Ray already initialised in this process is used
as it is). :func:`run_cells` submits the cells, at most ``max_parallel`` at a time, each as a task asking
for ``cpus_per_cell`` CPUs whose worker limits its thread pools to that count
(:func:`placebench.thread_pools.configure_threads`). Ray retries a task whose worker process dies (killed,
out of memory, node lost) up to ``max_retries`` times; an exception raised by the cell's own code is not
retried (it would fail again) and marks the cell failed.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from placebench.errors import PlacebenchError
from placebench.sweep.cells import Cell

__all__ = ["INSTALL_HINT", "EngineConfig", "RayNotInstalledError", "SweepEngineError", "ray_module", "run_cells",
           "start_engine", "stop_engine"]

INSTALL_HINT = "placebench sweep needs Ray, which is not installed: pip install 'placebench[ray]'"


class RayNotInstalledError(PlacebenchError, ImportError):
    """Ray is not installed (the message says how to install it)."""


class SweepEngineError(PlacebenchError, RuntimeError):
    """The engine cannot start or be reached (bad address, resources the cluster does not have)."""


def ray_module(address: str | None = None) -> Any:
    """``import ray``, or :class:`RayNotInstalledError` with the install command. Give the ``address`` the
    sweep will connect to when this is the first import: a Ray Client address may need the token mode set
    first (:func:`_client_auth`), which Ray reads once, at import."""
    if address is not None and address not in _AUTH and "ray" not in sys.modules:
        _AUTH[address] = _client_auth(address)
    try:
        import ray
    except ImportError:
        raise RayNotInstalledError(INSTALL_HINT) from None
    return ray


@dataclass(frozen=True)
class EngineConfig:
    """How cells are run.

    Attributes:
        address: ``None`` starts a local Ray instance in this process; ``"auto"`` or ``"ray://host:port"``
            (or ``host:port``) joins an existing cluster.
        num_cpus: CPUs of the local instance (default: all of this machine's); not used with ``address``.
        cpus_per_cell: Ray ``num_cpus`` of each cell's task, and the thread count its worker gets.
        max_parallel: cells submitted at once (default: the cluster's CPUs // ``cpus_per_cell``).
        max_retries: retries of a cell whose worker died before it is marked failed.
    """

    address: str | None = None
    num_cpus: int | None = None
    cpus_per_cell: int = 1
    max_parallel: int | None = None
    max_retries: int = 2

    def __post_init__(self) -> None:
        for name in ("num_cpus", "max_parallel"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise SweepEngineError(f"{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.cpus_per_cell, bool) or not isinstance(self.cpus_per_cell, int) or self.cpus_per_cell < 1:
            raise SweepEngineError(f"cpus_per_cell must be an integer >= 1, got {self.cpus_per_cell!r}")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise SweepEngineError(f"max_retries must be an integer >= 0, got {self.max_retries!r}")
        if self.address is not None and self.num_cpus is not None:
            raise SweepEngineError("num_cpus sizes a local Ray instance; it cannot be given with an address")


#: where Ray looks for the cluster's authentication token (Ray >= 2.5x token authentication)
TOKEN_ENV, TOKEN_PATH_ENV, AUTH_MODE_ENV = "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_AUTH_MODE"
#: per Ray Client address, what :func:`_client_auth` decided before Ray was imported
_AUTH: dict[str, str | None] = {}


def _is_client(address: str | None) -> bool:
    """Whether ``address`` is a Ray Client address (``ray://host:port``)."""
    return address is not None and address.startswith("ray://")


def _token_source() -> str | None:
    """Where this machine holds a Ray authentication token (``RAY_AUTH_TOKEN``, the file named by
    ``RAY_AUTH_TOKEN_PATH``, or ``~/.ray/auth_token``), or ``None``."""
    if os.environ.get(TOKEN_ENV):
        return TOKEN_ENV
    path = os.environ.get(TOKEN_PATH_ENV) or os.path.join(os.path.expanduser("~"), ".ray", "auth_token")
    try:
        if os.path.getsize(path) > 0:
            return path
    except OSError:
        pass
    return None


def _client_auth(address: str | None) -> str | None:
    """For a Ray Client address (``ray://``): a cluster started by Ray 2.60 requires its token, which ``ray.init``
    sends to a Ray Client server only with ``RAY_AUTH_MODE=token`` (a local ``ray.init`` finds the token by
    itself, a client does not: it waits and times out). When the mode is unset and a token is at hand, the
    driver sets the mode (before importing Ray, which reads it once) so that the connection carries the token;
    returns what was decided, for ``sweep.json``."""
    if not _is_client(address):
        return None
    mode = os.environ.get(AUTH_MODE_ENV)
    if mode is not None:
        return f"{AUTH_MODE_ENV}={mode} (set by the user)"
    source = _token_source()
    if source is None:
        return "no token found (RAY_AUTH_TOKEN, RAY_AUTH_TOKEN_PATH, ~/.ray/auth_token)"
    os.environ[AUTH_MODE_ENV] = "token"
    return f"token from {source}"


def _connection_hint(address: str | None, exc: BaseException) -> str:
    """What to check when a Ray Client connection failed (most often: no token for a token-auth cluster)."""
    if not _is_client(address) or "timeout" not in str(exc).lower():
        return ""
    return ("; a Ray Client that times out is most often refused for want of the cluster's token: copy it from "
            "the head node (`ray get-auth-token`) into ~/.ray/auth_token or RAY_AUTH_TOKEN, or check that the "
            "port is reachable")


def start_engine(config: EngineConfig) -> dict[str, Any]:
    """Connect to Ray as ``config`` says; return the engine record for ``sweep.json``."""
    ray = ray_module(config.address)
    auth = _AUTH.get(config.address) if config.address is not None else None
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                  "logging_level": logging.WARNING}
        if config.address is None:
            kwargs.update(address="local", num_cpus=config.num_cpus)
        else:
            kwargs.update(address=config.address)
        try:
            ray.init(**kwargs)
        except (ConnectionError, ValueError, RuntimeError) as exc:
            where = config.address or "a local instance"
            raise SweepEngineError(f"cannot start Ray on {where}: {exc}{_connection_hint(config.address, exc)}") \
                from exc
        address = config.address or "local"
    else:
        address = "existing"
    try:
        gcs_address = ray.get_runtime_context().gcs_address
    except Exception:  # Ray Client connections do not expose it
        gcs_address = None
    resources = {k: v for k, v in ray.cluster_resources().items() if not k.startswith("node:")}
    cpus = float(resources.get("CPU", 0.0))
    if cpus < config.cpus_per_cell:
        raise SweepEngineError(f"each cell asks for {config.cpus_per_cell} CPU(s) but the Ray cluster has {cpus:g}")
    parallel = config.max_parallel or max(1, math.floor(cpus / config.cpus_per_cell))
    return {"name": "ray", "ray_version": ray.__version__, "address": address,
            "gcs_address": gcs_address, "resources": resources,
            "nodes": len([n for n in ray.nodes() if n.get("Alive")]), "client_auth": auth,
            "cpus_per_cell": config.cpus_per_cell,
            "max_parallel": parallel, "max_retries": config.max_retries}


def _cell_task(cell: dict[str, Any], directory: str, threads: int) -> dict[str, Any]:
    """What a worker runs for one cell (module level, so Ray pickles it by reference)."""
    from placebench.sweep.cells import run_cell

    return run_cell(Cell.from_dict(cell), directory, threads=threads)


def describe_failure(exc: BaseException, max_retries: int) -> str:
    """One line for ``sweep.json``: the cell's own exception, or how its worker died."""
    ray = ray_module()
    if isinstance(exc, ray.exceptions.RayTaskError):
        cause = exc.cause if getattr(exc, "cause", None) is not None else exc
        return f"{type(cause).__name__}: {cause}".splitlines()[0] if str(cause) else type(cause).__name__
    if isinstance(exc, (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                        ray.exceptions.OutOfMemoryError)):
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        return f"{type(exc).__name__}: the worker died on each of {max_retries + 1} attempt(s). {first}"
    return f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"


def run_cells(cells: Sequence[Cell], out: Path, engine: dict[str, Any], *,
              on_start: Callable[[Cell], None], on_done: Callable[[Cell, dict[str, Any]], None],
              on_fail: Callable[[Cell, str], None]) -> None:
    """Run ``cells`` as Ray tasks, at most ``engine["max_parallel"]`` in flight; report each transition
    through the callbacks (called in the driver, in completion order)."""
    ray = ray_module()
    threads = int(engine["cpus_per_cell"])
    task = ray.remote(_cell_task).options(num_cpus=threads, max_retries=int(engine["max_retries"]),
                                          retry_exceptions=False, name="placebench-cell")
    queue = list(cells)
    flight: dict[Any, Cell] = {}
    try:
        while queue or flight:
            while queue and len(flight) < int(engine["max_parallel"]):
                cell = queue.pop(0)
                on_start(cell)
                flight[task.remote(cell.to_dict(), str(out / cell.id), threads)] = cell
            ready, _ = ray.wait(list(flight), num_returns=1)
            for ref in ready:
                cell = flight.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    on_fail(cell, describe_failure(exc, int(engine["max_retries"])))
                else:
                    on_done(cell, result)
    finally:
        # interrupted (Ctrl-C): do not leave cells running on a cluster for nobody. A local instance is shut
        # down instead (stop_engine), without cancelling: Ray 2.60 aborts the driver ("Tried to complete task
        # that was not pending", task_manager.cc) when a cancelled task's reply arrives as it is cancelled.
        if engine.get("address") not in ("local", "existing"):
            for ref in flight:
                ray.cancel(ref)


def stop_engine(engine: dict[str, Any]) -> None:
    """Shut down the local Ray instance :func:`start_engine` started (a cluster, or a Ray initialised by the
    caller, is left running); after an interrupt this tears the workers down before the process exits."""
    ray = ray_module()
    if engine.get("address") not in ("existing", None) and ray.is_initialized():
        ray.shutdown()
