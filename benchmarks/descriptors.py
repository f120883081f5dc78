"""Descriptor sets for the retrieval measurements: random, and "route-shaped" (sequential, low-rank + noise,
PCA-whitened like the unified network's 2560-d output).

Route-shaped descriptors mimic what the unified localizer produces on a walked route: consecutive frames look
alike (a smooth latent trajectory), the query traverse revisits the database places at a different speed and
under a different condition (a shared appearance shift plus per-frame noise), and the final vectors are
PCA-whitened with the paper's exponent (component k scaled by sigma_k^(-1/2), docs/algorithms.md section 4) and
L2-normalised. :func:`netvlad_route_descriptors` in :mod:`benchmarks.real_descriptors` replaces them by real
NetVLAD vectors of synthetic-route images when those parts of the project are available.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DescriptorSet:
    """A database ``(n, dim)`` and queries ``(m, dim)``, float32, with how they were made."""

    database: np.ndarray
    queries: np.ndarray
    kind: str


def random_descriptors(n: int, m: int, dim: int, seed: int = 0) -> DescriptorSet:
    """i.i.d. Gaussian rows, L2-normalised: the hardest case for any compressed first pass."""
    rng = np.random.default_rng(seed)
    db = rng.standard_normal((n, dim), dtype=np.float32)
    q = rng.standard_normal((m, dim), dtype=np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return DescriptorSet(db, q, "random")


def _smooth_walk(rng: np.random.Generator, steps: int, dims: int, smooth: int) -> np.ndarray:
    walk = np.cumsum(rng.standard_normal((steps + 2 * smooth, dims)), axis=0)
    kernel = np.exp(-0.5 * (np.arange(-2 * smooth, 2 * smooth + 1) / smooth) ** 2)
    kernel /= kernel.sum()
    out = np.stack([np.convolve(walk[:, j], kernel, mode="same") for j in range(dims)], axis=1)
    out = out[smooth : smooth + steps]
    out -= out.mean(axis=0)
    return out / out.std(axis=0)


def route_descriptors(
    n: int,
    m: int,
    dim: int = 2560,
    *,
    rank: int = 128,
    noise: float = 0.6,
    condition_shift: float = 0.3,
    seed: int = 0,
) -> DescriptorSet:
    """Sequential route-like descriptors, PCA-whitened (sigma^-1/2) and L2-normalised.

    The database is frame t = 0..n-1 of a smooth ``rank``-dimensional latent trajectory mapped to ``dim``
    dimensions by a random linear map with a decaying spectrum, plus i.i.d. noise (``noise`` relative to the
    signal). Queries sit at random positions along the same route (between frames), with one shared
    condition shift and fresh noise. PCA is fitted on the database (covariance eigendecomposition).
    """
    if n <= dim:
        raise ValueError(f"route_descriptors: PCA to {dim} dimensions needs more than {dim} database rows, got {n}")
    rng = np.random.default_rng(seed)
    latent = _smooth_walk(rng, n, rank, smooth=max(2, n // 500))
    scales = (np.arange(1, rank + 1, dtype=np.float64)) ** -0.5
    mixing = rng.standard_normal((rank, dim)) * scales[:, None] / np.sqrt(dim)
    mixing /= np.sqrt((scales**2).sum() / dim)

    def render(positions: np.ndarray, shift: np.ndarray | float) -> np.ndarray:
        lo = np.clip(np.floor(positions).astype(int), 0, n - 1)
        hi = np.clip(lo + 1, 0, n - 1)
        w = (positions - lo)[:, None]
        z = (1 - w) * latent[lo] + w * latent[hi]
        x = z @ mixing + shift + noise * rng.standard_normal((len(positions), dim))
        return x

    db_raw = render(np.arange(n, dtype=np.float64), 0.0)
    shift = condition_shift * rng.standard_normal(dim)
    q_raw = render(rng.uniform(0, n - 1, size=m), shift)
    mean = db_raw.mean(axis=0)
    centred = db_raw - mean
    cov = centred.T @ centred
    eigval, eigvec = np.linalg.eigh(cov)
    order = np.argsort(eigval)[::-1][:dim]
    singular = np.sqrt(np.maximum(eigval[order], 0.0))
    projection = eigvec[:, order] / np.sqrt(singular + 1e-9)  # the paper's sigma^(-1/2) whitening

    def whiten(x: np.ndarray) -> np.ndarray:
        y = (x - mean) @ projection
        y /= np.linalg.norm(y, axis=1, keepdims=True)
        return y.astype(np.float32)

    return DescriptorSet(whiten(db_raw), whiten(q_raw), "route")
