"""Resumable training state: one file per run, rewritten atomically after every epoch.

The file holds everything an interrupted run needs to continue as if it had never stopped: the trained
parameters and buffers, the optimiser (momentum buffers) and scheduler states, every random generator
(torch CPU and CUDA, the numpy Generator that samples negatives and shuffles, Python's ``random``), the
epoch just finished, the per-epoch metrics so far, and recipe-specific extras (early-stopping counters, the
hard-negative cache). It is written to a temporary file in the same folder and renamed over the old one, so
a crash mid-write leaves the previous epoch's state intact.

Determinism: on CPU, resuming gives bit-identical parameters to an uninterrupted run with the same seed
(tested). On CUDA, cuDNN's non-deterministic kernels (and atomics in some backward passes) make runs differ
in the last bits even without interruption unless ``torch.use_deterministic_algorithms(True)`` is set;
DataLoader workers (``workers > 0``) are seeded from the saved torch generator and stay reproducible.
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from placebench.atomic import atomic_path
from placebench.errors import CheckpointError

STATE_VERSION = 1


def atomic_save(obj: Any, path: str | os.PathLike[str]) -> None:
    """``torch.save`` to a temporary file beside ``path``, then rename it over ``path`` (placebench.atomic)."""
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def rng_state(rng: np.random.Generator) -> dict[str, Any]:
    """Every random generator the training loops use."""
    state: dict[str, Any] = {"torch": torch.get_rng_state(), "numpy": rng.bit_generator.state,
                             "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: dict[str, Any], rng: np.random.Generator) -> None:
    """Put every generator back to ``state`` (``rng`` is modified in place)."""
    torch.set_rng_state(state["torch"])
    rng.bit_generator.state = state["numpy"]
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def seed_everything(seed: int) -> np.random.Generator:
    """Seed torch (CPU and every CUDA device), numpy's global generator and Python's ``random``; return the
    numpy Generator the loops draw from.

    Call it before anything random happens, network construction included (a stage that builds its network
    first and seeds afterwards starts every run from other weights). DataLoader shuffling and worker seeds
    come from explicit generators seeded from the returned one, and faiss k-means gets the seed as its own.
    """
    torch.manual_seed(seed)  # also seeds every CUDA device
    np.random.seed(seed % 2**32)  # noqa: NPY002 - the legacy global generator, for code that still uses it
    random.seed(seed)
    return np.random.default_rng(seed)


def save_state(path: str | os.PathLike[str], *, recipe: str, epoch: int, model: torch.nn.Module,
               optimizer: torch.optim.Optimizer, scheduler: Any, rng: np.random.Generator,
               history: list[dict[str, float]], config: dict[str, Any], extra: dict[str, Any] | None = None,
               ) -> None:
    """Write the resumable state of ``recipe`` after ``epoch`` (1-based, completed) atomically."""
    atomic_save({"version": STATE_VERSION, "recipe": recipe, "epoch": int(epoch),
                 "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                 "scheduler": scheduler.state_dict(), "rng": rng_state(rng), "history": list(history),
                 "config": dict(config), "extra": extra or {}}, path)


def load_state(path: str | os.PathLike[str], *, recipe: str) -> dict[str, Any]:
    """Read a state written by :func:`save_state`; :class:`CheckpointError` if it is another recipe's."""
    path = Path(path)
    from baselines.torch_files import load_torch_file

    state = load_torch_file(path, what="training state",
                            hint="; rerun with --no-resume to start the stage afresh (it replaces this file)")
    if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
        raise CheckpointError(f"{str(path)!r} is not a placebench training state (version {STATE_VERSION})")
    if state["recipe"] != recipe:
        raise CheckpointError(f"training state {str(path)!r} belongs to the {state['recipe']!r} recipe, "
                              f"not {recipe!r}")
    return state


def check_resume_config(saved: dict[str, Any], current: dict[str, Any], keys: tuple[str, ...], path: str) -> None:
    """Refuse to resume when a setting that shapes the run differs from the saved one."""
    diff = {k: (saved.get(k), current.get(k)) for k in keys if saved.get(k) != current.get(k)}
    if diff:
        detail = ", ".join(f"{k}: saved {a!r} vs now {b!r}" for k, (a, b) in diff.items())
        raise CheckpointError(f"cannot resume from {path!r}: the run's settings changed ({detail}); use another "
                              "output folder for a new run")


def to_tensor_list(arrays: list[np.ndarray]) -> list[torch.Tensor]:
    """numpy int arrays -> tensors (training states load with ``weights_only=True``, which refuses numpy)."""
    return [torch.from_numpy(np.ascontiguousarray(a, dtype=np.int64)) for a in arrays]


def from_tensor_list(tensors: list[torch.Tensor]) -> list[np.ndarray]:
    return [t.numpy().astype(np.int64) for t in tensors]
