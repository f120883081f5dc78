"""Localizers for testing sweeps' fault handling (named in a spec as ``placebench.sweep.testing:NAME``).

They are not registered as entry points: a sweep names them by ``module:attribute``. Each is a
:class:`~placebench.localizer.Localizer` that answers like ``random`` (a seeded uniform guess) once its
fault has happened or not:

- :class:`FailingLocalizer` raises at :meth:`build` (an ordinary exception: not retried).
- :class:`KillOnceLocalizer` kills its own process with SIGKILL at :meth:`build` unless ``marker`` exists
  (it creates the file first), so the first attempt dies like a crashed worker and the retry succeeds.
- :class:`KillProcessLocalizer` (``kill=True``) sends SIGKILL (or ``signal_name``) to the process whose id
  is in the file ``pid_file`` (waits up to ``wait_s`` for it to appear), once: the file is renamed first.
  Kills (or Ctrl-Cs) a sweep's driver mid-run.
- :class:`BusyLocalizer` spends ``work`` units of single-threaded CPU per frame (a CPU-bound cell for the
  parallel-speed benchmark).
"""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from placebench.errors import PlacebenchError
from placebench.localizer import Answer, Localizer
from placebench.traverse import Traverse

__all__ = ["BusyLocalizer", "FailingLocalizer", "KillOnceLocalizer", "KillProcessLocalizer", "SweepTestError"]


class SweepTestError(PlacebenchError, RuntimeError):
    """The deliberate failure of :class:`FailingLocalizer`."""


class _Guess(Localizer):
    name = "sweep-test"

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self._n = 0
        self._rng = np.random.default_rng(self.seed)

    def build(self, database: Traverse) -> None:
        self._n = len(database)
        self._rng = np.random.default_rng(self.seed)

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        return Answer(int(self._rng.integers(self._n)), float(self._rng.random()))

    def config(self) -> dict[str, Any]:
        return {"seed": self.seed}


class FailingLocalizer(_Guess):
    """Raises :class:`SweepTestError` at build."""

    def build(self, database: Traverse) -> None:
        raise SweepTestError("FailingLocalizer fails at build, as asked")


class KillOnceLocalizer(_Guess):
    """SIGKILLs its own process at build unless ``marker`` exists (created just before)."""

    def __init__(self, marker: str, seed: int = 0) -> None:
        super().__init__(seed)
        self.marker = str(marker)

    def build(self, database: Traverse) -> None:
        path = Path(self.marker)
        if not path.exists():
            path.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        super().build(database)


class KillProcessLocalizer(_Guess):
    """With ``kill=True``, sends ``signal_name`` (default SIGKILL; SIGINT is a Ctrl-C) to the process named in
    ``pid_file`` at build, once: the file is renamed to ``*.done`` first (``kill=False``: a plain guess)."""

    def __init__(self, pid_file: str, kill: bool = True, signal_name: str = "SIGKILL", wait_s: float = 60.0,
                 seed: int = 0) -> None:
        super().__init__(seed)
        self.pid_file, self.kill, self.wait_s = str(pid_file), bool(kill), float(wait_s)
        self.signal = signal.Signals[signal_name]

    def build(self, database: Traverse) -> None:
        if not self.kill:
            return super().build(database)
        path = Path(self.pid_file)
        deadline = time.monotonic() + self.wait_s
        while not path.exists() and time.monotonic() < deadline and not path.with_suffix(".done").exists():
            time.sleep(0.05)
        if path.exists():
            pid = int(path.read_text())
            path.rename(path.with_suffix(".done"))
            os.kill(pid, self.signal)
        super().build(database)


class BusyLocalizer(_Guess):
    """A random guess after ``work`` single-threaded matrix products of 64 x 64 per frame (CPU-bound)."""

    def __init__(self, work: int = 200, seed: int = 0) -> None:
        super().__init__(seed)
        self.work = int(work)
        self._m = np.random.default_rng(seed).random((64, 64))

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        x = self._m
        for _ in range(self.work):
            x = np.tanh(x @ self._m)
        return super().localize(observation)
