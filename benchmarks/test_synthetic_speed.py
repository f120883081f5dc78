"""Speed and memory of the synthetic route (issue 5).

Targets: a 500-frame database plus a 500-frame query traverse at 224 x 224, generated from scratch (world,
plans, every frame rendered), takes <= 10 s on the 2-core reference machine and peaks at <= 1 GiB; frames
are rendered lazily, so a 100,000-frame route needs a few hundred MB, not the 15 GB its pixels would take.

Every measurement runs in a *fresh* Python process (``sys.executable``): peak memory is that process's
``VmHWM`` (``ru_maxrss`` where there is no /proc; numpy buffers included, which ``tracemalloc`` does not see
reliably), and timings exclude imports. The renderer is single-threaded, so CPU time is the machine-independent
part of the 10 s target; wall time and the 1-minute load average are recorded beside it
(``--benchmark-json`` -> ``extra_info``).

The time target is *reported*, not asserted (a loaded machine must not fail the suite): each generation
test prints a ``GOAL`` line with the CPU seconds against the 10 s target and stores ``goal_met`` in
``extra_info``. Asserted are only the deterministic facts: every frame rendered, peak RSS <= 1 GiB, and a
huge route staying far below the memory its pixels would take.

Run::

    python -m pytest benchmarks/test_synthetic_speed.py --benchmark-only -p no:cacheprovider -s

With ``--benchmark-disable`` (the CI smoke run) the same bodies run on 40 frames at 32 x 32 (and a
2,000-frame lazy route), a few seconds in all.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

N_FRAMES = 500
SIZE = (224, 224)
GIB = 1024 ** 3
TARGET_CPU_S = 10.0

_CHILD = r"""
import json, resource, sys, time
import numpy as np
from placebench.datasets import synthetic

def peak_rss():
    # VmHWM: this process image's own high-water mark. ru_maxrss also counts the parent's resident set when
    # the child was started by vfork/fork + exec (Linux keeps the larger mark across execve), so a pytest
    # process holding large models made this child look 1.2 GB big before it imported anything.
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

preset, n, h, w, mode = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
rss0 = peak_rss()
cpu0, wall0 = time.process_time(), time.perf_counter()
ep = synthetic(preset, seed=0, num_frames=n, image_size=(h, w))
build_cpu = time.process_time() - cpu0
if mode == "all":        # render the whole database and the first n query frames
    idx_db, idx_q = range(n), range(min(n, len(ep.query)))
else:                    # lazy: a handful of frames spread along a huge route
    idx_db = [0, n // 2, n - 1]
    idx_q = [0, len(ep.query) // 2, len(ep.query) - 1]
checksum = 0
for i in idx_db:
    checksum += int(ep.database[i][0, 0, 0])
for i in idx_q:
    checksum += int(ep.query[i][0, 0, 0])
out = {"cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0, "build_cpu_s": build_cpu,
       "frames": len(idx_db) + len(idx_q), "n_db": len(ep.database), "n_query": len(ep.query),
       "rss_after_import_bytes": rss0,
       "peak_rss_bytes": peak_rss(),
       "pixels_if_materialised_bytes": (len(ep.database) + len(ep.query)) * h * w * 3}
print("RESULT " + json.dumps(out))
"""


def _child(preset: str, n: int, size: tuple[int, int], mode: str) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-c", _CHILD, preset, str(n), str(size[0]), str(size[1]), mode],
                          capture_output=True, text=True, env=env, timeout=900, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def _record(benchmark, result: dict) -> None:
    benchmark.extra_info.update({k: round(v, 3) if isinstance(v, float) else v for k, v in result.items()})
    benchmark.extra_info["peak_rss_mib"] = round(result["peak_rss_bytes"] / 2 ** 20, 1)
    benchmark.extra_info["load_avg_1min"] = round(os.getloadavg()[0], 2)
    print(f"\n{json.dumps(benchmark.extra_info)}")


@pytest.mark.parametrize("preset", ["easy", "hard", "assistive"])
def test_synthetic_generation_speed_and_memory(benchmark, smoke: bool, preset: str) -> None:
    """500 database + 500 query frames at 224 x 224 in a fresh process: CPU s against the 10 s target
    (reported), peak RSS <= 1 GiB (asserted)."""
    n, size = (40, (32, 32)) if smoke else (N_FRAMES, SIZE)
    result = benchmark.pedantic(_child, args=(preset, n, size, "all"), rounds=1, iterations=1)
    _record(benchmark, result)
    met = result["cpu_s"] <= TARGET_CPU_S
    benchmark.extra_info.update(target_cpu_s=TARGET_CPU_S, goal_met=met if not smoke else None)
    what = f"{preset} {n} db + {n} q @{size[0]}x{size[1]}"
    verdict = ("met" if met else "NOT met") if not smoke else "smoke size, target is for 500 @224x224"
    print(f"GOAL synthetic {what}: {result['cpu_s']:.2f} s CPU (target <= {TARGET_CPU_S:g} s: {verdict}), "
          f"{result['wall_s']:.1f} s wall, peak RSS {result['peak_rss_bytes'] / 2 ** 20:.0f} MiB (<= 1024), "
          f"load {benchmark.extra_info['load_avg_1min']}")
    assert result["frames"] == n + min(n, result["n_query"])
    assert result["peak_rss_bytes"] <= GIB, f"peak RSS {result['peak_rss_bytes'] / 2**20:.0f} MiB (target 1024)"


def test_synthetic_huge_route_is_lazy(benchmark, smoke: bool) -> None:
    """A 100,000-frame route at 224 x 224 (about 30 GB of pixels for both traverses) stays far below 1 GiB."""
    n, size = (2_000, (32, 32)) if smoke else (100_000, SIZE)
    result = benchmark.pedantic(_child, args=("hard", n, size, "lazy"), rounds=1, iterations=1)
    _record(benchmark, result)
    assert result["n_db"] == n
    assert result["peak_rss_bytes"] <= GIB, f"peak RSS {result['peak_rss_bytes'] / 2**20:.0f} MiB (target 1024)"
    assert result["peak_rss_bytes"] < result["pixels_if_materialised_bytes"] / 10 or smoke
