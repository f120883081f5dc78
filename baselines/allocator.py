"""glibc's allocator set for torch inference on the CPU: large tensors reused from the heap, not mapped anew.

Why (measured on the 2-core reference machine, issue 15): glibc's ``malloc`` serves every block above its mmap
threshold (128 KiB, raised dynamically to at most 32 MiB) with a fresh ``mmap`` and hands it back with
``munmap`` when freed, and it trims the heap top above twice that. A batched MobileNetV2 forward allocates
activations of 25-77 MiB per layer (16 x 96 x 112 x 112 float32), so every layer of every batch maps new
memory and faults in each of its pages: extracting 64 database images with ``unified`` took 2.5 s, of which
1.1 s was the kernel handling about 600,000 page faults, against 0.95 s and no faults with the thresholds
below; the bare batched forward went from 2.3 s to 0.73 s, and ``gem-lite0``'s 64 images from 1.14 s to
0.86 s. (PyTorch's CPU performance guide recommends a caching allocator, jemalloc or tcmalloc, preloaded
for the same reason; this needs no preload.)

:func:`tune_allocator` sets ``M_MMAP_THRESHOLD`` (:data:`MMAP_THRESHOLD`) and ``M_TRIM_THRESHOLD``
(:data:`TRIM_THRESHOLD`) once per process with ``mallopt``. The cost: memory a batch frees stays in the
process for the next batch (up to the trim threshold above the peak) instead of going back to the system.
It does nothing, and says why, when the C library is not glibc, when another allocator is preloaded
(``LD_PRELOAD`` naming jemalloc, tcmalloc or mimalloc), when the user configured glibc's allocator
(``GLIBC_TUNABLES`` with ``glibc.malloc``, ``MALLOC_MMAP_THRESHOLD_``, ``MALLOC_TRIM_THRESHOLD_``...), or when
:data:`OPT_OUT` is ``off``. Every torch localizer calls it (through :class:`baselines.threads.OnlineThreads`)
and records its result in ``thread_settings()["allocator"]``, so each report says what its timings ran under.
"""

from __future__ import annotations

import ctypes
import os
import platform
import threading
from typing import Any

__all__ = ["MMAP_THRESHOLD", "OPT_OUT", "TRIM_THRESHOLD", "allocator_state", "tune_allocator"]

#: blocks below this come from the heap and are reused: larger than any activation of the batched forwards here
#: (``gem-lite0``'s batches of 32 at 224 still faulted 300,000 pages in per 64 images at 256 MiB)
MMAP_THRESHOLD = 1 << 30
#: free memory at the heap top kept before it is given back to the system (the largest value ``mallopt`` takes)
TRIM_THRESHOLD = (1 << 31) - 1
#: set this environment variable to ``off`` to leave glibc's allocator as it is
OPT_OUT = "PLACEBENCH_MALLOC"

_M_TRIM_THRESHOLD = -1  # glibc <malloc.h>
_OLD_GLIBC_MAX_MMAP = 32 << 20  # HEAP_MAX_SIZE / 2 on 64-bit: where some glibc versions cap M_MMAP_THRESHOLD
_M_MMAP_THRESHOLD = -3
_USER_MALLOC_ENV = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "MALLOC_MMAP_MAX_",
                    "MALLOC_ARENA_MAX")
_OTHER_ALLOCATORS = ("jemalloc", "tcmalloc", "mimalloc")

_state: dict[str, Any] | None = None
_lock = threading.Lock()


def _reason_not_to(libc: str) -> str | None:
    """Why the allocator is left alone in this process (its C library ``libc``), or ``None``."""
    if os.environ.get(OPT_OUT, "").strip().lower() in ("off", "0", "false", "no"):
        return f"{OPT_OUT}={os.environ[OPT_OUT]}"
    if libc != "glibc":
        return f"C library {libc or 'unknown'} (not glibc)"
    preload = os.environ.get("LD_PRELOAD", "")
    for name in _OTHER_ALLOCATORS:
        if name in preload:
            return f"{name} preloaded (LD_PRELOAD)"
    if "glibc.malloc" in os.environ.get("GLIBC_TUNABLES", ""):
        return "glibc.malloc tunables set by the user (GLIBC_TUNABLES)"
    for name in _USER_MALLOC_ENV:
        if name in os.environ:
            return f"{name} set by the user"
    return None


def tune_allocator() -> dict[str, Any]:
    """Set glibc's mmap and trim thresholds for this process (module docstring), once; returns
    :func:`allocator_state`. Safe to call from any thread and any number of times."""
    global _state
    with _lock:
        if _state is not None:
            return dict(_state)
        libc_name, version = platform.libc_ver()  # reads the interpreter's binary: once
        state: dict[str, Any] = {"library": f"{libc_name} {version}".strip() or None, "tuned": False}
        reason = _reason_not_to(libc_name)
        if reason is None:
            try:
                libc = ctypes.CDLL(None)  # the C library this process already runs on
                # some glibc versions refuse mmap thresholds above 32 MiB: then the largest they take
                mmap = next((v for v in (MMAP_THRESHOLD, _OLD_GLIBC_MAX_MMAP)
                             if libc.mallopt(_M_MMAP_THRESHOLD, ctypes.c_int(v)) == 1), None)
                ok_trim = mmap is not None and libc.mallopt(_M_TRIM_THRESHOLD, ctypes.c_int(TRIM_THRESHOLD)) == 1
            except (OSError, AttributeError) as exc:
                reason = f"mallopt unavailable ({exc})"
            else:
                if mmap is not None and ok_trim:
                    state.update(tuned=True, mmap_threshold=mmap, trim_threshold=TRIM_THRESHOLD)
                else:
                    reason = f"mallopt refused (M_MMAP_THRESHOLD: {mmap is not None}, M_TRIM_THRESHOLD: {ok_trim})"
        if reason is not None:
            state["left_alone"] = reason
        _state = state
        return dict(state)


def allocator_state() -> dict[str, Any] | None:
    """What :func:`tune_allocator` did in this process (``None`` before its first call)."""
    with _lock:
        return None if _state is None else dict(_state)
