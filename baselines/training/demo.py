"""The whole recipe on synthetic routes, with the figures that show it learns (``python -m baselines.training.demo``).

Training routes come from some seeds, validation routes (early stopping) from others and the *test* routes,
on which every figure is measured, from still others, so nothing is measured on what was trained on:

1. scene branch on the scene-training routes' labels (``scene_seeds``, by default the training routes) -> top-1
   on the test routes vs chance, from the epoch with the best validation top-1 (the recipe's rule);
2. Branch-2 <- Branch-1, NetVLAD clusters from the training databases -> test Recall@K ("cluster-initialised");
3. triplet training (the recipe's tuples: positives within 10 m, negatives beyond 25 m; ``--tuples
   ground_truth`` for the route's own 3 m / 6 m) -> test Recall@K ("triplet-trained");
4. PCA-whitening fit -> a unified checkpoint, run unchanged by the ``unified`` localizer on the test routes
   against the same localizer without training (``weights="random"``: random network, clusters fitted on
   the database by the localizer itself) and, when the ImageNet weights are cached, ``weights=IMAGENET1K_V1``.

Writes ``OUT/demo.json`` (all figures), the per-stage CSVs and curves, ``OUT/training_curves.png`` (both
stages side by side: docs/training.md's figure) and the checkpoints.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class DemoConfig:
    # the defaults are the configuration tests/baselines/training/test_learning_slow.py runs
    preset: str = "hard"
    num_frames: int = 70
    image_size: int = 96
    train_seeds: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    scene_seeds: tuple[int, ...] = (0, 1, 2, 3, 4, 5)  # the scene stage's training routes
    val_seeds: tuple[int, ...] = (100, 101, 102)  # three routes: one 70-frame route picks epochs by noise
    test_seeds: tuple[int, ...] = (200, 201, 202, 203, 204, 205)
    init: str = "imagenet"
    scene_epochs: int = 2
    scene_batch: int = 32
    scene_lr: float = 0.01
    cluster_images: int = 140
    cluster_per_image: int = 100
    netvlad_epochs: int = 5
    netvlad_lr: float = 1e-4  # the recipe's; 1e-3 lost validation Recall@1 within one epoch here
    n_neg: int = 5
    # Branch-2 batch norms during triplet training (NetVLADConfig.bn_mode): "eval" keeps the statistics the
    # clusters were fitted with; batch statistics of 3 tuples ("train", the reference's) lost Recall@1 here
    netvlad_bn: str = "eval"
    # the recipe's tuples: positives within 10 m, negatives beyond 25 m ("positions"); "ground_truth" uses the
    # preset's 3 m / 6 m, what Recall@K is scored against
    tuples: str = "positions"
    n_sample: int = 200
    pca_dim: int = 128
    pca_samples: int = 600
    localizer_eval: bool = True
    seed: int = 0
    device: str = "auto"
    progress: bool = True
    extra: dict[str, Any] = field(default_factory=dict)


def _episodes(cfg: DemoConfig, seeds: tuple[int, ...]) -> list[Any]:
    from baselines.training.data import materialize_episode
    from placebench.datasets import synthetic

    size = (cfg.image_size, cfg.image_size)
    return [materialize_episode(synthetic(preset=cfg.preset, seed=s, num_frames=cfg.num_frames, image_size=size))
            for s in seeds]


def _clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _localizer_figures(localizer: Any, episodes: list[Any]) -> dict[str, float]:
    from placebench.env.core import PlaceRecognitionEnv
    from placebench.evaluation import evaluate

    keys = ("precision", "recall", "recall_paper", "f1", "max_f1", "auprc", "recall_at_1_with_positive",
            "recall_at_5_with_positive", "scene_precision_at_1")
    rows = []
    for ep in episodes:
        rep = evaluate(localizer, PlaceRecognitionEnv(ep), progress=False)
        rows.append({k: float(rep.summary[k]) for k in keys if k in rep.summary})
    return {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}


def run_demo(out_dir: str | Path, cfg: DemoConfig) -> dict[str, Any]:
    """Run the four stages and return (and write) the figures."""
    import torch

    from baselines.training import model as m
    from baselines.training.clusters import init_clusters
    from baselines.training.data import TripletData, scenes_from_traverses
    from baselines.training.description_branch import NetVLADConfig, RetrievalData, evaluate_retrieval, train_netvlad
    from baselines.training.loaders import plain_transform, resolve_device
    from baselines.training.metrics_log import split_timing
    from baselines.training.pca import describe_sample, fit_pca, sample_indices
    from baselines.training.scene import SceneConfig, chance_top1, evaluate_scene, train_scene
    from baselines.training.state import seed_everything
    from baselines.unified import PCAWhitening
    from placebench.atomic import atomic_write
    from placebench.errors import TrainingDataError

    if cfg.tuples not in ("auto", "positions", "ground_truth"):  # checked before anything is trained
        raise TrainingDataError(f"tuples must be 'auto', 'positions' or 'ground_truth', got {cfg.tuples!r}")
    if cfg.netvlad_bn not in ("train", "eval"):
        raise TrainingDataError(f"netvlad_bn must be 'train' or 'eval', got {cfg.netvlad_bn!r}")
    held_out = set(cfg.val_seeds) | set(cfg.test_seeds)
    if held_out & (set(cfg.train_seeds) | set(cfg.scene_seeds)) or set(cfg.val_seeds) & set(cfg.test_seeds):
        raise TrainingDataError(f"seeds overlap: training {cfg.train_seeds} / scene {cfg.scene_seeds}, validation "
                                f"{cfg.val_seeds}, test {cfg.test_seeds} must be disjoint")
    if cfg.init == "imagenet":  # the weights are looked up before any route is rendered or trained on
        from baselines.unified.weights import find_weights_file

        find_weights_file("mobilenet_v2-b0353104.pth", who="the demo's --init imagenet (torchvision's ImageNet "
                          "MobileNetV2)", otherwise=", or run it with --init random")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    device = resolve_device(cfg.device)
    train_eps, val_eps, test_eps = (_episodes(cfg, s) for s in (cfg.train_seeds, cfg.val_seeds, cfg.test_seeds))
    by_seed = dict(zip(cfg.train_seeds, train_eps))
    extra = tuple(sd for sd in cfg.scene_seeds if sd not in by_seed)
    by_seed.update(zip(extra, _episodes(cfg, extra)))
    scene_eps = [by_seed[sd] for sd in cfg.scene_seeds]
    classes = tuple(train_eps[0].scene_classes)
    figs: dict[str, Any] = {"config": {k: v for k, v in vars(cfg).items()}, "device": str(device)}

    def dump() -> None:  # after every stage, so an interrupted demo keeps the figures so far
        figs.setdefault("timing", {})["total_s"] = time.perf_counter() - t_start  # wall clock: apart, too
        atomic_write(out / "demo.json", json.dumps(_clean(figs), indent=1))

    def history(rows: list[dict[str, float]], stage: str) -> list[dict[str, float]]:
        """The metrics of ``rows``; their wall-clock columns go to ``figs["timing"]`` (the rest depends on the
        seed and the inputs only, so two seeded runs write the same figures)."""
        metrics, timing = split_timing(rows)
        figs.setdefault("timing", {})[stage] = timing
        return metrics

    seed_everything(cfg.seed)  # before the network is built: its initial weights come from the seed too
    net = m.build(init=cfg.init, classes=classes, pca_dim=None, input_size=cfg.image_size)

    # 1. scene branch ------------------------------------------------------------------------------------
    def scenes(eps: list[Any], single: bool) -> Any:
        return scenes_from_traverses([t for e in eps for t in (e.database, e.query)], classes,
                                     single_label_only=single)

    s_train, s_val, s_test = scenes(scene_eps, True), scenes(val_eps, False), scenes(test_eps, False)
    ev = dict(input_size=cfg.image_size, batch_size=64, device=device)
    scene_net = m.SceneNet(net)
    before = evaluate_scene(scene_net.to(device), s_test, **ev)
    if cfg.scene_epochs > 0:
        scfg = SceneConfig(epochs=cfg.scene_epochs, batch_size=cfg.scene_batch, lr=cfg.scene_lr,
                           input_size=cfg.image_size, seed=cfg.seed, device=str(device), progress=cfg.progress)
        best: dict[str, Any] = {}

        def keep_best(epoch: int, row: dict[str, float]) -> None:  # the recipe keeps the best val top-1
            best["state"] = {k: v.detach().clone() for k, v in scene_net.state_dict().items()}

        sres = train_scene(scene_net, s_train, s_val, out / "scene", scfg, on_best=keep_best)
        if "state" in best:
            scene_net.load_state_dict(best["state"])
        after = evaluate_scene(scene_net, s_test, **ev)
        figs["scene"] = {"train_images": len(s_train), "test_images": len(s_test), "best_epoch": sres.best_epoch,
                         "chance_top1": chance_top1(s_train, s_test), "test_before": before, "test_after": after,
                         "history": history(sres.history, "scene")}
        m.sync_place_branch(net)
        net.provenance = m.provenance(net).then("scene")
        dump()

    # 2. clusters ----------------------------------------------------------------------------------------
    from baselines.training.data import concat_traverses

    dbs = concat_traverses([e.database for e in train_eps], name="train-db")
    cres = init_clusters(m.PlaceEncoder(net), net.netvlad, dbs, n_images=cfg.cluster_images,
                         per_image=cfg.cluster_per_image, seed=cfg.seed, device=device, progress=cfg.progress)
    test = RetrievalData.concat([RetrievalData.from_episode(e) for e in test_eps], name="test")
    per_route = [RetrievalData.from_episode(e) for e in test_eps]
    rcfg = dict(transform=plain_transform(None), batch_size=64, device=device)
    descr = m.PlaceHead(net)

    from baselines.training.description_branch import DescriptorNet

    dnet = DescriptorNet(net.base, descr).to(device)
    clustered = {"joint": evaluate_retrieval(dnet, test, **rcfg),
                 "per_route": [evaluate_retrieval(dnet, r, **rcfg) for r in per_route]}
    figs["clusters"] = {"alpha": cres.alpha, "features": cres.n_features, "test": clustered}
    dump()
    m.save(net.cpu(), out / "clusters.pt", stage="clusters",
           meta={"clusters": {"alpha": cres.alpha, "features": cres.n_features}})
    net.provenance = m.provenance(net).then("clusters")

    # 3. triplet training --------------------------------------------------------------------------------
    train = TripletData.concat([TripletData.from_episode(e, use=cfg.tuples) for e in train_eps], name="train")
    val = RetrievalData.concat([RetrievalData.from_episode(e) for e in val_eps], name="val")
    net.freeze_base()
    ncfg = NetVLADConfig(epochs=cfg.netvlad_epochs, lr=cfg.netvlad_lr, n_neg=cfg.n_neg, n_sample=cfg.n_sample,
                         seed=cfg.seed, device=str(device), progress=cfg.progress, cache_batch=64,
                         bn_mode=cfg.netvlad_bn)

    def on_best(epoch: int, row: dict[str, float]) -> None:
        m.save(net, out / "netvlad.pt", stage="netvlad", meta={"epoch": epoch})

    nres = train_netvlad(net.base, descr, train, val, out / "netvlad", ncfg, on_best=on_best)
    net = m.load(out / "netvlad.pt")  # the best epoch by validation Recall@5
    net.to(device)
    dnet = DescriptorNet(net.base, m.PlaceHead(net)).to(device)
    trained = {"joint": evaluate_retrieval(dnet, test, **rcfg),
               "per_route": [evaluate_retrieval(dnet, r, **rcfg) for r in per_route]}
    figs["netvlad"] = {"train_queries": train.n_queries, "dropped": train.dropped, "best_epoch": nres.best_epoch,
                       "test": trained, "history": history(nres.history, "netvlad")}
    dump()
    from baselines.training.metrics_log import plot_panels

    panels = [{"history": figs["netvlad"]["history"], "title": f"description branch (triplet loss; best val R@5: epoch "
               f"{nres.best_epoch})", "left": ["train_loss"], "right": [f"recall_at_{k}" for k in ncfg.ks]}]
    if "scene" in figs:
        panels.insert(0, {"history": figs["scene"]["history"], "title": "scene branch",
                          "left": ["train_loss", "val_loss"], "right": ["train_top1", "val_top1", "val_top5"]})
    plot_panels(panels, out / "training_curves.png")

    # 4. PCA + the unified localizer ---------------------------------------------------------------------
    from baselines.training.loaders import load_batch

    images = concat_traverses([t for e in train_eps for t in (e.database, e.query)], name="pca")
    vec = m.NetVLADVector(net).to(device).eval()
    tf = plain_transform(None)

    @torch.no_grad()
    def describe(idx: list[int]) -> np.ndarray:
        return vec(load_batch(images, idx, tf).to(device)).cpu().numpy()

    x = describe_sample(describe, sample_indices(len(images), cfg.pca_samples), batch_size=64, progress=False)
    fit = fit_pca(x, cfg.pca_dim, overwrite=True)
    final = m.with_pca_dim(net.cpu(), cfg.pca_dim)
    final.pca = PCAWhitening.from_fit(fit)
    ckpt = m.save(final, out / "unified.pt", stage="pca", meta={"demo": True})
    figs["pca"] = {"dim": cfg.pca_dim, "samples": cfg.pca_samples}
    dump()

    if cfg.localizer_eval:
        from baselines.unified.localizer import UnifiedLocalizer

        common = dict(cache=False, progress=False, device=str(device), batch_size=32)
        loc = {"trained_checkpoint": _localizer_figures(UnifiedLocalizer(ckpt, **common), test_eps),
               "untrained_random": _localizer_figures(
                   UnifiedLocalizer(weights="random", input_size=cfg.image_size, cluster_images=cfg.cluster_images,
                                    seed=cfg.seed, **common), test_eps)}
        try:
            loc["untrained_imagenet"] = _localizer_figures(
                UnifiedLocalizer(weights="IMAGENET1K_V1", input_size=cfg.image_size,
                                 cluster_images=cfg.cluster_images, seed=cfg.seed, **common), test_eps)
        except Exception as exc:  # ImageNet weights not cached here: report why
            loc["untrained_imagenet"] = {"skipped": f"{type(exc).__name__}: {str(exc)[:200]}"}
        figs["localizer"] = loc
    dump()
    return _clean(figs)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.training.demo", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    for f, v in vars(DemoConfig()).items():
        if f == "extra":
            continue
        if isinstance(v, bool):
            p.add_argument(f"--{f.replace('_', '-')}", type=lambda s: s.lower() in ("1", "true", "yes"), default=v)
        elif isinstance(v, tuple):
            p.add_argument(f"--{f.replace('_', '-')}", type=lambda s: tuple(int(x) for x in s.split(",")), default=v)
        else:
            p.add_argument(f"--{f.replace('_', '-')}", type=type(v), default=v)
    args = vars(p.parse_args(argv))
    out = args.pop("out")
    from placebench.errors import PlacebenchError

    try:
        figs = run_demo(out, DemoConfig(**args))
    except PlacebenchError as exc:  # bad settings, missing weights: one line, no traceback (like placebench)
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    summary = {k: figs[k] for k in ("clusters", "netvlad", "localizer") if k in figs}
    for k in summary.values():
        if isinstance(k, dict):
            k.pop("history", None)
    if "scene" in figs:
        summary["scene"] = {k: figs["scene"][k] for k in ("chance_top1", "test_before", "test_after")}
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
