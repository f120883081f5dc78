"""Does cone sequence matching beat single-image retrieval of the same descriptors on the synthetic route?

For each seed of the synthetic route (``hard`` preset by default): build a ``unified`` localizer (random
initialisation or ImageNet MobileNetV2, NetVLAD clusters fitted on the database), extract the database and
query descriptors once, then score on the same descriptors

* ``single``: the retrieval top-1, confidence ``1 / d`` (``sequence=False``);
* ``seq``: exact top-5 -> sparse ``1 / d`` -> online cone matching, answer when the uniqueness ratio > mu
  (1.2, the paper's operating point), confidence the ratio; ``seq max F1 (mu>=1)``: the same with every best
  match answered, so the PR sweep covers every ratio (docs/algorithms.md section 7: mu swept from 1.0 up);

under the route's hard ground truth (``radius``, 3 m on ``hard`` = +-2 frames) and its soft one
(``soft_radius``, 6 m). Also reported: Recall@1 against chance (the mean positive-set size / database size),
the share of query frames on detours (no positive: every answer there is a false positive) and the median
signed offset of the sequence answers from the nearest database frame (on-route frames within +-8).

This is exactly what ``placebench.evaluate`` computes for the two localizers (tested in
``tests/baselines/test_unified_localizer.py``), except that query descriptors are extracted in batches.

    python -m benchmarks.sequence_study --weights random --input-size 64 --image-size 48 64 \\
        --num-frames 40 --clusters 16 --seeds 0 1 2
    python -m benchmarks.sequence_study --weights imagenet --input-size 160 --image-size 120 160 \\
        --num-frames 100 --clusters 32 --seeds 0 1 2
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
import torch

__all__ = ["main", "study"]


def _localizer(weights: str, input_size: int, clusters: int, cache_dir: str | None) -> Any:
    from baselines.unified.localizer import UnifiedLocalizer

    common = dict(num_clusters=clusters, input_size=input_size, cluster_iterations=10, progress=False,
                  cache=cache_dir is not None, cache_dir=cache_dir)
    if weights == "random":
        return UnifiedLocalizer(weights="random", **common)
    if weights == "imagenet":
        from baselines.unified_imagenet import imagenet_unified_net

        net = imagenet_unified_net(num_clusters=clusters)
        return UnifiedLocalizer(net=net, **{k: v for k, v in common.items() if k != "num_clusters"})
    raise SystemExit(f"--weights must be 'random' or 'imagenet', got {weights!r}")


def study(*, preset: str = "hard", seed: int = 0, num_frames: int = 100, image_size: tuple[int, int] = (120, 160),
          weights: str = "imagenet", input_size: int = 160, clusters: int = 32, mu: float = 1.2,
          cache_dir: str | None = None) -> dict[str, Any]:
    """One route seed: the numbers of the module docstring as a flat dict."""
    from baselines.retrieval import ExactIndex
    from baselines.sequence import cone_match, decide
    from baselines.unified.localizer import preprocess
    from placebench.metrics import localization_summary
    from placebench.synthetic.route import synthetic

    t0 = time.perf_counter()
    ep = synthetic(preset, seed=seed, num_frames=num_frames, image_size=tuple(image_size))
    loc = _localizer(weights, input_size, clusters, cache_dir)
    loc.build(ep.database)
    db = np.asarray(loc._index.descriptors)
    n = len(ep.query)
    with torch.inference_mode():
        batches = [torch.stack([preprocess(ep.query[i], input_size) for i in range(s, min(s + 32, n))])
                   for s in range(0, n, 32)]
        q = np.concatenate([loc.net(x, scenes=False).descriptor.float().numpy() for x in batches])
    idx, dist = ExactIndex(db).search(q, 5)
    sim = 1.0 / np.maximum(dist, 1e-12)
    dense = np.zeros((n, len(db)))
    np.put_along_axis(dense, idx, sim, axis=1)
    best, ratio = cone_match(dense)
    seq_answers = decide(best, ratio, mu)
    md_q, md_d = ep.query.metadata, ep.database.metadata
    on_route = np.asarray(md_q["detour"]) < 0
    qxy = np.column_stack([md_q["east"], md_q["north"]]).astype(np.float64)
    dxy = np.column_stack([md_d["east"], md_d["north"]]).astype(np.float64)
    nearest = np.argmin(((qxy[:, None, :] - dxy[None]) ** 2).sum(-1), axis=1)
    offset = (best - nearest)[on_route]
    offset = offset[np.abs(offset) <= 8]
    out: dict[str, Any] = {"preset": preset, "seed": seed, "weights": weights, "input_size": input_size,
                           "image_size": list(image_size), "clusters": clusters, "n_db": len(db), "n_query": n,
                           "detour_share": round(float(1 - on_route.mean()), 3),
                           "median_lead": float(np.median(offset)) if offset.size else float("nan")}
    for gt, soft in (("hard", False), ("soft", True)):
        pos = [ep.ground_truth.positives(i, soft=soft) for i in range(n)]
        has = np.array([len(p) > 0 for p in pos])
        single = localization_summary(answers=idx[:, 0], confidences=sim[:, 0], positives=pos, n_db=len(db))
        seq = localization_summary(answers=seq_answers, confidences=ratio, positives=pos, n_db=len(db))
        seq_all = localization_summary(answers=best, confidences=ratio, positives=pos, n_db=len(db))
        out[f"{gt}_recall1"] = round(float(np.mean([idx[i, 0] in pos[i] for i in np.flatnonzero(has)])), 3)
        out[f"{gt}_chance"] = round(float(np.mean([len(p) for p in pos if len(p)]) / len(db)), 3)
        out[f"{gt}_single_f1"] = round(single["f1"], 3)
        out[f"{gt}_single_max_f1"] = round(single["max_f1"], 3)
        out[f"{gt}_seq_f1"] = round(seq["f1"], 3)
        out[f"{gt}_seq_max_f1"] = round(seq_all["max_f1"], 3)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


_COLUMNS = [("seed", "seed"), ("n_db", "db"), ("n_query", "queries"), ("detour_share", "detour"),
            ("hard_recall1", "R@1"), ("hard_chance", "chance"),
            ("hard_single_f1", "single F1"), ("hard_seq_f1", "seq F1 (mu 1.2)"),
            ("hard_single_max_f1", "single maxF1"), ("hard_seq_max_f1", "seq maxF1"),
            ("soft_single_f1", "soft: single F1"), ("soft_seq_f1", "soft: seq F1"),
            ("median_lead", "lead")]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="hard")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--num-frames", type=int, default=100)
    ap.add_argument("--image-size", type=int, nargs=2, default=[120, 160])
    ap.add_argument("--weights", choices=["random", "imagenet"], default="imagenet")
    ap.add_argument("--input-size", type=int, default=160)
    ap.add_argument("--clusters", type=int, default=32)
    ap.add_argument("--mu", type=float, default=1.2)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    ap.add_argument("--cache-dir", default=None, help="descriptor cache (default: none)")
    ap.add_argument("--json", action="store_true", help="one JSON line per seed instead of a table")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    rows = []
    if not args.json:
        print(f"{args.preset}, {args.weights} weights, input {args.input_size}, frames {tuple(args.image_size)}, "
              f"{args.num_frames} database frames, K={args.clusters}, mu={args.mu}")
        print("| " + " | ".join(h for _, h in _COLUMNS) + " |")
        print("|" + "---|" * len(_COLUMNS))
    for seed in args.seeds:
        r = study(preset=args.preset, seed=seed, num_frames=args.num_frames, image_size=tuple(args.image_size),
                  weights=args.weights, input_size=args.input_size, clusters=args.clusters, mu=args.mu,
                  cache_dir=args.cache_dir)
        rows.append(r)
        print(json.dumps(r) if args.json else "| " + " | ".join(str(r[k]) for k, _ in _COLUMNS) + " |", flush=True)
    if not args.json and len(rows) > 1:
        mean = {k: round(float(np.mean([r[k] for r in rows])), 3) for k, _ in _COLUMNS if k != "seed"}
        print("| mean | " + " | ".join(str(mean[k]) for k, _ in _COLUMNS[1:]) + " |")


if __name__ == "__main__":
    main()
