"""Interleaved timing of database extraction against the bare backbone (issue 6's 10% goal), for busy machines.

``benchmarks/test_unified_extraction.py`` (pytest-benchmark) times each variant in its own block of rounds, so
a load change between blocks shows up as a ratio. This script alternates the variants round by round and
reports per-variant min and median seconds per batch and images/s, plus each ratio to the backbone::

    python -m benchmarks.extraction_timing --rounds 7 --batch 16 --size 224 --batches 4 --threads 1

Variants (random-initialised networks, ``torch.inference_mode``, CPU): ``backbone`` torchvision
``mobilenet_v2(num_classes=365)`` forward of a preprocessed batch; ``descriptor`` ``UnifiedNet`` BaseNet +
Branch-2 + NetVLAD (K = 64) + PCA-whitening (20480 -> 2560) of the same batch; ``build``
``UnifiedLocalizer.build`` (cache off) on ``batches x batch`` uint8 frames: preprocessing + descriptor + indexing,
reported per batch (with one batch nothing overlaps the forward; from the second on, the prefetch thread
preprocesses batch i+1 during the forward of batch i).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

__all__ = ["main"]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--size", type=int, default=224)
    ap.add_argument("--batches", type=int, default=1,
                    help="build on batches x batch frames (prefetch overlaps preprocessing from the 2nd batch); "
                         "its time is reported per batch")
    ap.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    from torchvision import models

    from baselines.unified import UnifiedLocalizer, UnifiedNet
    from placebench.traverse import Traverse

    torch.manual_seed(0)
    backbone = models.mobilenet_v2(weights=None, num_classes=365).eval()
    net = UnifiedNet("mobilenet_v2", volume=11, num_clusters=64, pca_dim=2560, input_size=args.size).eval()
    with torch.no_grad():
        net.pca.set_projection(torch.randn(2560, net.netvlad_dim) / net.netvlad_dim ** 0.5, torch.zeros(2560))
    x = torch.randn(args.batch, 3, args.size, args.size)
    n = args.batch * args.batches
    frames = np.random.default_rng(0).integers(0, 256, size=(n, args.size * 3 // 4 + 8, args.size + 16, 3),
                                               dtype=np.uint8)
    database = Traverse.from_function(n, lambda i: frames[i], fingerprint_source="timing", name="db")
    localizer = UnifiedLocalizer(net=net, batch_size=args.batch, cache=False, progress=False)

    def run_backbone() -> None:
        with torch.inference_mode():
            backbone(x)

    def run_descriptor() -> None:
        with torch.inference_mode():
            net(x, scenes=False)

    variants = {"backbone": run_backbone, "descriptor": run_descriptor, "build": lambda: localizer.build(database)}
    for fn in variants.values():  # warm-up
        fn()
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(args.rounds):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) / (args.batches if name == "build" else 1))
    base_min, base_med = min(times["backbone"]), float(np.median(times["backbone"]))
    print(f"batch {args.batch}, {args.size}x{args.size}, {torch.get_num_threads()} torch thread(s), "
          f"{args.rounds} interleaved rounds, build on {n} frames (times per batch)")
    for name, ts in times.items():
        mn, med = min(ts), float(np.median(ts))
        print(f"{name:10s} min {mn:.3f} s  median {med:.3f} s  {args.batch / med:6.1f} img/s  "
              f"ratio to backbone: min {mn / base_min:.3f}  median {med / base_med:.3f}")


if __name__ == "__main__":
    main()
