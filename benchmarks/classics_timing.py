"""Per-query time of ``hog`` and ``cohog`` on a 111-image database (issue 22; CoHOG's paper setting).

Builds each localizer on the first 111 database frames of the synthetic route (224 x 224, the quick
start's size), then answers ``queries`` query frames, interleaving the two localizers query by query so that
both see the same machine load, and prints the median wall seconds of each part (``last_timings()``) and
of the whole ``localize()``, plus the search part per database image. The reference (VPR-Bench's
``CoHOG_Python``, its authors' machine): about 0.13 s to encode a query and 5 ms per database image.

Run::

    python -m benchmarks.classics_timing --queries 20 --json classics_timing.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import numpy as np

__all__ = ["classics_times"]


def classics_times(n_db: int = 111, queries: int = 20, image_size: tuple[int, int] = (224, 224)) -> dict[str, Any]:
    """``{name: {"parts_s": {part: median}, "step_s": median, "search_per_db_image_ms": ...}}``."""
    from baselines.classics.cohog import CoHOGLocalizer
    from baselines.classics.hog import HOGLocalizer
    from placebench.datasets import synthetic
    from placebench.traverse import Traverse

    route = synthetic(num_frames=max(n_db, 111), image_size=image_size)
    frames = np.stack([route.database[i] for i in range(n_db)])
    db = Traverse.from_function(n_db, lambda i: frames[i], fingerprint_source=f"classics-timing-{n_db}", name="db")
    locs = {"hog": HOGLocalizer(), "cohog": CoHOGLocalizer()}
    for loc in locs.values():
        loc.build(db)
    steps: dict[str, list[float]] = {k: [] for k in locs}
    parts: dict[str, list[dict[str, float]]] = {k: [] for k in locs}
    for i in range(queries):
        obs = {"image": route.query[i % len(route.query)]}
        for name, loc in locs.items():
            t0 = time.perf_counter()
            loc.localize(obs)
            steps[name].append(time.perf_counter() - t0)
            parts[name].append(dict(loc.last_timings()))
    out: dict[str, Any] = {"n_db": n_db, "queries": queries, "image_size": list(image_size),
                           "load_1min": os.getloadavg()[0]}
    for name in locs:
        med = {p: float(np.median([t[p] for t in parts[name]])) for p in parts[name][0]}
        out[name] = {"parts_s": med, "step_s": float(np.median(steps[name])),
                     "search_per_db_image_ms": 1000.0 * med["search"] / n_db}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--queries", type=int, default=20)
    parser.add_argument("--n-db", type=int, default=111)
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    result = classics_times(n_db=args.n_db, queries=args.queries)
    text = json.dumps(result, indent=2)
    print(text)
    if args.json:
        from placebench.atomic import atomic_write

        atomic_write(args.json, text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
