"""Numeric precision of the torch localizers' forward passes: ``"fp32"`` (default) or opt-in ``"bf16"``.

``"bf16"`` runs the network under ``torch.autocast`` with bfloat16 and keeps network and input in
channels-last memory format, the layout oneDNN's bfloat16 convolutions want (measured on the 2-core
reference machine, a Xeon with AVX512-BF16/AMX, MobileNetV2 features at 224, batch 16: about 100 img/s
against 58 in fp32). The descriptors change (cosine similarity about 0.999 to the fp32 ones on a random
network), so a localizer records its precision in ``config()`` and in its cache keys.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

from placebench.errors import LocalizerError

__all__ = ["PRECISIONS", "autocast", "check_precision", "prepare_input", "prepare_module"]

PRECISIONS: tuple[str, ...] = ("fp32", "bf16")


def check_precision(precision: object, who: str) -> str:
    """``precision`` if it is one of :data:`PRECISIONS`, else :class:`LocalizerError` naming ``who``."""
    if precision not in PRECISIONS:
        raise LocalizerError(f"{who}: precision must be one of {', '.join(map(repr, PRECISIONS))}, got {precision!r}")
    return str(precision)


def prepare_module(module: torch.nn.Module, precision: str) -> torch.nn.Module:
    """The module in the memory format of ``precision`` (channels-last for bf16; unchanged for fp32)."""
    return module.to(memory_format=torch.channels_last) if precision == "bf16" else module


def prepare_input(x: torch.Tensor, precision: str) -> torch.Tensor:
    """A ``[B, C, H, W]`` batch in the memory format of ``precision``."""
    return x.contiguous(memory_format=torch.channels_last) if precision == "bf16" and x.dim() == 4 else x


@contextlib.contextmanager
def autocast(precision: str, device_type: str = "cpu") -> Iterator[None]:
    """``torch.autocast`` to bfloat16 for ``"bf16"``; nothing for ``"fp32"``."""
    if precision == "bf16":
        with torch.autocast(device_type, dtype=torch.bfloat16):
            yield
    else:
        yield
