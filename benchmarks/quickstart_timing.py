"""Wall time of the README quick start's run, cold and warm (issue 15, goal c).

Runs ``placebench run unified-imagenet --out DIR`` twice in fresh processes with an empty, private
``PLACEBENCH_CACHE``: the **cold** run fits the NetVLAD clusters on the database and extracts every
descriptor (500 database + 626 query frames of the synthetic route at 224); the **warm** run finds the fit
and the database descriptors in the cache. Each wall time includes interpreter start-up and imports, as
a user sees it. The 1-minute load average before and after each run is recorded beside it.

Run::

    python -m benchmarks.quickstart_timing --json quickstart.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = ["quickstart_times"]


def quickstart_times(extra_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """``{"cold": {...}, "warm": {...}}``: wall seconds, load before/after and the report's step latency."""
    out: dict[str, Any] = {"command": "placebench run unified-imagenet --out DIR", "extra_args": list(extra_args)}
    with tempfile.TemporaryDirectory(prefix="placebench-quickstart-") as tmp:
        env = {**os.environ, "PLACEBENCH_CACHE": str(Path(tmp) / "cache")}
        for kind in ("cold", "warm"):
            run_dir = Path(tmp) / f"run-{kind}"
            cmd = [sys.executable, "-m", "placebench.cli.main", "run", "unified-imagenet", "--out", str(run_dir),
                   *extra_args]
            load0 = os.getloadavg()[0]
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if proc.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr[-2000:]}")
            md = json.loads((run_dir / "metadata.json").read_text())
            timings = md.get("timings", {})
            out[kind] = {"wall_s": wall, "load_before": load0, "load_after": os.getloadavg()[0],
                         "build_s": timings.get("build_s"), "step_latency_ms": timings.get("step_latency_ms"),
                         "steps_ms": timings.get("steps_ms"), "n_queries": len(
                             (run_dir / "queries.csv").read_text().splitlines()) - 1}
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    result = quickstart_times()
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        from placebench.atomic import atomic_write

        atomic_write(args.json, text.encode())


if __name__ == "__main__":
    main()
