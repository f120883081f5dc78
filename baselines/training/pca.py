"""PCA-whitening fit on a sample of NetVLAD descriptors (docs/algorithms.md section 4).

With the samples as the rows of ``X`` (``[n, D]``, L2-normalised NetVLAD vectors), mean ``mu`` and centred
``Xc = X - mu = A diag(s) B^T`` (thin SVD, singular values ``s`` descending), the fit keeps the first ``d``
right singular vectors ``B_d`` (``[D, d]``, docs/algorithms.md's ``U_d``) and ``s_d``. The projection is

    y = W (x - mu),   W = diag(1 / sqrt(s_d + 1e-9)) B_d^T          (whitening="code", the default)
                      W = diag(1 / sqrt(lambda_d + eps)) B_d^T,  lambda = s^2 / (n - 1)   ("standard")

followed by ``y / ||y||``. ``"code"`` scales component k by ``s_k^-1/2`` (proportional to ``lambda_k^-1/4``)
because the reference code treats singular values as if they were variances; Table 7 was produced that way,
so it is the default, and ``"standard"`` is the textbook ``lambda^-1/2`` whitening.

Memory and speed: the SVD is never formed on ``Xc`` itself. When ``n < D`` (10,000 x 20,480) the ``n x n``
Gram matrix ``Xc Xc^T = A diag(s^2) A^T`` is accumulated in float64 from float32 column blocks, its top ``d``
eigenpairs are taken with LAPACK's ``syevr`` (scipy, ``subset_by_index``), and ``B_d = Xc^T A_d / s_d``.
When ``n >= D`` the ``D x D`` scatter matrix ``Xc^T Xc = B diag(s^2) B^T`` is used instead. Peak memory is
``X`` (float32) plus the centred copy plus one ``min(n, D)^2`` float64 matrix (10,000 x 20,480: 0.8 + 0.8 +
0.8 GB). The sign of each component is fixed (largest-magnitude entry positive) so fits are reproducible.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from placebench.errors import TrainingDataError

WHITENINGS = ("code", "standard")


@dataclass
class PCAFit:
    """A fitted PCA: ``mean`` ``[D]``, ``components`` ``[d, D]`` (rows = principal directions, unit norm),
    ``singular_values`` ``[d]`` of the centred sample matrix (descending) and the sample count ``n``."""

    mean: np.ndarray
    components: np.ndarray
    singular_values: np.ndarray
    n_samples: int

    @property
    def dim(self) -> int:
        return int(self.components.shape[0])

    def eigenvalues(self) -> np.ndarray:
        """Sample-covariance eigenvalues ``s^2 / (n - 1)``."""
        return self.singular_values.astype(np.float64) ** 2 / max(1, self.n_samples - 1)

    def whitening_matrix(self, whitening: str = "code", eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
        """``(W [d, D], bias [d])`` with ``y = W x + bias = W (x - mean)`` (the 1x1 conv of docs/algorithms.md
        section 4, step 7); the formulas are :func:`baselines.unified.pca.whitening_matrix`'s, the layer's own."""
        from baselines.unified.pca import whitening_matrix

        return whitening_matrix(self.mean, self.components, self.singular_values, variant=whitening,
                                n_samples=self.n_samples, eps=eps)

    def transform(self, x: np.ndarray, whitening: str = "code", eps: float = 1e-9) -> np.ndarray:
        """Project, whiten and L2-normalise rows of ``x`` (reference implementation in numpy)."""
        w, b = self.whitening_matrix(whitening, eps)
        y = np.asarray(x, dtype=np.float64) @ w.T + b
        return (y / np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-12)).astype(np.float32)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the fit as ``.npz`` atomically."""
        from placebench.atomic import atomic_path

        path = Path(path)
        with atomic_path(path, suffix=".npz") as tmp:  # numpy adds .npz to names without it
            np.savez(tmp, mean=self.mean, components=self.components, singular_values=self.singular_values,
                     n_samples=np.int64(self.n_samples))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> PCAFit:
        with np.load(path) as z:
            return cls(z["mean"], z["components"], z["singular_values"], int(z["n_samples"]))


def _fix_signs(components: np.ndarray) -> np.ndarray:
    idx = np.argmax(np.abs(components), axis=1)
    signs = np.sign(components[np.arange(components.shape[0]), idx])
    signs[signs == 0] = 1
    return components * signs[:, None]


def _top_eigh(m: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Top-``k`` eigenpairs of symmetric ``m``, descending."""
    from scipy.linalg import eigh

    n = m.shape[0]
    vals, vecs = eigh(m, subset_by_index=[n - k, n - 1], driver="evr", overwrite_a=True, check_finite=False)
    return vals[::-1], vecs[:, ::-1]


def fit_pca(x: np.ndarray, dim: int, *, block: int = 2048, overwrite: bool = False) -> PCAFit:
    """Fit PCA to the rows of ``x`` ``[n, D]`` keeping ``dim`` components (see the module docstring).

    ``overwrite=True`` centres ``x`` in place (saves one ``n x D`` float32 copy). Raises
    :class:`TrainingDataError` when ``dim`` exceeds the rank the sample can have, ``min(n - 1, D)``: the extra
    components would be noise scaled up by the whitening.
    """
    x = np.asarray(x)
    if x.ndim != 2:
        raise TrainingDataError(f"PCA input must be [n_samples, dim], got shape {x.shape}")
    n, d_in = x.shape
    if not 1 <= dim <= min(n - 1, d_in):
        raise TrainingDataError(f"PCA to {dim} dimensions needs at least {dim + 1} samples of dimension >= {dim}, "
                                f"got {n} samples of dimension {d_in}")
    if not np.all(np.isfinite(x)):
        raise TrainingDataError("PCA input contains NaN or inf")
    mean = x.mean(axis=0, dtype=np.float64)
    xc = x if (overwrite and x.dtype == np.float32) else x.astype(np.float32)
    xc -= mean.astype(np.float32)
    if n < d_in:
        gram = np.zeros((n, n), dtype=np.float64)
        for s in range(0, d_in, block):
            part = xc[:, s:s + block]
            gram += part @ part.T
        vals, vecs = _top_eigh(gram, dim)
        del gram
        sv = np.sqrt(np.maximum(vals, 0.0))
        comps = (vecs.T.astype(np.float32) @ xc).astype(np.float64) / np.maximum(sv, 1e-30)[:, None]
    else:
        scatter = np.zeros((d_in, d_in), dtype=np.float64)
        for s in range(0, n, block):
            part = xc[s:s + block]
            scatter += part.T @ part
        vals, vecs = _top_eigh(scatter, dim)
        del scatter
        sv = np.sqrt(np.maximum(vals, 0.0))
        comps = vecs.T
    if np.any(sv <= 1e-5 * float(sv[0])):
        k = int(np.argmax(sv <= 1e-5 * float(sv[0])))
        raise TrainingDataError(f"the descriptor sample has rank {k} < {dim}: only {k} directions vary; use more "
                                "(or more varied) images or a smaller PCA dimension")
    comps = comps / np.linalg.norm(comps, axis=1, keepdims=True)
    return PCAFit(mean.astype(np.float32), _fix_signs(comps).astype(np.float32), sv.astype(np.float32), n)


def sample_indices(n_images: int, n_samples: int, seed: int = 123) -> np.ndarray:
    """``n_samples`` image indices drawn with replacement (§4.1; seed 123 as in the reference)."""
    if n_images <= 0:
        raise TrainingDataError("PCA needs at least one image")
    return np.random.default_rng(seed).integers(0, n_images, size=n_samples)


def describe_sample(describe: Callable[[list[int]], np.ndarray], indices: np.ndarray, *, batch_size: int,
                    progress: bool = True) -> np.ndarray:
    """Descriptors ``[len(indices), D]`` float32 of the sampled images (duplicates described once)."""
    from baselines.training.mining import compute_descriptors

    uniq, inverse = np.unique(indices, return_inverse=True)
    desc = compute_descriptors(lambda idx: describe([int(uniq[i]) for i in idx]), None, len(uniq),
                               batch_size=batch_size, progress="PCA descriptors" if progress else None)
    return desc[inverse]
