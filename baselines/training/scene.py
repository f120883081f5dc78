"""Scene-branch training (ALGORITHMS.md section 3.1): BaseNet + Branch-1 as a classifier.

Cross-entropy on ``RandomResizedCrop`` + flip crops; SGD (lr 0.01, momentum 0.9, weight decay 1e-4), the
learning rate multiplied by 0.1 every 30 epochs (``StepLR(30, 0.1)`` stepped after each epoch); validation
top-1 / top-5 after every epoch (a guess is a hit when it is one of the image's labels); the best
validation top-1 is kept. Every epoch rewrites the resumable state (:mod:`baselines.training.state`), the
metrics CSV and the curve PNG.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader
from tqdm.auto import tqdm

from baselines.training import state as st
from baselines.training.data import SceneData
from baselines.training.loaders import ImageDataset, resolve_device, scene_train_transform, scene_val_transform
from baselines.training.metrics_log import plot_curves, write_csv
from placebench.progress import show_progress

STATE_FILE = "scene_state.pt"
RESUME_KEYS = ("lr", "momentum", "weight_decay", "step_size", "gamma", "batch_size", "input_size", "seed")


@dataclass
class SceneConfig:
    """Recipe settings; the defaults are the paper's (batch 256 and 90 epochs from the reference script)."""

    epochs: int = 90
    batch_size: int = 256
    lr: float = 0.01
    momentum: float = 0.9
    weight_decay: float = 1e-4
    step_size: int = 30
    gamma: float = 0.1
    input_size: int = 224
    workers: int = 0
    seed: int = 0
    device: str = "auto"
    progress: bool = True
    plot: bool = True  # redraw the curve PNG after every epoch (the CSV is always written)


@dataclass
class SceneResult:
    history: list[dict[str, float]] = field(default_factory=list)
    best_top1: float = float("-inf")
    best_epoch: int = 0
    state_path: Path | None = None


def topk_hits(logits: torch.Tensor, targets: list[frozenset[int]], ks: tuple[int, ...] = (1, 5)) -> dict[int, int]:
    """Number of images whose top-k classes contain one of their labels, for each k."""
    k_max = min(max(ks), logits.shape[1])
    top = logits.topk(k_max, dim=1).indices.cpu().numpy()
    return {k: int(sum(bool(set(row[:k].tolist()) & t) for row, t in zip(top, targets))) for k in ks}


@torch.no_grad()
def evaluate_scene(net: nn.Module, data: SceneData, *, input_size: int, batch_size: int, device: torch.device,
                   workers: int = 0) -> dict[str, float]:
    """Validation loss, top-1 and top-5 (multi-label aware) of ``net`` (image -> logits) on ``data``."""
    net.eval()
    loader = DataLoader(ImageDataset(data.images, scene_val_transform(input_size), data.labels),
                        batch_size=batch_size, shuffle=False, num_workers=workers)
    targets = data.targets()
    hits = {1: 0, 5: 0}
    loss, seen = 0.0, 0
    for x, y in loader:
        logits = net(x.to(device))
        loss += float(nn.functional.cross_entropy(logits, y.to(device), reduction="sum"))
        h = topk_hits(logits, targets[seen:seen + len(y)])
        hits = {k: hits[k] + h[k] for k in hits}
        seen += len(y)
    return {"val_loss": loss / seen, "val_top1": hits[1] / seen, "val_top5": hits[5] / seen}


def train_scene(net: nn.Module, train: SceneData, val: SceneData, out_dir: str | Path, config: SceneConfig, *,
                resume: bool = True, on_best: Callable[[int, dict[str, float]], None] | None = None,
                stop_after: int | None = None, identity: dict[str, Any] | None = None) -> SceneResult:
    """Train ``net`` (images ``[B, 3, s, s]`` -> ``[B, C]`` logits over ``train.classes``).

    ``out_dir`` receives ``scene_state.pt`` (resumable), ``scene_metrics.csv`` and ``scene_curve.png``;
    ``on_best(epoch, row)`` is called whenever validation top-1 improves (the CLI writes the unified
    checkpoint there). With ``resume`` an existing state in ``out_dir`` is continued from its epoch.
    ``stop_after`` ends the call after that many epochs of this call (used to test interruption).
    """
    train.require_classes(2)
    if train.classes != val.classes:
        raise ValueError("training and validation data must share one class vocabulary (use SceneData.remap)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(config.device)
    rng = st.seed_everything(config.seed)
    net.to(device)
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.SGD(params, lr=config.lr, momentum=config.momentum, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=config.step_size, gamma=config.gamma)
    result = SceneResult(state_path=out / STATE_FILE)
    start = 0
    cfg = asdict(config)
    cfg.update({f"identity.{k}": v for k, v in (identity or {}).items()})
    if resume and result.state_path.exists():
        saved = st.load_state(result.state_path, recipe="scene")
        keys = RESUME_KEYS + tuple(k for k in cfg if k.startswith("identity."))
        st.check_resume_config(saved["config"], cfg, keys, str(result.state_path))
        net.load_state_dict(saved["model"])
        opt.load_state_dict(saved["optimizer"])
        sched.load_state_dict(saved["scheduler"])
        st.restore_rng(saved["rng"], rng)
        start, result.history = saved["epoch"], list(saved["history"])
        result.best_top1, result.best_epoch = saved["extra"]["best_top1"], saved["extra"]["best_epoch"]
    loader_gen = torch.Generator()
    dataset = ImageDataset(train.images, scene_train_transform(config.input_size), train.labels)
    done_here = 0
    for epoch in range(start + 1, config.epochs + 1):
        t0 = time.perf_counter()
        # the shuffling generator is re-seeded from the saved numpy stream, so a resumed epoch shuffles alike
        loader_gen.manual_seed(int(rng.integers(2**62)))
        loader = DataLoader(dataset, batch_size=config.batch_size, shuffle=True, generator=loader_gen,
                            num_workers=config.workers, drop_last=len(dataset) > config.batch_size)
        net.train()
        total, correct, seen = 0.0, 0, 0
        lr = opt.param_groups[0]["lr"]
        for x, y in tqdm(loader, desc=f"scene epoch {epoch}/{config.epochs}", leave=False,
                         disable=not show_progress(config.progress)):
            x, y = x.to(device), y.to(device)
            logits = net(x)
            loss = nn.functional.cross_entropy(logits, y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += loss.item() * len(y)
            correct += int((logits.argmax(1) == y).sum())
            seen += len(y)
        sched.step()
        row: dict[str, Any] = {"epoch": epoch, "lr": lr, "train_loss": total / max(seen, 1),
                               "train_top1": correct / max(seen, 1)}
        row.update(evaluate_scene(net, val, input_size=config.input_size, batch_size=config.batch_size,
                                  device=device, workers=config.workers))
        row["seconds"] = time.perf_counter() - t0
        result.history.append(row)
        if row["val_top1"] > result.best_top1:
            result.best_top1, result.best_epoch = row["val_top1"], epoch
            if on_best is not None:
                on_best(epoch, row)
        st.save_state(result.state_path, recipe="scene", epoch=epoch, model=net, optimizer=opt, scheduler=sched,
                      rng=rng, history=result.history, config=cfg,
                      extra={"best_top1": result.best_top1, "best_epoch": result.best_epoch})
        write_csv(result.history, out / "scene_metrics.csv")
        if config.plot:
            plot_curves(result.history, out / "scene_curve.png", title="scene branch",
                        left=["train_loss", "val_loss"], right=["train_top1", "val_top1", "val_top5"])
        done_here += 1
        if stop_after is not None and done_here >= stop_after:
            break
    return result


def chance_top1(train: SceneData, val: SceneData) -> dict[str, float]:
    """Chance levels of top-1 on ``val``: uniform guessing over the classes seen in training, and always
    guessing the most frequent training class."""
    counts = np.bincount(train.labels, minlength=len(train.classes))
    majority = int(np.argmax(counts))
    targets = val.targets()
    seen = np.flatnonzero(counts)
    uniform = float(np.mean([len(t & set(seen.tolist())) / len(seen) for t in targets])) if targets else 0.0
    return {"uniform": round(uniform, 4),
            "majority": round(sum(majority in t for t in targets) / max(1, len(targets)), 4)}
