"""Reading torch files other people made: ``torch.load(weights_only=True)`` with one plain error line.

``weights_only=True`` (every load in placebench's baselines) refuses a pickle naming anything but tensors and
plain containers, so a crafted checkpoint cannot run code. But torch's error for such a file, several
paragraphs long, advises re-running with ``weights_only=False`` (exactly what must not be done with a file one
did not make), and a truncated file gives a long miniz message. :func:`load_torch_file` turns every failure
into one :class:`~placebench.errors.CheckpointError` line naming the file and what was wrong with it (the
global torch refused, or the first sentence of its message), plus the caller's ``hint`` (``--no-resume`` for
a training state).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

import torch

from placebench.errors import CheckpointError

__all__ = ["load_torch_file", "plain_reason"]

_GLOBAL = re.compile(r"(?:unsupported GLOBAL|Unsupported global: GLOBAL) ([\w.]+)")


def plain_reason(exc: BaseException) -> str:
    """One line saying why torch could not read a file: the global a ``weights_only`` load refused, or the
    exception type and the first sentence of its message (never torch's ``weights_only=False`` advice)."""
    text = str(exc)
    found = _GLOBAL.search(text)
    if found:
        return (f"it asks to load {found.group(1)}, which a weights-only load refuses (a torch file for "
                f"placebench holds only tensors and plain data)")
    first = " ".join(text.split()).split(". ")[0].rstrip(".")
    if "weights_only" in first:  # a refusal whose global was not named: never pass the advice on
        first = "it holds objects other than tensors and plain data"
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def load_torch_file(path: str | os.PathLike[str], *, what: str, hint: str = "") -> Any:
    """``torch.load(path, map_location="cpu", weights_only=True)``; ``FileNotFoundError`` passes through, any
    other failure is one :class:`CheckpointError` line: ``<what> '<path>' cannot be read: <reason><hint>``."""
    try:
        return torch.load(Path(path), map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # truncated zip, a pickle of foreign objects, not a torch file at all
        raise CheckpointError(f"{what} {str(path)!r} cannot be read: {plain_reason(exc)}{hint}") from None
