"""Study: NetVLAD with k-means clusters on real ImageNet MobileNetV2 features vs ``pixel-nn`` on the synthetic route.

The issue of the comparison localizers asked for a test that this untrained NetVLAD beats ``pixel-nn`` on
the synthetic ``assistive`` preset. This script measures it over the configurations that could make it
hold, so that the answer is a table rather than one number::

    python -m benchmarks.netvlad_vs_pixels --preset assistive --num-frames 80 --sizes 224 --clusters 8,16,64 \
        --pca 32,128
    python -m benchmarks.netvlad_vs_pixels --preset assistive --num-frames 80 --query-like-database season

Both methods see the same frames. ``pixel-nn`` is :class:`baselines.sanity.PixelNNLocalizer`'s descriptor;
NetVLAD is the unified network's description branch with the ImageNet weights
(:func:`baselines.unified_imagenet.imagenet_unified_net`; ``--layer`` taps an earlier MobileNetV2 block
instead), preprocessed as docs/algorithms.md section 1.3 (smaller-edge resize, centre crop, ImageNet mean/std) and its
clusters fitted by docs/algorithms.md section 2 on the database (k-means on channel-normalised local features, Eq. 3
initialisation), exactly as ``unified-imagenet`` does at ``build``. Also reported: mean-pooled normalised
local features (no clusters), the flattened map (spatial layout kept), optional PCA-whitening fitted on the
database descriptors, and each descriptor through the shared online cone sequence matcher (top-5, similarity
1/d, as ``unified``). Metrics: Recall@1 over queries with a positive, and ``max_f1`` of the single-frame
answers (confidence = cosine similarity) or of the sequence answers (confidence = uniqueness ratio).
``--query-like-database season`` (or ``appearance``: season, time of day, sun and clouds) gives the query
traverse the database's conditions, to find which change decides the result.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

LIKE_DATABASE = {"none": (), "season": ("season",),
                 "appearance": ("season", "time_of_day", "cloudiness", "sun_azimuth_deg")}


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)


def score(db: np.ndarray, q: np.ndarray, positives: list[np.ndarray], *, sequence: bool = True) -> dict[str, float]:
    """Recall@1 and max F1 of cosine NN (and of the cone matcher over its top 5) for descriptors ``db``/``q``."""
    from baselines.sequence import ConeMatcher
    from placebench.metrics import localization_summary, recall_at_k

    sims = _unit(q) @ _unit(db).T

    def r1(answers: np.ndarray) -> float:  # over the queries with a positive
        return recall_at_k(rankings=np.asarray(answers)[:, None], positives=positives,
                           ks=(1,))["recall_at_1_with_positive"]

    best = sims.argmax(axis=1)
    out = {"R@1": r1(best), "max_f1": localization_summary(answers=best, confidences=sims.max(axis=1),
                                                            positives=positives, n_db=len(db))["max_f1"]}
    if sequence:
        matcher = ConeMatcher(len(db), n_q=10, v_min=0.4, v_max=2.5, window=10)
        answers, ratios = [], []
        for row in sims:
            hits = np.argsort(-row, kind="stable")[:5]
            dist = np.sqrt(np.maximum(2.0 - 2.0 * row[hits], 0.0))
            res = matcher.step(hits, 1.0 / np.maximum(dist, 1e-12))
            answers.append(res.best)
            ratios.append(res.ratio)
        seq = np.asarray(answers)
        out["seq R@1"] = r1(seq)
        out["seq max_f1"] = localization_summary(answers=seq, confidences=np.asarray(ratios), positives=positives,
                                                 n_db=len(db))["max_f1"]
    return {k: round(float(v), 3) for k, v in out.items()}


def pca_whiten(db: np.ndarray, q: np.ndarray, dim: int) -> tuple[np.ndarray, np.ndarray]:
    """PCA-whitening fitted on ``db`` (centre, top ``dim`` <= min(n - 1, D) components, divide by their std)."""
    mean = db.mean(axis=0)
    _, s, vt = np.linalg.svd(db - mean, full_matrices=False)
    dim = min(int(dim), len(db) - 1, db.shape[1])
    proj = vt[:dim] / (s[:dim, None] / np.sqrt(len(db) - 1) + 1e-9)
    return (db - mean) @ proj.T, (q - mean) @ proj.T


def run(args: argparse.Namespace) -> list[dict[str, Any]]:
    import torch

    from baselines.sanity import pixel_descriptors
    from baselines.unified.localizer import preprocess
    from baselines.unified.netvlad import NetVLAD, kmeans_centroids, sample_local_features
    from baselines.unified_imagenet import imagenet_unified_net
    from placebench.datasets import synthetic
    from placebench.synthetic.presets import resolve

    torch.set_num_threads(args.threads)
    overrides: dict[str, Any] = {}
    if LIKE_DATABASE[args.query_like_database]:
        database = resolve(args.preset)["database"]
        overrides["query"] = {k: database[k] for k in LIKE_DATABASE[args.query_like_database]}
    ep = synthetic(preset=args.preset, seed=args.seed, num_frames=args.num_frames, image_size=tuple(args.image_size),
                   **overrides)
    db = [ep.database[i] for i in range(len(ep.database))]
    q = [ep.query[i] for i in range(len(ep.query))]
    if args.grey:
        db, q = ([np.repeat(x.mean(axis=2, keepdims=True).astype(np.uint8), 3, axis=2) for x in xs] for xs in (db, q))
    positives = [ep.ground_truth.positives(i) for i in range(len(q))]
    head = {"preset": args.preset, "seed": args.seed, "n_db": len(db), "n_q": len(q),
            "q_with_positive": sum(len(p) > 0 for p in positives), "query_like_database": args.query_like_database,
            "grey": args.grey, "layer": args.layer}
    print(json.dumps(head), flush=True)
    rows = [{"method": "pixel-nn (32x64 patch-normalised grey)", **score(pixel_descriptors(db), pixel_descriptors(q),
                                                                          positives)}]
    print(json.dumps(rows[-1]), flush=True)
    if args.layer == 18:
        trunk = imagenet_unified_net(volume=11, num_clusters=8).place_features  # BaseNet + Branch-2
    else:
        from torchvision.models import mobilenet_v2

        from baselines.unified_imagenet import imagenet_mobilenet_v2_path

        model = mobilenet_v2(weights=None)
        model.load_state_dict(torch.load(imagenet_mobilenet_v2_path(), map_location="cpu", weights_only=True))
        trunk = model.features[:args.layer].eval()
    for size in args.sizes:
        t0 = time.perf_counter()
        with torch.inference_mode():
            maps = [torch.cat([trunk(torch.stack([preprocess(x, size) for x in xs[i:i + 16]]))
                               for i in range(0, len(xs), 16)]) for xs in (db, q)]
        fd, fq = maps
        print(f"input {size}: Branch-2 map {tuple(fd.shape[1:])}, extracted in {time.perf_counter() - t0:.1f} s",
              file=sys.stderr, flush=True)

        def mean_pool(f: torch.Tensor) -> np.ndarray:
            return torch.nn.functional.normalize(f, dim=1).mean(dim=(2, 3)).numpy()

        rows.append({"method": f"mean-pooled local features, input {size}", **score(mean_pool(fd), mean_pool(fq),
                                                                                     positives)})
        print(json.dumps(rows[-1]), flush=True)

        def flatten(f: torch.Tensor) -> np.ndarray:  # spatially ordered, like Suenderhauf's flattened conv3
            return torch.nn.functional.normalize(f, dim=1).flatten(1).numpy()

        rows.append({"method": f"flattened normalised map (spatial layout kept), input {size}",
                     **score(flatten(fd), flatten(fq), positives)})
        print(json.dumps(rows[-1]), flush=True)
        local = sample_local_features(fd, 100, generator=torch.Generator().manual_seed(0)).numpy()
        for k in args.clusters:
            layer = NetVLAD(k, fd.shape[1])
            layer.init_from_clusters(kmeans_centroids(local, k, niter=100, seed=0), local)
            with torch.inference_mode():
                vd, vq = layer(fd).numpy().astype(np.float64), layer(fq).numpy().astype(np.float64)
            name = f"NetVLAD K={k}, input {size} ({local.shape[0]} local features)"
            rows.append({"method": name, **score(vd, vq, positives)})
            print(json.dumps(rows[-1]), flush=True)
            for dim in args.pca:
                wd, wq = pca_whiten(vd, vq, dim)
                rows.append({"method": f"NetVLAD K={k}, input {size}, PCA-whitened to {wd.shape[1]}",
                             **score(wd, wq, positives)})
                print(json.dumps(rows[-1]), flush=True)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump({**head, "rows": rows}, fh, indent=1)
    return rows


def _ints(text: str) -> list[int]:
    return [int(v) for v in text.split(",") if v]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.netvlad_vs_pixels", description=__doc__.split("\n")[0])
    parser.add_argument("--preset", default="assistive")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-frames", type=int, default=80)
    parser.add_argument("--image-size", type=_ints, default=[224, 224], help="H,W of the rendered frames")
    parser.add_argument("--sizes", type=_ints, default=[224], help="network input sizes (docs/algorithms.md 1.3)")
    parser.add_argument("--clusters", type=_ints, default=[8, 16, 64], help="NetVLAD K values")
    parser.add_argument("--pca", type=_ints, default=[], help="PCA-whitening dimensions (fitted on the database)")
    parser.add_argument("--layer", type=int, default=18,
                        help="MobileNetV2 features[:LAYER] (18: the unified Branch-2 output; 14: 96-d mid level)")
    parser.add_argument("--grey", action="store_true", help="feed the network grey frames (colour ablation)")
    parser.add_argument("--query-like-database", choices=sorted(LIKE_DATABASE), default="none")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--out", help="write the table as JSON here")
    run(parser.parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
