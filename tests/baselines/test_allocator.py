"""baselines.allocator: glibc keeps large freed blocks for reuse once tuned, and stays untouched when told to."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

import baselines.allocator as allocator

glibc_only = pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt tuning is glibc-only")

# a 96 MiB block (above glibc's largest dynamic mmap threshold, 32 MiB) written, freed and written again: the
# page faults of the second write tell whether the memory came back from the heap or was mapped anew
_PROBE = """
import json, resource, sys
import numpy as np
import baselines.allocator as allocator
state = allocator.tune_allocator()
def faults():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a = np.empty(96 << 20, dtype=np.uint8)
    a.fill(1)
    del a
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
first = faults()
print(json.dumps({"state": state, "first": first, "second": faults()}))
"""


def _probe(**env: str) -> dict:
    clean = {k: v for k, v in os.environ.items() if k not in (allocator.OPT_OUT, "GLIBC_TUNABLES", "LD_PRELOAD")}
    out = subprocess.run([sys.executable, "-c", _PROBE], env={**clean, **env}, capture_output=True, text=True,
                         check=True, cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
    return json.loads(out.stdout)


@glibc_only
def test_a_tuned_process_reuses_a_large_freed_block_without_faulting_it_in_again() -> None:
    tuned = _probe()
    assert tuned["state"]["tuned"] is True
    assert tuned["state"]["mmap_threshold"] == allocator.MMAP_THRESHOLD
    untouched = _probe(**{allocator.OPT_OUT: "off"})
    assert untouched["state"] == {"library": untouched["state"]["library"], "tuned": False,
                                  "left_alone": f"{allocator.OPT_OUT}=off"}
    # glibc's default maps the block anew and faults it in every time (fewer faults with transparent huge
    # pages, never none); tuned, the second write reuses the pages the first faulted in
    assert tuned["first"] > 0 and untouched["second"] > 0
    assert tuned["second"] * 10 < untouched["second"], (tuned, untouched)


@pytest.mark.parametrize(("env", "reason"), [
    ({"PLACEBENCH_MALLOC": "off"}, "PLACEBENCH_MALLOC=off"),
    ({"LD_PRELOAD": "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2"}, "jemalloc preloaded"),
    ({"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=0"}, "glibc.malloc tunables set by the user"),
    ({"MALLOC_ARENA_MAX": "2"}, "MALLOC_ARENA_MAX set by the user"),
])
def test_the_allocator_is_left_alone_when_the_user_chose_otherwise(monkeypatch: pytest.MonkeyPatch, env: dict,
                                                                   reason: str) -> None:
    monkeypatch.setattr(allocator, "_state", None)
    monkeypatch.setattr(allocator.platform, "libc_ver", lambda: ("glibc", "2.36"))
    for key in ("PLACEBENCH_MALLOC", "LD_PRELOAD", "GLIBC_TUNABLES", "MALLOC_ARENA_MAX"):
        monkeypatch.delenv(key, raising=False)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    state = allocator.tune_allocator()
    assert state["tuned"] is False and reason in state["left_alone"]
    assert allocator.allocator_state() == state


def test_a_glibc_that_caps_the_mmap_threshold_gets_the_largest_it_takes(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, int]] = []

    class CappedLibc:
        def mallopt(self, param: int, value) -> int:
            calls.append((param, value.value))
            return 0 if param == allocator._M_MMAP_THRESHOLD and value.value > 32 << 20 else 1

    monkeypatch.setattr(allocator, "_state", None)
    monkeypatch.setattr(allocator.platform, "libc_ver", lambda: ("glibc", "2.31"))
    monkeypatch.setattr(allocator, "_reason_not_to", lambda libc: None)
    monkeypatch.setattr(allocator.ctypes, "CDLL", lambda _: CappedLibc())
    state = allocator.tune_allocator()
    assert state == {"library": "glibc 2.31", "tuned": True, "mmap_threshold": 32 << 20,
                     "trim_threshold": allocator.TRIM_THRESHOLD}
    assert calls[0] == (allocator._M_MMAP_THRESHOLD, allocator.MMAP_THRESHOLD)


def test_other_c_libraries_are_left_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(allocator, "_state", None)
    monkeypatch.delenv("PLACEBENCH_MALLOC", raising=False)
    monkeypatch.setattr(allocator.platform, "libc_ver", lambda: ("", ""))
    assert allocator.tune_allocator()["left_alone"] == "C library unknown (not glibc)"


def test_every_torch_localizer_records_what_its_timings_ran_under() -> None:
    from baselines.threads import OnlineThreads

    settings = OnlineThreads().settings()
    assert settings["allocator"] == allocator.allocator_state()
    assert set(settings["allocator"]) >= {"library", "tuned"}
