"""End-to-end step latency of the torch localizers against the sum of their own parts (issue 15, goals a and b).

For each localizer (``unified`` random weights, ``unified-imagenet``, ``gem-lite0``, ``alexnet-fc6`` random
weights), built on a small database, every round times

* ``localize()`` on the round's query frames in turn (the page: 24 rounds of the next 6 of 24 frames, one
  episode going on; ``block=None``: every frame, a fresh episode each round), then
* each of its parts **alone, back to back** over the same frames: all the preprocessing, then every
  network forward, then every search, then every matching step (the parts' inputs are computed before
  the timed loop), each in the thread sizes ``localize()`` gives that part (:class:`baselines.threads.
  OnlineThreads`) or, with ``best_threads``, at 1 and at every core, keeping the faster.

Rounds alternate, so a load change hits both sides. Reported per localizer: ``localize()`` p50/p90 over
all rounds' frames, the parts' p50/p90 (each part's own percentile, summed: "the sum of its parts"), and
the ratio, per round and overall. ``busy=True`` runs it all beside one CPU-bound process (a Python
``while True`` loop in a child process), the "beside one busy process" case of goal (b).

Run::

    python -m benchmarks.latency                      # both datasets, idle and busy; prints a table
    python -m benchmarks.latency --quick --json out.json

The performance page calls :func:`measure` (``python -m benchmarks.make_performance_page --section latency``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["LOCALIZERS", "LatencyResult", "busy_process", "image_tree", "measure", "synthetic_episode"]

#: the localizers of goal (a), as (name, constructor keyword arguments)
LOCALIZERS: dict[str, dict[str, Any]] = {
    "unified": {"weights": "random"},
    "unified-imagenet": {},
    "gem-lite0": {},
    "alexnet-fc6": {"random_init": True},
}


@dataclass
class LatencyResult:
    """One localizer on one dataset: ``localize()`` against the sum of its parts (milliseconds)."""

    localizer: str
    dataset: str
    busy: bool
    frames: int
    rounds: int
    localize_p50: float
    localize_p90: float
    parts_p50: dict[str, float]
    parts_p90: dict[str, float]
    sum_p50: float
    sum_p90: float
    ratio_p50: float
    ratio_p90: float
    round_ratios_p50: list[float] = field(default_factory=list)
    #: each part's p50 / p90 *inside* the steps (the localizer's own ``last_timings()``): where the step's
    #: time above its parts alone goes
    step_parts_p50: dict[str, float] = field(default_factory=dict)
    step_parts_p90: dict[str, float] = field(default_factory=dict)
    part_threads: dict[str, int] = field(default_factory=dict)
    thread_settings: dict[str, Any] = field(default_factory=dict)
    load_before: float = float("nan")
    load_after: float = float("nan")


def synthetic_episode(n_db: int, n_query: int, size: tuple[int, int] = (224, 224)) -> tuple[Any, list[np.ndarray]]:
    """(database Traverse, query frames) of the built-in synthetic route."""
    import placebench.datasets as ds

    ep = ds.synthetic(num_frames=n_db, image_size=size)
    return ep.database, [np.asarray(ep.query[i]) for i in range(min(n_query, len(ep.query)))]


def image_tree(root: Path, n_db: int, n_query: int, size: tuple[int, int] = (120, 160)) -> tuple[Any, list[np.ndarray]]:
    """A VPR-Bench-style folder tree (``ref/`` database JPEGs, ``query/`` JPEGs) of synthetic frames at
    ``size`` (height, width), loaded back with :meth:`Traverse.from_folder` (decoding included)."""
    from PIL import Image

    import placebench.datasets as ds
    from placebench.traverse import Traverse

    ep = ds.synthetic(num_frames=max(n_db, n_query), image_size=size)
    for sub, trav, n in (("ref", ep.database, n_db), ("query", ep.query, n_query)):
        folder = root / sub
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(n):
            Image.fromarray(np.asarray(trav[i])).save(folder / f"{i:05d}.jpg", quality=90)
    database = Traverse.from_folder(root / "ref")
    query = Traverse.from_folder(root / "query")
    return database, [np.asarray(query[i]) for i in range(len(query))]


@contextlib.contextmanager
def busy_process() -> Iterator[subprocess.Popen]:
    """One CPU-bound child process (a pure-Python loop) for the duration of the block."""
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(1.5)  # let it take its core and the spare-core sampler see it
        yield proc
    finally:
        proc.kill()
        proc.wait()


def make_localizer(name: str, **overrides: Any) -> Any:
    """A localizer of :data:`LOCALIZERS` (no cache, no progress bars)."""
    kwargs = {**LOCALIZERS[name], **overrides}
    if name == "unified":
        from baselines.unified import UnifiedLocalizer

        return UnifiedLocalizer(cache=False, progress=False, **kwargs)
    if name == "unified-imagenet":
        from baselines.unified_imagenet import UnifiedImageNetLocalizer

        return UnifiedImageNetLocalizer(cache=False, progress=False, **kwargs)
    if name == "gem-lite0":
        from baselines.lite0 import Lite0GeMLocalizer

        return Lite0GeMLocalizer(sequence=True, **kwargs)
    if name == "alexnet-fc6":
        from baselines.alexnet import AlexNetLocalizer

        return AlexNetLocalizer(sequence=True, **kwargs)
    raise KeyError(name)


def part_functions(loc: Any) -> list[tuple[str, Callable[[Any], Any], int]]:
    """``[(part, fn(previous output) -> output, database bytes)]``: the localizer's parts as separate calls
    (:meth:`baselines.descriptor_localizer.DescriptorLocalizer.step_parts`, the very functions ``localize()``
    runs one after the other)."""
    from baselines.descriptor_localizer import DescriptorLocalizer

    if isinstance(loc, DescriptorLocalizer):
        return loc.step_parts()
    raise TypeError(f"no part split for {type(loc).__name__}")


def _time_parts(loc: Any, frames: Sequence[np.ndarray], thread_counts: Sequence[int | None]
                ) -> tuple[dict[str, list[float]], dict[str, int]]:
    """Each part alone over every frame, back to back; per part the fastest of ``thread_counts`` for the
    network (``None``: the localizer's own choice). Returns seconds per frame and the count used."""
    from baselines.threads import OnlineThreads

    parts = part_functions(loc)
    inputs: list[Any] = list(frames)
    times: dict[str, list[float]] = {}
    used: dict[str, int] = {}
    loc.reset()  # the matching part alone replays these frames from a fresh cone
    for name, fn, nbytes in parts:
        best: tuple[float, list[float], list[Any], int] | None = None
        for count in (thread_counts if name == "network" else [None]):
            threads = OnlineThreads(loc._threads.threads if count is None else count)
            outputs, ts = [], []
            with threads.step():
                for x in inputs:
                    with threads.part(name, database_bytes=nbytes):
                        t0 = time.perf_counter()
                        out = fn(x)
                        ts.append(time.perf_counter() - t0)
                    outputs.append(out)
            if best is None or np.median(ts) < best[0]:
                best = (float(np.median(ts)), ts, outputs, int(count or threads.network_threads()))
        assert best is not None
        times[name], inputs, used[name] = best[1], best[2], best[3] if name == "network" else 1
    return times, used


def measure(name: str, database: Any, frames: Sequence[np.ndarray], *, dataset: str, rounds: int = 3,
            busy: bool = False, best_threads: bool = False, localizer: Any = None,
            build: bool = True, block: int | None = None) -> LatencyResult:
    """Interleaved rounds of ``localize()`` and its parts alone (module docstring); ``build=False``: the
    given ``localizer`` is already built on ``database``. ``block``: frames per round (default: all of them),
    the next ``block`` frames in turn each round: short rounds interleave the two sides finely, so a drift of
    the shared machine's speed (measured here: +-15% over tens of seconds) falls on both alike."""
    from placebench.threads import cpu_count

    loc = localizer if localizer is not None else make_localizer(name)
    if build or localizer is None:
        loc.build(database)
    counts: list[int | None] = sorted({1, cpu_count()}) if best_threads else [None]
    loc_times: list[float] = []
    part_times: dict[str, list[float]] = {}
    round_ratios: list[float] = []
    inside: dict[str, list[float]] = {}
    used: dict[str, int] = {}
    with busy_process() if busy else contextlib.nullcontext():
        load0 = os.getloadavg()[0]
        for frame in frames[:3]:  # warm-up: allocator, oneDNN kernels, the spare-core sampler
            loc.localize({"image": frame})
        size = len(frames) if block is None else max(1, min(int(block), len(frames)))
        for r in range(rounds):
            chunk = [frames[(r * size + j) % len(frames)] for j in range(size)]
            if block is None:
                loc.reset()
            these = []
            for frame in chunk:
                t0 = time.perf_counter()
                loc.localize({"image": frame})
                these.append(time.perf_counter() - t0)
                for k, v in loc.last_timings().items():
                    inside.setdefault(k, []).append(v)
            parts, used = _time_parts(loc, chunk, counts)
            loc_times += these
            for k, v in parts.items():
                part_times.setdefault(k, []).extend(v)
            round_ratios.append(float(np.median(these) / sum(np.median(v) for v in parts.values())))
        load1 = os.getloadavg()[0]
    ms = 1e3
    def percentiles(times: dict[str, list[float]], q: float) -> dict[str, float]:
        return {k: float(np.percentile(v, q) * ms) for k, v in times.items()}

    p50, p90 = percentiles(part_times, 50), percentiles(part_times, 90)
    l50, l90 = float(np.percentile(loc_times, 50) * ms), float(np.percentile(loc_times, 90) * ms)
    s50, s90 = sum(p50.values()), sum(p90.values())
    in50, in90 = percentiles(inside, 50), percentiles(inside, 90)
    return LatencyResult(name, dataset, busy, len(frames), rounds, l50, l90, p50, p90, s50, s90, l50 / s50,
                         l90 / s90, round_ratios, in50, in90, used, loc.thread_settings(), load0, load1)


def extraction_functions(loc: Any, database: Any) -> tuple[Callable[[], Any], list[Any], Callable[[Any], Any]]:
    """``(extract(), preprocessed batches, forward(batch))`` of a built localizer: its whole database
    extraction path from the uint8 frames (no cache, no cluster fit), and the bare batched forward of its
    network on batches preprocessed beforehand (the same batch size)."""
    from baselines.descriptor_localizer import DescriptorLocalizer

    if not isinstance(loc, DescriptorLocalizer):
        raise TypeError(f"no extraction split for {type(loc).__name__}")
    n, bs = len(database), loc.batch_size
    batches = [loc.preprocess([database[i] for i in range(s, min(n, s + bs))]) for s in range(0, n, bs)]
    return (lambda: loc._database_descriptors(database, None)), batches, loc._describe_rows


def measure_extraction(loc: Any, database: Any, *, rounds: int = 3) -> dict[str, Any]:
    """Interleaved rounds of the localizer's database extraction and the bare batched forward over the same
    images (:func:`extraction_functions`); best-of-rounds images/s of each and their ratio (goal c: >= 0.9)."""
    import torch

    from placebench.traverse import Traverse

    # decoded frames in memory, so neither side pays for the dataset's decoding or rendering
    frames = [np.asarray(database[i]) for i in range(len(database))]
    database = Traverse.from_function(len(frames), frames.__getitem__, fingerprint_source="extraction-timing",
                                      name="database")
    loc.build(database)  # fits what needs fitting once; the rounds then time extraction only
    extract, batches, forward = extraction_functions(loc, database)
    n = len(database)
    ext, fwd = [], []
    load0 = os.getloadavg()[0]
    for _ in range(rounds):
        with loc._threads.batched():  # the thread count build() gives its extraction, for both sides
            t0 = time.perf_counter()
            extract()
            ext.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            for b in batches:
                forward(b)
            fwd.append(time.perf_counter() - t0)
            threads = torch.get_num_threads()
    return {"localizer": getattr(loc, "name", type(loc).__name__), "images": n, "batch_size": loc.batch_size,
            "torch_threads": threads, "extraction_images_per_s": n / min(ext),
            "forward_images_per_s": n / min(fwd), "ratio": min(fwd) / min(ext),
            "round_ratios": [f / e for f, e in zip(fwd, ext)], "load_before": load0,
            "load_after": os.getloadavg()[0]}


def run_all(*, quick: bool = False, names: Sequence[str] = tuple(LOCALIZERS),
            busy_modes: Sequence[bool] = (False, True), progress: bool = True) -> list[LatencyResult]:
    """Every localizer of ``names`` on the synthetic route at 224 and on a 120x160 image tree, idle and busy."""
    n_db, n_q, rounds, block = (40, 12, 2, None) if quick else (111, 24, 24, 6)
    results = []
    with tempfile.TemporaryDirectory(prefix="placebench-latency-") as tmp:
        datasets = {"synthetic 224x224": synthetic_episode(n_db, n_q),
                    "image tree 120x160": image_tree(Path(tmp), n_db, n_q)}
        for dataset, (database, frames) in datasets.items():
            for name in names:
                loc = make_localizer(name)
                loc.build(database)
                for busy in busy_modes:
                    r = measure(name, database, frames, dataset=dataset, rounds=rounds, block=block, busy=busy,
                                best_threads=busy, localizer=loc, build=False)
                    results.append(r)
                    if progress:
                        print(f"{dataset:20s} {name:17s} {'busy' if busy else 'idle'}  localize p50 "
                              f"{r.localize_p50:7.2f} p90 {r.localize_p90:7.2f} | parts p50 {r.sum_p50:7.2f} p90 "
                              f"{r.sum_p90:7.2f} | ratio {r.ratio_p50:.3f} / {r.ratio_p90:.3f}  "
                              f"load {r.load_before:.2f}", flush=True)
    return results


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small databases, 2 rounds (a check of the script)")
    ap.add_argument("--localizers", default=",".join(LOCALIZERS))
    ap.add_argument("--idle-only", action="store_true")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    results = run_all(quick=args.quick, names=args.localizers.split(","),
                      busy_modes=(False,) if args.idle_only else (False, True))
    if args.json:
        from placebench.atomic import atomic_write

        atomic_write(args.json, json.dumps([asdict(r) for r in results], indent=1).encode())


if __name__ == "__main__":
    main()
