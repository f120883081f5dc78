"""Description-branch training (ALGORITHMS.md section 3.2): Branch-2 + NetVLAD with the triplet ranking loss.

BaseNet is frozen (``requires_grad=False``) and kept in eval mode (its batch-norm statistics stay the
scene-trained ones, so it is truly shared). Each epoch shuffles the training queries, splits them into
chunks of ``refresh_every`` (1000) queries and, before each chunk, recomputes the descriptors of every
training image (database and queries) in eval mode; tuples of ``batch_size`` (3) queries are mined from
that cache (:mod:`baselines.training.mining`) and trained with :func:`~baselines.training.triplets.triplet_loss`.
SGD (lr 1e-4, momentum 0.9, weight decay 1e-3) on Branch-2 + NetVLAD; lr x 0.5 every 5 epochs
(``StepLR(5, 0.5)`` stepped after each epoch: epochs 1-5 at 1e-4, 6-10 at 5e-5, ...; the reference steps
it with the 1-based epoch *before* each epoch, which halves one epoch earlier: 1-4, 5-9, ...). Validation
Recall@{1,5,10} after every epoch (and before the first, as epoch 0), the best Recall@5 kept, and training
stops once more than ``patience`` (5) epochs pass without improvement, or after ``epochs`` (30).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from baselines.training import state as st
from baselines.training.data import TripletData
from baselines.training.loaders import load_batch, plain_transform, resolve_device
from baselines.training.metrics_log import plot_curves, write_csv
from baselines.training.mining import MARGIN, HardNegativeMiner, compute_descriptors
from baselines.training.triplets import triplet_loss
from placebench import EpisodeData, GroundTruth, Traverse
from placebench.errors import TrainingDataError, TrainingDivergedError
from placebench.metrics import recall_at_k
from placebench.progress import show_progress

STATE_FILE = "netvlad_state.pt"
RESUME_KEYS = ("lr", "momentum", "weight_decay", "step_size", "gamma", "batch_size", "refresh_every", "n_neg",
               "n_sample", "n_candidates", "margin", "bn_mode", "seed", "image_size")


@dataclass
class NetVLADConfig:
    """Recipe settings; defaults are the reference's (``train.sh`` / ``arguments.py``)."""

    epochs: int = 30
    batch_size: int = 3
    cache_batch: int = 96
    workers: int = 0  # DataLoader workers decoding images for the cache refresh and validation
    refresh_every: int = 1000
    lr: float = 1e-4
    momentum: float = 0.9
    weight_decay: float = 1e-3
    step_size: int = 5
    gamma: float = 0.5
    patience: int = 5
    n_neg: int = 10
    n_sample: int = 1000
    n_candidates: int = 100
    margin: float = MARGIN
    # "train": every Branch-2 batch norm normalises with batch statistics and updates its running stats during
    # triplet training (the reference's model.train()); "eval": they keep the statistics the clusters were
    # fitted with (affine weights still trained): tuples of a few images give noisy batch statistics
    bn_mode: str = "train"
    image_size: tuple[int, int] | None = None
    ks: tuple[int, ...] = (1, 5, 10)
    select: str = "recall_at_5"
    seed: int = 0
    device: str = "auto"
    progress: bool = True
    plot: bool = True  # redraw the curve PNG after every epoch (the CSV is always written)


@dataclass
class RetrievalData:
    """Validation data: queries, a database and each query's positives (for Recall@K)."""

    database: Traverse
    queries: Traverse
    positives: list[np.ndarray]
    name: str = "val"

    @classmethod
    def from_episode(cls, episode: EpisodeData) -> RetrievalData:
        """The episode's own (hard) ground truth, as the benchmark scores it."""
        return cls(episode.database, episode.query, episode.ground_truth.all_positives(), episode.name)

    @classmethod
    def from_positions(cls, queries: Traverse, database: Traverse, *, radius: float = 25.0) -> RetrievalData:
        """Positives within ``radius`` metres (Pittsburgh's evaluation: 25 m)."""
        if not (queries.has_positions and database.has_positions):
            raise TrainingDataError(f"validation traverses {queries.name!r}/{database.name!r} need positions")
        gt = GroundTruth.from_radius(queries.positions, database.positions, radius)
        return cls(database, queries, gt.all_positives(), f"{queries.name}->{database.name}")

    @classmethod
    def concat(cls, parts: Sequence[RetrievalData], *, name: str = "val") -> RetrievalData:
        """Several validation routes as one retrieval problem (other routes' images are all negatives)."""
        from baselines.training.data import concat_traverses

        if len(parts) == 1:
            return parts[0]
        offsets = np.cumsum([0] + [len(p.database) for p in parts])
        return cls(concat_traverses([p.database for p in parts], name=f"{name}-db"),
                   concat_traverses([p.queries for p in parts], name=f"{name}-q"),
                   [x + offsets[k] for k, p in enumerate(parts) for x in p.positives], name)


@dataclass
class NetVLADResult:
    history: list[dict[str, float]] = field(default_factory=list)
    best: float = float("-inf")
    best_epoch: int = 0
    stopped_early: bool = False
    state_path: Path | None = None


class DescriptorNet(nn.Module):
    """``trained(frozen(x))`` with ``frozen`` always in eval mode and without gradients."""

    def __init__(self, frozen: nn.Module, trained: nn.Module, *, bn_mode: str = "train") -> None:
        super().__init__()
        if bn_mode not in ("train", "eval"):
            raise ValueError(f"bn_mode must be 'train' or 'eval', got {bn_mode!r}")
        self.frozen, self.trained, self.bn_mode = frozen, trained, bn_mode
        for p in self.frozen.parameters():
            p.requires_grad_(False)

    def train(self, mode: bool = True) -> DescriptorNet:
        super().train(mode)
        self.frozen.eval()
        if self.bn_mode == "eval":
            for mod in self.trained.modules():
                if isinstance(mod, nn.modules.batchnorm._BatchNorm):
                    mod.eval()
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            f = self.frozen(x)
        return self.trained(f)


def describe_images(net: nn.Module, images: Traverse, *, transform: Any, batch_size: int, device: torch.device,
                    progress: str | None = None, workers: int = 0) -> np.ndarray:
    """Eval-mode descriptors ``[N, D]`` float32 of every image of ``images`` (in order).

    ``workers > 0`` decodes images in DataLoader worker processes (full-resolution Pittsburgh JPEGs: decoding,
    not the network, bounds a GPU's cache refresh); the order and the result are the same.
    """
    from torch.utils.data import DataLoader

    from baselines.training.loaders import ImageDataset

    was_training = net.training
    net.eval()
    out: np.ndarray | None = None
    try:
        if workers > 0:
            loader = DataLoader(ImageDataset(images, transform), batch_size=batch_size, shuffle=False,
                                num_workers=workers)
            start = 0
            with torch.no_grad():
                for x, _ in loader:
                    block = net(x.to(device)).float().cpu().numpy()
                    if out is None:
                        out = np.empty((len(images), block.shape[1]), dtype=np.float32)
                    out[start:start + len(block)] = block
                    start += len(block)
            assert out is not None
            return out

        @torch.no_grad()
        def describe(idx: list[int]) -> np.ndarray:
            return net(load_batch(images, idx, transform).to(device)).float().cpu().numpy()

        return compute_descriptors(describe, images, len(images), batch_size=batch_size, progress=progress)
    finally:
        net.train(was_training)


def retrieval_recall(db: np.ndarray, q: np.ndarray, positives: Sequence[np.ndarray], ks: Sequence[int],
                     ) -> dict[str, float]:
    """Recall@K (denominator: queries with a positive) by exact L2 search (faiss ``IndexFlatL2``).

    Raises :class:`TrainingDivergedError` when a descriptor holds NaN/inf (faiss would rank nothing and
    Recall@K would fail on its ``-1`` padding, hiding the cause)."""
    import faiss

    for name, arr in (("database", db), ("query", q)):
        if not np.all(np.isfinite(arr)):
            rows = np.flatnonzero(~np.isfinite(arr).all(axis=1))
            raise TrainingDivergedError(f"{rows.size} {name} descriptor(s) hold NaN or inf (row {int(rows[0])}): "
                                        f"the network diverged; lower --lr (the state on disk is the last "
                                        f"epoch that finished)")

    index = faiss.IndexFlatL2(db.shape[1])
    index.add(np.ascontiguousarray(db, dtype=np.float32))
    _, rank = index.search(np.ascontiguousarray(q, dtype=np.float32), min(max(ks), db.shape[0]))
    res = recall_at_k(rankings=list(rank), positives=list(positives), ks=ks, n_db=db.shape[0])
    return {f"recall_at_{k}": res[f"recall_at_{k}_with_positive"] for k in ks}


def evaluate_retrieval(net: nn.Module, data: RetrievalData, *, transform: Any, batch_size: int,
                       device: torch.device, ks: Sequence[int] = (1, 5, 10), workers: int = 0) -> dict[str, float]:
    """Recall@K of ``net``'s descriptors on ``data`` (exact L2 search)."""
    db = describe_images(net, data.database, transform=transform, batch_size=batch_size, device=device,
                         workers=workers)
    q = describe_images(net, data.queries, transform=transform, batch_size=batch_size, device=device,
                        workers=workers)
    return retrieval_recall(db, q, data.positives, ks)


def train_netvlad(frozen: nn.Module, trained: nn.Module, train: TripletData, val: RetrievalData,
                  out_dir: str | Path, config: NetVLADConfig, *, resume: bool = True,
                  on_best: Callable[[int, dict[str, float]], None] | None = None,
                  stop_after: int | None = None, identity: dict[str, Any] | None = None) -> NetVLADResult:
    """Train ``trained`` (BaseNet features -> descriptor) with ``frozen`` (images -> BaseNet features) fixed.

    ``out_dir`` receives ``netvlad_state.pt`` (resumable), ``netvlad_metrics.csv`` and ``netvlad_curve.png``;
    ``on_best(epoch, row)`` runs when validation ``config.select`` improves (epoch 0 = before training).
    """
    if not isinstance(train, TripletData):
        raise TrainingDataError(f"triplet training needs TripletData (positions or ground truth), got "
                                f"{type(train).__name__}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(config.device)
    rng = st.seed_everything(config.seed)
    net = DescriptorNet(frozen, trained, bn_mode=config.bn_mode).to(device)
    params = [p for p in trained.parameters() if p.requires_grad]
    if not params:
        raise TrainingDataError("the trained part (Branch-2 + NetVLAD) has no trainable parameter")
    opt = torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=config.step_size, gamma=config.gamma)
    miner = HardNegativeMiner(train, n_sample=config.n_sample, n_candidates=config.n_candidates,
                              n_neg=config.n_neg, margin=config.margin)
    transform = plain_transform(config.image_size)
    result = NetVLADResult(state_path=out / STATE_FILE)
    cfg = asdict(config)
    cfg.update({f"identity.{k}": v for k, v in (identity or {}).items()})
    cfg["image_size"] = None if config.image_size is None else list(config.image_size)
    since_best, start = 0, 0
    if resume and result.state_path.exists():
        saved = st.load_state(result.state_path, recipe="netvlad")
        keys = RESUME_KEYS + tuple(k for k in cfg if k.startswith("identity."))
        st.check_resume_config(saved["config"], cfg, keys, str(result.state_path))
        trained.load_state_dict(saved["model"])
        opt.load_state_dict(saved["optimizer"])
        sched.load_state_dict(saved["scheduler"])
        st.restore_rng(saved["rng"], rng)
        miner.load_state_dict({"negative_cache": st.from_tensor_list(saved["extra"]["negative_cache"])})
        start, result.history = saved["epoch"], list(saved["history"])
        result.best, result.best_epoch = saved["extra"]["best"], saved["extra"]["best_epoch"]
        since_best = saved["extra"]["since_best"]
        result.stopped_early = since_best > config.patience
    ev = dict(transform=transform, batch_size=config.cache_batch, device=device, ks=config.ks,
              workers=config.workers)

    def record(epoch: int, row: dict[str, Any]) -> None:
        nonlocal since_best
        result.history.append(row)
        if row[config.select] > result.best:
            result.best, result.best_epoch, since_best = row[config.select], epoch, 0
            if on_best is not None:
                on_best(epoch, row)
        elif epoch > 0:
            since_best += 1
        st.save_state(result.state_path, recipe="netvlad", epoch=epoch, model=trained, optimizer=opt,
                      scheduler=sched, rng=rng, history=result.history, config=cfg,
                      extra={"best": result.best, "best_epoch": result.best_epoch, "since_best": since_best,
                             "negative_cache": st.to_tensor_list(miner.negative_cache)})
        write_csv(result.history, out / "netvlad_metrics.csv")
        if config.plot:
            plot_curves(result.history, out / "netvlad_curve.png", title="description branch (triplet loss)",
                        left=["train_loss"], right=[f"recall_at_{k}" for k in config.ks])

    if not result.history:
        t0 = time.perf_counter()
        row0 = {"epoch": 0, "lr": opt.param_groups[0]["lr"], "train_loss": math.nan, "tuples": 0, "skipped": 0}
        row0.update(evaluate_retrieval(net, val, **ev))
        row0["seconds"] = time.perf_counter() - t0
        record(0, row0)
    nq = train.n_queries
    done_here = 0
    for epoch in range(start + 1, config.epochs + 1):
        if result.stopped_early:
            break
        t0 = time.perf_counter()
        lr = opt.param_groups[0]["lr"]
        order = rng.permutation(nq)
        total, n_tuples, skipped, n_neg_total = 0.0, 0, 0, 0
        bar = tqdm(total=nq, desc=f"netvlad epoch {epoch}/{config.epochs}", leave=False,
                   disable=not show_progress(config.progress))
        for c0 in range(0, nq, config.refresh_every):
            chunk = order[c0:c0 + config.refresh_every]
            db_desc = describe_images(net, train.database, transform=transform, batch_size=config.cache_batch,
                                      device=device, workers=config.workers)
            q_desc = describe_images(net, train.queries, transform=transform, batch_size=config.cache_batch,
                                     device=device, workers=config.workers)
            net.train()
            for b0 in range(0, len(chunk), config.batch_size):
                qs = chunk[b0:b0 + config.batch_size]
                bar.update(len(qs))
                tuples, sk = miner.mine_many(qs, q_desc, db_desc, rng)
                skipped += sk
                if not tuples:
                    continue
                q_img = load_batch(train.queries, [t.query for t in tuples], transform)
                db_idx = [t.positive for t in tuples] + [int(n) for t in tuples for n in t.negatives]
                d_img = load_batch(train.database, db_idx, transform)
                emb = net(torch.cat([q_img, d_img]).to(device))
                b = len(tuples)
                owner = torch.tensor([k for k, t in enumerate(tuples) for _ in t.negatives], device=device)
                loss = triplet_loss(emb[:b], emb[b:2 * b], emb[2 * b:], owner, margin=config.margin)
                if not torch.isfinite(loss):
                    raise TrainingDivergedError(
                        f"train netvlad: the triplet loss is {loss.item()} at epoch {epoch}, query {c0 + b0} of "
                        f"{nq}: training diverged at learning rate {lr:g}; lower --lr (the state on disk is the "
                        f"last epoch that finished, --no-resume starts afresh)")
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += loss.item() * len(owner)
                n_neg_total += len(owner)
                n_tuples += b
        bar.close()
        sched.step()
        row = {"epoch": epoch, "lr": lr, "train_loss": total / n_neg_total if n_neg_total else math.nan,
               "tuples": n_tuples, "skipped": skipped}
        row.update(evaluate_retrieval(net, val, **ev))
        row["seconds"] = time.perf_counter() - t0
        record(epoch, row)
        if since_best > config.patience:
            result.stopped_early = True
        done_here += 1
        if stop_after is not None and done_here >= stop_after:
            break
    return result
