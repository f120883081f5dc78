"""Does cone sequence matching beat single-image retrieval of the same descriptors on the synthetic route, and
how many retrieval hits per frame should the cone count?

For each preset and seed of the synthetic route: build a ``unified`` localizer (random initialisation or
ImageNet MobileNetV2, NetVLAD clusters fitted on the database), extract the database and query descriptors
once, then score on the same descriptors

* ``single``: the retrieval top-1, confidence ``1 / d`` (``sequence=False``);
* ``cone h``: exact top-5 -> sparse ``1 / d`` -> online cone matching counting each frame's top ``h`` hits
  (``cone_hits = h``; 1 is the default, the authors' counting; 5 sums every retrieved hit, this project's
  earlier rule), confidence the uniqueness ratio;

under the route's hard ground truth (``radius``: 3 m on ``hard`` = +-2 frames) and its soft one
(``soft_radius``). Per variant: the precision with every frame answered (``P all``: the best match of every
frame, the ratio ignored), max-F1 over the whole ratio sweep, and F1 at the paper's operating point
(``mu`` = 1.2). Also: Recall@1 against chance (the mean positive-set size / database size), the share of
query frames on detours (no positive: every answer there is a false positive), and the signed offset
``answer - true place`` of each variant on the route (the true place: the database frame nearest to the
query's position; detour frames left out), whose distribution ``--plot`` draws: it shows *why* the sum
of five hits goes wrong (the backward cone of a later vertex covers more of a hit cluster, so the answer
runs ahead of the walker).

This is exactly what ``placebench.evaluate`` computes for the localizers (tested in
``tests/baselines/test_unified_localizer.py``), except that query descriptors are extracted in batches.

    python -m benchmarks.sequence_study --weights random --input-size 64 --image-size 48 64 \\
        --num-frames 40 --clusters 16 --seeds 0 1 2
    python -m benchmarks.sequence_study --weights imagenet --input-size 160 --image-size 120 160 \\
        --num-frames 100 --clusters 32 --presets easy hard assistive --seeds 0 1 2 \\
        --plot docs/cone_hits_offsets.png
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["main", "study"]

#: The offsets ``answer - true place`` the plot resolves; larger ones fall into its two outer bins.
OFFSET_RANGE = 8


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


def _descriptors(ep: Any, weights: str, input_size: int, clusters: int,
                 cache_dir: str | None) -> tuple[np.ndarray, np.ndarray]:
    """(database, query) descriptors of one route, the query ones extracted in batches of 32."""
    from baselines.unified.localizer import preprocess

    loc = _localizer(weights, input_size, clusters, cache_dir)
    loc.build(ep.database)
    db = np.asarray(loc._index.descriptors)
    n = len(ep.query)
    with torch.inference_mode():
        batches = [torch.stack([preprocess(ep.query[i], input_size) for i in range(s, min(s + 32, n))])
                   for s in range(0, n, 32)]
        q = np.concatenate([loc.net(x, scenes=False).descriptor.float().numpy() for x in batches])
    return db, q


def study(*, preset: str = "hard", seed: int = 0, num_frames: int = 100, image_size: tuple[int, int] = (120, 160),
          weights: str = "imagenet", input_size: int = 160, clusters: int = 32, mu: float = 1.2,
          hits: tuple[int, ...] = (1, 2, 5), cache_dir: str | None = None,
          offsets: dict[str, list[int]] | None = None) -> dict[str, Any]:
    """One route: the numbers of the module docstring as a flat dict. ``offsets``, when given, collects each
    variant's on-route ``answer - true place`` values (keys ``"single"``, ``"cone 1"``, ...)."""
    from baselines.retrieval import ExactIndex
    from baselines.sequence import cone_match, decide
    from placebench.metrics import localization_summary
    from placebench.synthetic.route import synthetic

    t0 = time.perf_counter()
    ep = synthetic(preset, seed=seed, num_frames=num_frames, image_size=tuple(image_size))
    db, q = _descriptors(ep, weights, input_size, clusters, cache_dir)
    n = len(q)
    idx, dist = ExactIndex(db).search(q, 5)
    sim = 1.0 / np.maximum(dist, 1e-12)
    dense = np.zeros((n, len(db)))
    np.put_along_axis(dense, idx, sim, axis=1)
    variants = {"single": (idx[:, 0], sim[:, 0], idx[:, 0])}  # name -> (best, confidence, answers at mu)
    for h in hits:
        best, ratio = cone_match(dense, cone_hits=h)
        variants[f"cone {h}"] = (best, ratio, decide(best, ratio, mu))
    md_q, md_d = ep.query.metadata, ep.database.metadata
    on_route = np.asarray(md_q["detour"]) < 0
    qxy = np.column_stack([md_q["east"], md_q["north"]]).astype(np.float64)
    dxy = np.column_stack([md_d["east"], md_d["north"]]).astype(np.float64)
    nearest = np.argmin(((qxy[:, None, :] - dxy[None]) ** 2).sum(-1), axis=1)
    out: dict[str, Any] = {"preset": preset, "seed": seed, "weights": weights, "input_size": input_size,
                           "image_size": list(image_size), "clusters": clusters, "n_db": len(db), "n_query": n,
                           "detour_share": round(float(1 - on_route.mean()), 3)}
    for name, (best, _, _) in variants.items():
        offset = (best - nearest)[on_route]
        if offsets is not None:
            offsets.setdefault(name, []).extend(offset.tolist())
        near = offset[np.abs(offset) <= OFFSET_RANGE]
        out[f"{name} lead"] = round(float(np.mean(near)), 2) if near.size else float("nan")
    for gt, soft in (("hard", False), ("soft", True)):
        pos = [ep.ground_truth.positives(i, soft=soft) for i in range(n)]
        has = np.array([len(p) > 0 for p in pos])
        out[f"{gt} R@1"] = round(float(np.mean([idx[i, 0] in pos[i] for i in np.flatnonzero(has)])), 3)
        out[f"{gt} chance"] = round(float(np.mean([len(p) for p in pos if len(p)]) / len(db)), 3)
        for name, (best, conf, decided) in variants.items():
            every = localization_summary(answers=best, confidences=conf, positives=pos, n_db=len(db))
            at_mu = localization_summary(answers=decided, confidences=conf, positives=pos, n_db=len(db))
            out[f"{gt} {name} P all"] = round(every["precision"], 3)
            out[f"{gt} {name} max F1"] = round(every["max_f1"], 3)
            out[f"{gt} {name} F1 at mu"] = round(at_mu["f1"], 3)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    return out


def _columns(hits: tuple[int, ...]) -> list[str]:
    names = ["single", *(f"cone {h}" for h in hits)]
    cols = ["seed", "detour_share", "hard R@1", "hard chance"]
    cols += [f"hard {v} P all" for v in names] + [f"hard {v} max F1" for v in names]
    cols += [f"hard {v} F1 at mu" for v in names[1:]] + [f"soft {v} max F1" for v in names]
    cols += [f"{v} lead" for v in names]
    return cols


def plot_offsets(offsets: dict[str, dict[str, list[int]]], path: str | Path, *, title: str) -> None:
    """One panel per preset: the share of on-route frames at each offset ``answer - true place`` per
    variant (offsets beyond +-OFFSET_RANGE pooled in the outer bins), with each variant's mean offset within
    the range in the legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = list(offsets)
    fig, axes = plt.subplots(1, len(presets), figsize=(5.2 * len(presets), 4.0), squeeze=False,
                             constrained_layout=True)
    bins = np.arange(-OFFSET_RANGE, OFFSET_RANGE + 1)
    for ax, preset in zip(axes[0], presets):
        variants = list(offsets[preset])
        width = 0.8 / len(variants)
        for k, name in enumerate(variants):
            o = np.clip(np.asarray(offsets[preset][name]), -OFFSET_RANGE, OFFSET_RANGE)
            share = np.array([(o == b).mean() for b in bins])
            near = np.asarray(offsets[preset][name])
            near = near[np.abs(near) <= OFFSET_RANGE]
            ax.bar(bins + (k - (len(variants) - 1) / 2) * width, share, width=width,
                   label=f"{name} (mean {near.mean():+.2f})" if near.size else name)
        ax.axvline(0, color="black", lw=0.8)
        ax.set_xticks(bins[::2])
        ax.set_xticklabels([f"<={b}" if b == -OFFSET_RANGE else f">={b}" if b == OFFSET_RANGE else str(b)
                            for b in bins[::2]])
        ax.set_xlabel("answer - true place (database frames)")
        ax.set_ylabel("share of on-route query frames")
        ax.set_title(preset, usetex=False)
        ax.legend(fontsize=8)
    fig.suptitle(title, usetex=False)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--presets", nargs="+", default=["hard"])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--hits", type=int, nargs="+", default=[1, 2, 5], help="cone_hits values (default 1 2 5)")
    ap.add_argument("--num-frames", type=int, default=100)
    ap.add_argument("--image-size", type=int, nargs=2, default=[120, 160])
    ap.add_argument("--weights", choices=["random", "imagenet"], default="imagenet")
    ap.add_argument("--input-size", type=int, default=160)
    ap.add_argument("--clusters", type=int, default=32)
    ap.add_argument("--mu", type=float, default=1.2)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    ap.add_argument("--cache-dir", default=None, help="descriptor cache (default: none)")
    ap.add_argument("--plot", default=None, help="write the offset distributions to this PNG")
    ap.add_argument("--json", action="store_true", help="one JSON line per route instead of tables")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    hits = tuple(args.hits)
    cols = _columns(hits)
    offsets: dict[str, dict[str, list[int]]] = {}
    for preset in args.presets:
        rows = []
        if not args.json:
            print(f"\n{preset}, {args.weights} weights, input {args.input_size}, frames {tuple(args.image_size)}, "
                  f"{args.num_frames} database frames, K={args.clusters}, mu={args.mu}")
            print("| " + " | ".join(cols) + " |")
            print("|" + "---|" * len(cols))
        for seed in args.seeds:
            r = study(preset=preset, seed=seed, num_frames=args.num_frames, image_size=tuple(args.image_size),
                      weights=args.weights, input_size=args.input_size, clusters=args.clusters, mu=args.mu,
                      hits=hits, cache_dir=args.cache_dir, offsets=offsets.setdefault(preset, {}))
            rows.append(r)
            print(json.dumps(r) if args.json else "| " + " | ".join(str(r[k]) for k in cols) + " |", flush=True)
        if not args.json and len(rows) > 1:
            mean = {k: round(float(np.nanmean([r[k] for r in rows])), 3) for k in cols[1:]}
            print("| mean | " + " | ".join(str(mean[k]) for k in cols[1:]) + " |")
    if args.plot:
        plot_offsets(offsets, args.plot, title=f"cone hits per frame: where the answer lands ({args.weights} "
                                               f"MobileNetV2 + NetVLAD, seeds {', '.join(map(str, args.seeds))})")
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
