"""``placebench train scene|clusters|netvlad|pca``: the paper's training recipe from the command line.

Registered through the ``placebench.commands`` entry-point group (the core never imports torch). The four
stages chain through unified checkpoints::

    placebench train scene    ... --out runs/scene             -> runs/scene/scene.pt (best val top-1)
    placebench train clusters --checkpoint runs/scene/scene.pt ... --out runs/clusters.pt
    placebench train netvlad  --checkpoint runs/clusters.pt    ... --out runs/netvlad -> runs/netvlad/netvlad.pt
    placebench train pca      --checkpoint runs/netvlad/netvlad.pt ... --out runs/unified.pt

Inputs: ``--synthetic PRESET --seeds 0,1,2`` (the built-in route; ``--val-seeds`` for held-out routes),
``--dataset NAME --root DIR --split train`` (``--val-split val``; e.g. pittsburgh30k), ``--imagefolder DIR``
(``--val-imagefolder``) and ``--places365-list FILE --root DIR`` (``--val-list``, ``--categories``).
Every input is loaded and checked before a model is built or trained.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Any

from placebench.errors import TrainingDataError

# --------------------------------------------------------------------------------------------------------
# argument helpers
# --------------------------------------------------------------------------------------------------------


def _ints(text: str) -> list[int]:
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not out:
        raise argparse.ArgumentTypeError("expected at least one integer")
    return out


def _size(text: str) -> tuple[int, int]:
    vals = _ints(text.replace("x", ","))
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2 or min(vals) <= 0:
        raise argparse.ArgumentTypeError(f"expected H,W (or one number for a square), got {text!r}")
    return vals[0], vals[1]


def _option(text: str) -> tuple[str, Any]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    try:
        return key.strip(), json.loads(value)
    except json.JSONDecodeError:
        return key.strip(), value


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, cuda:1 ...")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds everything random, the fresh network included: the same seed and inputs give the "
                        "same metrics CSV and checkpoint on the CPU")
    p.add_argument("--deterministic", action="store_true",
                   help="also make CUDA runs repeatable: torch.use_deterministic_algorithms(True), cuDNN "
                        "benchmarking off (slower; CPU runs are repeatable without it)")
    p.add_argument("--no-progress", action="store_true", help="hide the tqdm progress bars")
    p.add_argument("--no-plot", action="store_true", help="write the metrics CSV but not the curve PNG")


def _add_place_data(p: argparse.ArgumentParser, *, val: bool) -> None:
    g = p.add_argument_group("place-recognition data (one of --synthetic / --dataset)")
    g.add_argument("--synthetic", metavar="PRESET", help="the built-in synthetic route (easy, hard, assistive)")
    g.add_argument("--seeds", type=_ints, default=[0, 1, 2], help="training routes' seeds (default 0,1,2)")
    g.add_argument("--num-frames", type=int, default=None, help="synthetic database frames per route")
    g.add_argument("--synthetic-option", type=_option, action="append", default=[], metavar="KEY=VALUE",
                   help="any synthetic parameter override (repeatable)")
    g.add_argument("--dataset", metavar="NAME", help="a registered dataset, e.g. pittsburgh30k")
    g.add_argument("--root", help="the dataset's local copy")
    g.add_argument("--split", default="train", help="the dataset's training split (default train)")
    g.add_argument("--dataset-option", type=_option, action="append", default=[], metavar="KEY=VALUE")
    g.add_argument("--image-size", type=_size, default=None, metavar="H,W",
                   help="resize images when decoded (synthetic: the rendered size; default: native)")
    if val:
        g.add_argument("--val-seeds", type=_ints, default=[100, 101], help="held-out synthetic routes (100,101)")
        g.add_argument("--val-split", default="val", help="the dataset's validation split (default val)")


def _add_model_source(p: argparse.ArgumentParser, *, allow_init: bool) -> None:
    g = p.add_argument_group("model")
    g.add_argument("--checkpoint", help="a unified checkpoint to start from")
    if allow_init:
        g.add_argument("--init", choices=("imagenet", "random"), default=None,
                       help="start from a fresh network instead: torchvision ImageNet weights from the local cache "
                            "(the MobileNetV2* variant) or random weights")
    g.add_argument("--backbone", default=None, help="expected/new backbone (mobilenet_v2, shufflenet_v2_x1_0)")
    g.add_argument("--volume", type=int, default=11)
    g.add_argument("--num-clusters", type=int, default=64)


# --------------------------------------------------------------------------------------------------------
# data loading (everything is loaded and checked before any model exists)
# --------------------------------------------------------------------------------------------------------


def _synthetic(args: argparse.Namespace, seeds: list[int]) -> list[Any]:
    from placebench.datasets import synthetic

    kw: dict[str, Any] = dict(args.synthetic_option)
    if args.num_frames is not None:
        kw["num_frames"] = args.num_frames
    if args.image_size is not None:
        kw["image_size"] = tuple(args.image_size)
    from baselines.training.data import materialize_episode

    # synthetic frames are rendered on demand; training reads each many times, so render each once
    return [materialize_episode(synthetic(preset=args.synthetic, seed=s, **kw), progress=not args.no_progress)
            for s in seeds]


def place_episodes(args: argparse.Namespace, *, validation: bool = False) -> list[Any]:
    """The EpisodeData of the training (or validation) routes named by the arguments."""
    if args.synthetic and args.dataset:
        raise TrainingDataError("give one of --synthetic and --dataset, not both")
    if args.synthetic:
        seeds = args.val_seeds if validation else args.seeds
        if validation and set(seeds) & set(args.seeds):
            raise TrainingDataError(f"validation seeds {seeds} overlap the training seeds {args.seeds}; held-out "
                                    "routes need other seeds")
        return _synthetic(args, seeds)
    if args.dataset:
        from placebench.datasets import load

        opts = dict(args.dataset_option)
        opts["split"] = args.val_split if validation else args.split
        return [load(args.dataset, args.root, image_size=args.image_size, **opts)]
    if getattr(args, "imagefolder", None) or getattr(args, "places365_list", None):
        raise TrainingDataError("a class-labelled image set has no positions or ground truth; this stage needs a "
                                "place-recognition dataset (--synthetic PRESET or --dataset NAME --root DIR)")
    raise TrainingDataError("no training data: give --synthetic PRESET [--seeds ...] or --dataset NAME --root DIR")


def scene_sets(args: argparse.Namespace) -> tuple[Any, Any]:
    """(train, val) SceneData from the arguments."""
    from baselines.training import data as d

    chosen = [k for k in ("synthetic", "imagefolder", "places365_list") if getattr(args, k, None)]
    if len(chosen) != 1:
        raise TrainingDataError("give exactly one of --synthetic, --imagefolder, --places365-list "
                                f"(got {chosen or 'none'})")
    size = tuple(args.image_size) if args.image_size else None
    if args.synthetic:
        if set(args.val_seeds) & set(args.seeds):
            raise TrainingDataError(f"validation seeds {args.val_seeds} overlap the training seeds {args.seeds}")
        tr, va = _synthetic(args, args.seeds), _synthetic(args, args.val_seeds)
        classes = tr[0].scene_classes
        for ep in tr + va:
            if tuple(ep.scene_classes) != tuple(classes):
                raise TrainingDataError(f"synthetic routes disagree on the scene vocabulary: {ep.name!r} has "
                                        f"{ep.scene_classes}, the first has {classes}")
        train = d.scenes_from_traverses([t for ep in tr for t in (ep.database, ep.query)], classes,
                                        name=f"synthetic {args.synthetic} seeds {args.seeds}")
        val = d.scenes_from_traverses([t for ep in va for t in (ep.database, ep.query)], classes,
                                      name=f"synthetic {args.synthetic} seeds {args.val_seeds}",
                                      single_label_only=False)
        return train, val
    if args.imagefolder:
        if not args.val_imagefolder:
            raise TrainingDataError("--imagefolder needs --val-imagefolder (a held-out tree with the same classes)")
        train = d.image_folder(args.imagefolder, image_size=size)
        return train, d.image_folder(args.val_imagefolder, image_size=size, classes=train.classes)
    if not args.root:
        raise TrainingDataError("--places365-list needs --root (the folder the listed paths are relative to)")
    if not args.val_list:
        raise TrainingDataError("--places365-list needs --val-list (places365_val.txt) and optionally --val-root")
    cats = args.categories
    train = d.places365_list(args.places365_list, args.root, categories=cats, image_size=size)
    val = d.places365_list(args.val_list, args.val_root or args.root, categories=cats or train.classes,
                           image_size=size)
    return train, val


def _db_images(episodes: list[Any]) -> Any:
    from baselines.training.data import concat_traverses

    return episodes[0].database if len(episodes) == 1 else concat_traverses([e.database for e in episodes],
                                                                            name="databases")


def _model(args: argparse.Namespace, *, classes: tuple[str, ...] | None = None, need_checkpoint: bool = False) -> Any:
    from baselines.training import model as m

    init = getattr(args, "init", None)
    if args.checkpoint and init:
        raise TrainingDataError("give --checkpoint or --init, not both")
    if args.checkpoint:
        return m.load(args.checkpoint, expect_backbone=args.backbone)
    if need_checkpoint or not init:
        raise TrainingDataError("this stage needs --checkpoint CKPT" + ("" if need_checkpoint else " or --init "
                                                                         "imagenet|random"))
    size = getattr(args, "input_size", 224)
    # no PCA layer until the pca stage fits one (an unfitted layer would announce a dimension it cannot give)
    return m.build(backbone=args.backbone or "mobilenet_v2", volume=args.volume, num_clusters=args.num_clusters,
                   pca_dim=None, classes=classes, init=init, input_size=size)


def _seed(args: argparse.Namespace) -> None:
    """Seed every generator from ``--seed`` before anything random happens (the network's initialisation, a
    sample of images); with ``--deterministic`` also restrict torch to deterministic kernels."""
    import os

    from baselines.training.state import seed_everything

    if getattr(args, "deterministic", False):
        import torch

        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # what deterministic cuBLAS needs
        torch.use_deterministic_algorithms(True)
        torch.backends.cudnn.benchmark = False
    seed_everything(args.seed)


def _resolution(meta: dict[str, Any], stage: str, args: argparse.Namespace) -> dict[str, Any]:
    """``meta["resolution"]`` after a place stage: per stage the frame size its images were fed at, ``[H, W]``
    (``--image-size``) or ``"native"`` (as decoded: full-resolution Pittsburgh, docs/algorithms.md section 1.3). The
    localizer evaluates a checkpoint at this size (``placebench reproduce pittsburgh30k``)."""
    prior = meta.get("resolution")
    out = dict(prior) if isinstance(prior, dict) else {}
    out[stage] = list(args.image_size) if args.image_size else "native"
    return out


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _config_from(cls: type, args: argparse.Namespace, **extra: Any) -> Any:
    """Build a recipe dataclass from the namespace (same field names), with ``extra`` overriding."""
    kw = {f.name: getattr(args, f.name) for f in fields(cls) if getattr(args, f.name, None) is not None}
    kw.update(extra)
    return cls(**kw)


# --------------------------------------------------------------------------------------------------------
# the four stages
# --------------------------------------------------------------------------------------------------------


def run_scene(args: argparse.Namespace) -> int:
    from baselines.training import model as m
    from baselines.training.scene import SceneConfig, chance_top1, train_scene

    _seed(args)
    train, val = scene_sets(args)
    train.require_classes(2)
    net = m.drop_pca(_model(args, classes=train.classes), stage="scene")
    names = net.config.class_names
    if names is not None and tuple(names) != tuple(train.classes):
        train, val = train.remap(names), val.remap(names)
    elif names is None and net.config.num_classes != len(train.classes):
        raise TrainingDataError(f"the network has {net.config.num_classes} unnamed classes, the data "
                                f"{len(train.classes)}; start from --init or a checkpoint with class names")
    out = Path(args.out)
    cfg = _config_from(SceneConfig, args, progress=not args.no_progress, plot=not args.no_plot)
    ckpt = out / "scene.pt"

    def on_best(epoch: int, row: dict[str, float]) -> None:
        m.sync_place_branch(net)  # Branch-2 starts from the scene-trained blocks (§1.3)
        m.save(net, ckpt, stage="scene", meta={"epoch": epoch, **{k: row[k] for k in ("val_top1", "val_top5")},
                                               "data": train.name})

    _say(f"scene training: {len(train)} images, {len(set(train.labels.tolist()))} classes; val {len(val)} images "
         f"(chance top-1: {chance_top1(train, val)})")
    res = train_scene(m.SceneNet(net), train, val, out, cfg, resume=not args.no_resume, on_best=on_best,
                      identity={**m.describe_config(net), "data": train.name})
    last = res.history[-1] if res.history else {}
    print(json.dumps({"checkpoint": str(ckpt), "best_epoch": res.best_epoch, "best_val_top1": res.best_top1,
                      "last": last}, default=float))
    return 0


def run_clusters(args: argparse.Namespace) -> int:
    from baselines.training import model as m
    from baselines.training.clusters import init_clusters

    _seed(args)
    episodes = place_episodes(args)
    images = _db_images(episodes)
    net = m.drop_pca(_model(args), stage="clusters")
    res = init_clusters(m.PlaceEncoder(net), net.netvlad, images, n_images=args.images, per_image=args.per_image,
                        niter=args.niter, variant=args.variant, batch_size=args.batch_size, seed=args.seed,
                        device=args.device, progress=not args.no_progress)
    meta = dict(getattr(net, "checkpoint_meta", {}) or {})
    meta.update({"clusters": {"images": res.n_images, "features": res.n_features, "alpha": res.alpha,
                              "variant": args.variant, "data": [e.name for e in episodes]},
                 "resolution": _resolution(meta, "clusters", args)})
    m.save(net.cpu(), args.out, meta=meta, stage="clusters")
    print(json.dumps({"checkpoint": args.out, "alpha": res.alpha, "features": res.n_features,
                      "images": res.n_images}))
    return 0


def run_netvlad(args: argparse.Namespace) -> int:
    from baselines.training import model as m
    from baselines.training.data import TripletData
    from baselines.training.description_branch import NetVLADConfig, RetrievalData, train_netvlad

    _seed(args)
    episodes = place_episodes(args)
    train = TripletData.concat([TripletData.from_episode(e, positive_radius=args.positive_radius,
                                                         negative_radius=args.negative_radius, use=args.tuples)
                                for e in episodes], name="train")
    val_eps = place_episodes(args, validation=True)
    val = RetrievalData.concat([RetrievalData.from_episode(e) for e in val_eps])
    net = m.drop_pca(_model(args, need_checkpoint=True), stage="netvlad")
    if "clusters" not in m.provenance(net).stages:
        _say("warning: the checkpoint records no cluster initialisation; run `placebench train clusters` first")
    net.freeze_base()
    out = Path(args.out)
    ckpt = out / "netvlad.pt"
    cfg = _config_from(NetVLADConfig, args, progress=not args.no_progress, plot=not args.no_plot,
                       image_size=None)
    base_meta = dict(getattr(net, "checkpoint_meta", {}) or {})
    base_meta["resolution"] = _resolution(base_meta, "netvlad", args)

    def on_best(epoch: int, row: dict[str, float]) -> None:
        m.save(net, ckpt, stage="netvlad", meta={**base_meta, "epoch": epoch,
                                                 **{k: v for k, v in row.items() if k.startswith("recall_at_")}})

    _say(f"triplet training: {train.n_queries} queries ({train.dropped} dropped without positive/negative), "
         f"{len(train.database)} database images; val {len(val.queries)} queries")
    res = train_netvlad(net.base, m.PlaceHead(net), train, val, out, cfg, resume=not args.no_resume,
                        on_best=on_best, identity={**m.describe_config(net), "checkpoint": str(args.checkpoint)})
    print(json.dumps({"checkpoint": str(ckpt), "best_epoch": res.best_epoch, "best": res.best,
                      "stopped_early": res.stopped_early, "epoch0": res.history[0], "last": res.history[-1]},
                     default=lambda v: None if isinstance(v, float) and math.isnan(v) else float(v)))
    return 0


def run_pca(args: argparse.Namespace) -> int:
    import numpy as np
    import torch

    from baselines.training import model as m
    from baselines.training.data import concat_traverses
    from baselines.training.loaders import load_batch, plain_transform, resolve_device
    from baselines.training.pca import describe_sample, fit_pca, sample_indices
    from baselines.unified import PCAWhitening

    _seed(args)
    episodes = place_episodes(args)
    images = concat_traverses([t for e in episodes for t in (e.database, e.query)], name="pca-images")
    net = _model(args, need_checkpoint=True)
    if args.dim >= args.samples:
        raise TrainingDataError(f"--dim {args.dim} needs more than {args.dim} samples, got --samples {args.samples}")
    device = resolve_device(args.device)
    vec = m.NetVLADVector(net).to(device).eval()
    transform = plain_transform(None)

    @torch.no_grad()
    def describe(idx: list[int]) -> np.ndarray:
        return vec(load_batch(images, idx, transform).to(device)).cpu().numpy()

    idx = sample_indices(len(images), args.samples, seed=args.sample_seed)
    x = describe_sample(describe, idx, batch_size=args.batch_size, progress=not args.no_progress)
    fit = fit_pca(x, args.dim, overwrite=True)
    del x
    out_net = m.with_pca_dim(net.cpu(), args.dim, args.whitening)
    out_net.pca = PCAWhitening.from_fit(fit, variant=args.whitening)
    meta = dict(getattr(net, "checkpoint_meta", {}) or {})
    meta.update({"pca": {"samples": args.samples, "dim": args.dim, "whitening": args.whitening,
                         "sample_seed": args.sample_seed, "images": len(images)},
                 "resolution": _resolution(meta, "pca", args)})
    m.save(out_net, args.out, meta=meta, stage="pca")
    fit.save(Path(args.out).with_suffix(".pca.npz"))
    print(json.dumps({"checkpoint": args.out, "dim": args.dim, "samples": args.samples,
                      "top_singular_values": [float(v) for v in fit.singular_values[:5]]}))
    return 0


# --------------------------------------------------------------------------------------------------------
# parser
# --------------------------------------------------------------------------------------------------------


def _scene_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("scene", help="train BaseNet + the scene branch (Places365 recipe, docs/algorithms.md 3.1)")
    g = p.add_argument_group("scene data (one of --synthetic / --imagefolder / --places365-list)")
    g.add_argument("--synthetic", metavar="PRESET")
    g.add_argument("--seeds", type=_ints, default=[0, 1, 2])
    g.add_argument("--val-seeds", type=_ints, default=[100, 101])
    g.add_argument("--num-frames", type=int, default=None)
    g.add_argument("--synthetic-option", type=_option, action="append", default=[], metavar="KEY=VALUE")
    g.add_argument("--imagefolder", metavar="DIR", help="root/<class>/<image> tree")
    g.add_argument("--val-imagefolder", metavar="DIR")
    g.add_argument("--places365-list", metavar="FILE", help="places365_train_standard.txt")
    g.add_argument("--val-list", metavar="FILE", help="places365_val.txt")
    g.add_argument("--root", metavar="DIR", help="folder the list's paths are relative to")
    g.add_argument("--val-root", metavar="DIR", help="folder of the validation images (default --root)")
    g.add_argument("--categories", metavar="FILE", help="categories_places365.txt (class names)")
    g.add_argument("--image-size", type=_size, default=None, metavar="H,W", help="decode-time resize")
    _add_model_source(p, allow_init=True)
    r = p.add_argument_group("recipe")
    r.add_argument("--epochs", type=int, default=90)
    r.add_argument("--batch-size", type=int, default=256)
    r.add_argument("--lr", type=float, default=0.01)
    r.add_argument("--momentum", type=float, default=0.9)
    r.add_argument("--weight-decay", type=float, default=1e-4)
    r.add_argument("--step-size", type=int, default=30)
    r.add_argument("--gamma", type=float, default=0.1)
    r.add_argument("--input-size", type=int, default=224, help="crop size (224)")
    r.add_argument("--workers", type=int, default=0)
    p.add_argument("--out", required=True, help="run folder (state, metrics CSV, curve, scene.pt)")
    p.add_argument("--no-resume", action="store_true", help="start over even if the run folder has a state")
    _add_common(p)
    p.set_defaults(func=run_scene)
    return p


def _clusters_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("clusters", help="NetVLAD cluster initialisation (faiss k-means, docs/algorithms.md section 2)")
    _add_place_data(p, val=False)
    _add_model_source(p, allow_init=True)
    p.add_argument("--images", type=int, default=500, help="database images sampled (500)")
    p.add_argument("--per-image", type=int, default=100, help="local features per image (100)")
    p.add_argument("--niter", type=int, default=100)
    p.add_argument("--variant", choices=("eq3", "code"), default="eq3", help="alpha/bias form (docs/algorithms.md 2)")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--input-size", type=int, default=224,
                   help="with --init: the square crop the localizer feeds the network (recorded in the checkpoint)")
    p.add_argument("--out", required=True, help="output unified checkpoint")
    _add_common(p)
    p.set_defaults(func=run_clusters)
    return p


def _netvlad_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("netvlad", help="triplet training of Branch-2 + NetVLAD (docs/algorithms.md section 3.2)")
    _add_place_data(p, val=True)
    _add_model_source(p, allow_init=False)
    t = p.add_argument_group("tuples")
    t.add_argument("--tuples", choices=("auto", "positions", "ground_truth"), default="auto",
                   help="positives/negatives from positions (10 m / 25 m) or the episode's ground truth")
    t.add_argument("--positive-radius", type=float, default=10.0)
    t.add_argument("--negative-radius", type=float, default=25.0)
    r = p.add_argument_group("recipe")
    for name, typ, default in (("epochs", int, 30), ("batch-size", int, 3), ("cache-batch", int, 96),
                               ("refresh-every", int, 1000), ("lr", float, 1e-4), ("momentum", float, 0.9),
                               ("weight-decay", float, 1e-3), ("step-size", int, 5), ("gamma", float, 0.5),
                               ("patience", int, 5), ("n-neg", int, 10), ("n-sample", int, 1000),
                               ("n-candidates", int, 100), ("workers", int, 0)):
        r.add_argument(f"--{name}", type=typ, default=default)
    r.add_argument("--branch-bn", dest="bn_mode", choices=("train", "eval"), default=None,
                   help="Branch-2 batch norms during triplet training: 'train' (batch statistics, the reference's "
                        "model.train()) or 'eval' (the statistics the clusters were fitted with; affine weights "
                        "still trained); default: NetVLADConfig's")
    p.add_argument("--out", required=True, help="run folder (state, metrics CSV, curve, netvlad.pt)")
    p.add_argument("--no-resume", action="store_true")
    _add_common(p)
    p.set_defaults(func=run_netvlad)
    return p


def _pca_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("pca", help="fit the PCA-whitening layer (docs/algorithms.md section 4)")
    _add_place_data(p, val=False)
    _add_model_source(p, allow_init=False)
    p.add_argument("--samples", type=int, default=10000, help="images sampled with replacement (10000)")
    p.add_argument("--sample-seed", type=int, default=123)
    p.add_argument("--dim", type=int, default=2560)
    p.add_argument("--whitening", choices=("code", "standard"), default="code")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--out", required=True, help="output unified checkpoint (the fit also goes to OUT.pca.npz)")
    _add_common(p)
    p.set_defaults(func=run_pca)
    return p


#: the stages, as data: name -> parser builder
STAGES: dict[str, Callable[[Any], argparse.ArgumentParser]] = {
    "scene": _scene_parser, "clusters": _clusters_parser, "netvlad": _netvlad_parser, "pca": _pca_parser,
}


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``placebench train`` and its stages."""
    p = subparsers.add_parser("train", help="train the unified network (scene, clusters, netvlad, pca)",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="stage", metavar="STAGE")
    sub.required = True
    for build in STAGES.values():
        build(sub)
    return p
