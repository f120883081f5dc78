"""NetVLAD cluster initialisation (ALGORITHMS.md section 2): k-means on sampled local features.

1. Run the encoder (BaseNet + Branch-2, i.e. MobileNetV2 ``features[0..17]``) in eval mode on
   ``n_images`` (500) database images drawn without replacement, at their own resolution;
2. channel-L2-normalise the maps and take ``per_image`` (100) random spatial positions of each
   (50,000 local features for the paper's numbers);
3. ``faiss.Kmeans(D, K, niter=100)``;
4. set NetVLAD's centroids and soft-assignment conv from the centroids
   (:meth:`baselines.unified.NetVLAD.init_from_clusters`: Eq. 3, ``w_k = 2 alpha c_k``,
   ``b_k = -alpha ||c_k||^2``, ``alpha = -ln 0.01 / mean(d_2^2 - d_1^2)`` over the sampled features, or the
   released code's variant on request).

The heavy lifting per step is in :mod:`baselines.unified.netvlad` (issue 6); this module draws the sample,
runs the encoder batch by batch and reports what it did.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from baselines.training.loaders import load_batch, plain_transform, resolve_device
from placebench import Traverse
from placebench.errors import TrainingDataError
from placebench.progress import show_progress


@dataclass
class ClusterResult:
    centroids: np.ndarray
    alpha: float
    n_features: int
    n_images: int


@torch.no_grad()
def sample_features(encoder: nn.Module, images: Traverse, *, n_images: int = 500, per_image: int = 100,
                    batch_size: int = 16, image_size: tuple[int, int] | None = None, seed: int = 0,
                    device: str | torch.device = "auto", progress: bool = True) -> np.ndarray:
    """``[n_images * per_image, D]`` float32 channel-normalised local features of sampled images."""
    from baselines.unified.netvlad import sample_local_features

    if len(images) == 0:
        raise TrainingDataError("cluster initialisation needs database images, got none")
    dev = resolve_device(device)
    rng = np.random.default_rng(seed)
    chosen = np.sort(rng.choice(len(images), size=min(n_images, len(images)), replace=False))
    gen = torch.Generator().manual_seed(seed)
    transform = plain_transform(image_size)
    was_training = encoder.training
    encoder.eval().to(dev)
    parts = []
    try:
        for s in tqdm(range(0, len(chosen), batch_size), desc="cluster features", leave=False,
                      disable=not show_progress(progress)):
            maps = encoder(load_batch(images, chosen[s:s + batch_size], transform).to(dev)).float().cpu()
            parts.append(sample_local_features(maps, per_image, generator=gen).numpy())
    finally:
        encoder.train(was_training)
    return np.concatenate(parts).astype(np.float32)


def init_clusters(encoder: nn.Module, netvlad: nn.Module, images: Traverse, *, n_images: int = 500,
                  per_image: int = 100, niter: int = 100, variant: str = "eq3", batch_size: int = 16,
                  image_size: tuple[int, int] | None = None, seed: int = 0, device: str | torch.device = "auto",
                  progress: bool = True) -> ClusterResult:
    """Sample features, run k-means with ``netvlad.num_clusters`` clusters and initialise ``netvlad``."""
    from baselines.unified.netvlad import kmeans_centroids

    feats = sample_features(encoder, images, n_images=n_images, per_image=per_image, batch_size=batch_size,
                            image_size=image_size, seed=seed, device=device, progress=progress)
    if feats.shape[1] != netvlad.dim:
        raise TrainingDataError(f"encoder gives {feats.shape[1]}-channel features, NetVLAD expects {netvlad.dim}")
    centroids = kmeans_centroids(feats, netvlad.num_clusters, niter=niter, seed=seed)
    alpha = netvlad.init_from_clusters(centroids, feats, variant=variant)
    return ClusterResult(centroids, float(alpha), int(feats.shape[0]), int(min(n_images, len(images))))
