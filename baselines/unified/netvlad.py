"""The NetVLAD aggregation layer (docs/algorithms.md section 2) and its initialisation from k-means centroids.

For a feature map ``F`` ``[B, D, H, W]`` with columns ``f_i`` (one per spatial position ``i``)::

    f_i   <- f_i / ||f_i||                                  (channel L2 norm)
    a_k(f_i) = softmax_k(w_k . f_i + b_k)                   (1x1 conv ``conv`` with bias, K outputs)
    V_k  = sum_i a_k(f_i) (f_i - c_k)                       (``centroids`` c_k, [K, D])
    V_k  <- V_k / ||V_k||,   v = flatten_k-major(V) / ||.||  (intra-norm, then global L2)

The output has ``K * D`` dimensions (20,480 for MobileNetV2's D = 320, 29,696 for ShuffleNetV2's 464).

**Initialisation from centroids** (:meth:`NetVLAD.init_from_clusters`). With the soft assignment of the
NetVLAD paper's Eq. 3, ``a_k(x) = exp(-alpha ||x - c_k||^2) / sum_k' exp(-alpha ||x - c_k'||^2)``, the
``||x||^2`` term cancels and the layer is exactly a softmax of ``w_k = 2 alpha c_k``,
``b_k = -alpha ||c_k||^2``. ``alpha`` is chosen so that, on average, a descriptor's second-nearest centroid
gets 1/100 of the weight of its nearest: ``alpha = -ln(0.01) / mean_x(d_2(x)^2 - d_1(x)^2)``, with ``d_1, d_2``
the (Euclidean) distances of descriptor ``x`` to its two nearest centroids. That is ``variant="eq3"``, the
default (docs/algorithms.md section 2). ``variant="code"`` reproduces the authors' released code instead:
``delta_1, delta_2`` are the *fourth powers* of the distances from each centroid to its two nearest training
descriptors (faiss squared distances squared again), ``alpha = -ln(0.01) / mean_k(delta_2 - delta_1)`` and
``b_k = -alpha ||c_k||`` (not squared). Training adapts ``w`` and ``b`` either way.
"""

from __future__ import annotations

import math
import warnings
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from placebench.errors import CheckpointError, TrainingDataError

__all__ = ["INIT_VARIANTS", "NetVLAD", "kmeans_centroids", "sample_local_features"]

InitVariant = Literal["eq3", "code"]
#: alpha above this (eq3: a mean d_2^2 - d_1^2 below ~5e-7 between unit-norm features) means degenerate features
_ALPHA_WARN = 1e7
INIT_VARIANTS: tuple[str, ...] = ("eq3", "code")


class NetVLAD(nn.Module):
    """NetVLAD pooling: ``forward([B, D, H, W]) -> [B, K * D]`` (L2-normalised rows).

    Parameters: ``centroids`` ``[K, D]`` and the soft-assignment 1x1 convolution ``conv`` (weight
    ``[K, D, 1, 1]``, bias ``[K]``). A fresh layer has random centroids (uniform in [0, 1), as in the
    reference implementation) and a random conv; call :meth:`init_from_clusters` before use.
    """

    def __init__(self, num_clusters: int = 64, dim: int = 320) -> None:
        super().__init__()
        if int(num_clusters) < 1 or int(dim) < 1:
            raise ValueError(f"NetVLAD needs num_clusters >= 1 and dim >= 1, got {num_clusters}, {dim}")
        self.num_clusters = int(num_clusters)
        self.dim = int(dim)
        self.conv = nn.Conv2d(self.dim, self.num_clusters, kernel_size=1, bias=True)
        self.centroids = nn.Parameter(torch.rand(self.num_clusters, self.dim))

    @property
    def output_dim(self) -> int:
        return self.num_clusters * self.dim

    def extra_repr(self) -> str:
        return f"num_clusters={self.num_clusters}, dim={self.dim}"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() != 4 or x.shape[1] != self.dim:
            raise ValueError(f"NetVLAD expects [B, {self.dim}, H, W], got {list(x.shape)}")
        b = x.shape[0]
        x = F.normalize(x, p=2, dim=1)
        assign = F.softmax(self.conv(x).flatten(2), dim=1)  # [B, K, HW]
        flat = x.flatten(2)  # [B, D, HW]
        # V_k = sum_i a_ki f_i - c_k sum_i a_ki
        vlad = torch.bmm(assign, flat.transpose(1, 2)) - self.centroids.unsqueeze(0) * assign.sum(-1, keepdim=True)
        vlad = F.normalize(vlad, p=2, dim=2)
        return F.normalize(vlad.reshape(b, -1), p=2, dim=1)

    @torch.no_grad()
    def init_from_clusters(self, centroids: np.ndarray | torch.Tensor, descriptors: np.ndarray | torch.Tensor,
                           *, variant: InitVariant = "eq3") -> float:
        """Set ``centroids``, ``conv.weight`` and ``conv.bias`` from k-means centroids; returns ``alpha``.

        ``descriptors`` ``[n, D]`` are the (channel-L2-normalised) local features the clusters were fitted on;
        see the module docstring for both variants.
        """
        c = np.asarray(torch.as_tensor(centroids).detach().cpu(), dtype=np.float64)
        x = np.asarray(torch.as_tensor(descriptors).detach().cpu(), dtype=np.float64)
        if c.shape != (self.num_clusters, self.dim):
            raise CheckpointError(f"NetVLAD.init_from_clusters: centroids must be [{self.num_clusters}, {self.dim}],"
                                  f" got {list(c.shape)}")
        if x.ndim != 2 or x.shape[1] != self.dim or x.shape[0] < 2:
            raise TrainingDataError(f"NetVLAD.init_from_clusters: descriptors must be [n >= 2, {self.dim}], "
                                    f"got {list(x.shape)}")
        if variant not in INIT_VARIANTS:
            raise ValueError(f"NetVLAD init variant must be one of {INIT_VARIANTS}, got {variant!r}")
        if variant == "eq3" and self.num_clusters < 2:
            raise TrainingDataError("NetVLAD.init_from_clusters: the Eq. 3 variant needs at least 2 clusters")
        sq = _squared_distances(x, c)  # [n, K]
        if variant == "eq3":
            two = np.partition(sq, 1, axis=1)[:, :2]
            gap = float(np.mean(two[:, 1] - two[:, 0]))
            norm_term = np.sum(c * c, axis=1)
        else:
            two = np.partition(sq, 1, axis=0)[:2, :] ** 2  # per centroid, its two nearest descriptors, squared twice
            gap = float(np.mean(two[1] - two[0]))
            norm_term = np.linalg.norm(c, axis=1)
        if not gap > 0.0 or not math.isfinite(gap):
            raise TrainingDataError(f"NetVLAD.init_from_clusters: the mean second-minus-first squared distance is "
                                    f"{gap!r}; need > 0 (are descriptors or centroids all identical?)")
        alpha = -math.log(0.01) / gap
        if alpha > _ALPHA_WARN:
            warnings.warn(f"NetVLAD.init_from_clusters: alpha = {alpha:.3g} (mean second-minus-first distance term "
                          f"{gap:.3g}): the local features are nearly identical, so the clusters carry no information "
                          "and the soft assignment is a hard argmax that training cannot move; the network's "
                          "features are degenerate (an untrained or barely trained BaseNet?)", RuntimeWarning,
                          stacklevel=2)
        dtype = self.centroids.dtype
        self.centroids.copy_(torch.as_tensor(c, dtype=dtype))
        self.conv.weight.copy_(torch.as_tensor(2.0 * alpha * c, dtype=dtype).view(self.num_clusters, self.dim, 1, 1))
        self.conv.bias.copy_(torch.as_tensor(-alpha * norm_term, dtype=dtype))
        return alpha


def _squared_distances(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``||x_i - c_k||^2`` ``[n, K]`` in float64, clipped at 0."""
    sq = np.sum(x * x, axis=1)[:, None] - 2.0 * (x @ c.T) + np.sum(c * c, axis=1)[None, :]
    return np.maximum(sq, 0.0)


def sample_local_features(feature_maps: torch.Tensor, per_image: int = 100,
                          generator: torch.Generator | None = None) -> torch.Tensor:
    """Channel-L2-normalised local features at ``per_image`` random positions of each map ``[B, D, H, W]``.

    Positions are drawn without replacement per image (all positions when the map has fewer); returns
    ``[n, D]``. This is steps 1 and 3 of the cluster recipe of docs/algorithms.md section 2.
    """
    if feature_maps.dim() != 4:
        raise ValueError(f"sample_local_features expects [B, D, H, W], got {list(feature_maps.shape)}")
    fm = F.normalize(feature_maps, p=2, dim=1).flatten(2)  # [B, D, HW]
    hw = fm.shape[2]
    take = min(int(per_image), hw)
    out = []
    for b in range(fm.shape[0]):
        idx = torch.randperm(hw, generator=generator)[:take]
        out.append(fm[b, :, idx].T)
    return torch.cat(out, dim=0)


def kmeans_centroids(descriptors: np.ndarray | torch.Tensor, num_clusters: int, *, niter: int = 100,
                     seed: int = 0) -> np.ndarray:
    """k-means centroids ``[K, D]`` of ``descriptors`` ``[n, D]`` with ``faiss.Kmeans`` (docs/algorithms.md 2, step 4).

    Raises :class:`TrainingDataError` when there are fewer descriptors than clusters.
    """
    import faiss

    x = np.ascontiguousarray(np.asarray(torch.as_tensor(descriptors).detach().cpu(), dtype=np.float32))
    if x.ndim != 2 or x.shape[0] < int(num_clusters):
        raise TrainingDataError(f"kmeans_centroids: need at least {num_clusters} descriptors [n, D], "
                                f"got shape {list(x.shape)}")
    km = faiss.Kmeans(x.shape[1], int(num_clusters), niter=int(niter), seed=int(seed), verbose=False)
    km.train(x)
    return np.asarray(km.centroids, dtype=np.float32).reshape(int(num_clusters), x.shape[1])
