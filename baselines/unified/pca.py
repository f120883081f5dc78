"""The PCA-whitening layer of the unified network (docs/algorithms.md section 4).

``y = W (x - mu)``, ``y <- y / ||y||``, implemented as one ``nn.Linear`` with weight ``W`` ``[d, D]`` and bias
``-W mu`` (the reference code's 1x1 convolution, on the flattened vector). With ``components`` ``U_d^T``
(``[d, D]``, rows = principal directions of the centred NetVLAD sample, unit norm) and ``s`` the matching
singular values of the centred ``[n, D]`` sample matrix::

    variant="code":      W = diag(1 / sqrt(s + eps)) U_d^T        (eps = 1e-9; scales component k by s_k^-1/2,
                                                                   i.e. lambda_k^-1/4: what Table 7 used)
    variant="standard":  W = diag(1 / sqrt(lambda + eps)) U_d^T,   lambda = s^2 / (n - 1)   (textbook whitening)

The fit itself (sampling Pitts30k-train, the SVD) lives in ``baselines.training.pca.fit_pca`` (issue 7);
:meth:`PCAWhitening.from_fit` takes its ``PCAFit`` or the raw arrays. A fresh layer is *unfitted* and
refuses to run, so an untrained projection can never be used by accident.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from placebench.errors import CheckpointError, ModelStateError

__all__ = ["WHITENING_VARIANTS", "PCAWhitening", "whitening_matrix"]

WhiteningVariant = Literal["code", "standard"]
WHITENING_VARIANTS: tuple[str, ...] = ("code", "standard")


def whitening_matrix(mean: np.ndarray, components: np.ndarray, singular_values: np.ndarray, *,
                     variant: WhiteningVariant = "code", n_samples: int | None = None,
                     eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """``(W [d, D], bias [d])`` in float64 with ``W x + bias = W (x - mean)`` (formulas in the module doc)."""
    mean = np.asarray(mean, dtype=np.float64).ravel()
    comp = np.asarray(components, dtype=np.float64)
    s = np.asarray(singular_values, dtype=np.float64).ravel()
    if comp.ndim != 2 or comp.shape[1] != mean.size or s.size != comp.shape[0]:
        raise CheckpointError(f"PCA fit shapes disagree: mean [{mean.size}], components {list(comp.shape)}, "
                              f"singular_values [{s.size}]; expected [D], [d, D], [d]")
    if not (np.all(np.isfinite(comp)) and np.all(np.isfinite(mean)) and np.all(np.isfinite(s)) and s.min() >= 0):
        raise CheckpointError("PCA fit has non-finite values or negative singular values")
    if variant == "code":
        scale = 1.0 / np.sqrt(s + eps)
    elif variant == "standard":
        if n_samples is None or int(n_samples) < 2:
            raise CheckpointError(f"standard whitening needs the sample count n >= 2 (lambda = s^2 / (n - 1)), "
                                  f"got n_samples={n_samples!r}")
        scale = 1.0 / np.sqrt(s * s / (int(n_samples) - 1) + eps)
    else:
        raise ValueError(f"whitening variant must be one of {WHITENING_VARIANTS}, got {variant!r}")
    w = comp * scale[:, None]
    return w, -(w @ mean)


class PCAWhitening(nn.Module):
    """``[B, D] -> [B, d]``: project, whiten, L2-normalise. Unfitted until :meth:`set_projection`/:meth:`from_fit`."""

    def __init__(self, in_dim: int, out_dim: int = 2560, *, variant: WhiteningVariant = "code") -> None:
        super().__init__()
        if int(out_dim) < 1 or int(in_dim) < 1:
            raise ValueError(f"PCAWhitening needs positive dims, got in_dim={in_dim}, out_dim={out_dim}")
        if int(out_dim) > int(in_dim):
            raise ValueError(f"PCAWhitening cannot keep {out_dim} of {in_dim} dimensions")
        if variant not in WHITENING_VARIANTS:
            raise ValueError(f"whitening variant must be one of {WHITENING_VARIANTS}, got {variant!r}")
        self.in_dim, self.out_dim, self.variant = int(in_dim), int(out_dim), variant
        self.proj = nn.Linear(self.in_dim, self.out_dim, bias=True)
        with torch.no_grad():
            self.proj.weight.zero_()
            self.proj.bias.zero_()
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def extra_repr(self) -> str:
        return f"in_dim={self.in_dim}, out_dim={self.out_dim}, variant={self.variant!r}, fitted={self.is_fitted}"

    @property
    def is_fitted(self) -> bool:
        return bool(self.fitted.item())

    @torch.no_grad()
    def set_projection(self, weight: np.ndarray | torch.Tensor, bias: np.ndarray | torch.Tensor) -> PCAWhitening:
        """Install ``W`` ``[d, D]`` and ``bias`` ``[d]`` directly and mark the layer fitted."""
        w = torch.as_tensor(np.asarray(weight), dtype=self.proj.weight.dtype)
        b = torch.as_tensor(np.asarray(bias), dtype=self.proj.bias.dtype)
        if tuple(w.shape) != (self.out_dim, self.in_dim) or tuple(b.shape) != (self.out_dim,):
            raise CheckpointError(f"PCA projection shapes: expected weight [{self.out_dim}, {self.in_dim}] and "
                                  f"bias [{self.out_dim}], found {list(w.shape)} and {list(b.shape)}")
        self.proj.weight.copy_(w)
        self.proj.bias.copy_(b)
        self.fitted.fill_(True)
        return self

    @classmethod
    def from_fit(cls, mean: Any, components: np.ndarray | None = None, singular_values: np.ndarray | None = None,
                 *, variant: WhiteningVariant = "code", n_samples: int | None = None,
                 eps: float = 1e-9) -> PCAWhitening:
        """A fitted layer from ``(mean [D], components [d, D], singular_values [d])``.

        ``mean`` may instead be an object with those attributes (and ``n_samples``), e.g. the ``PCAFit`` of
        ``baselines.training.pca``.
        """
        if components is None and hasattr(mean, "components"):
            fit = mean
            mean, components, singular_values = fit.mean, fit.components, fit.singular_values
            n_samples = n_samples if n_samples is not None else getattr(fit, "n_samples", None)
        if components is None or singular_values is None:
            raise TypeError("PCAWhitening.from_fit needs (mean, components, singular_values) or a PCAFit")
        w, b = whitening_matrix(mean, components, singular_values, variant=variant, n_samples=n_samples, eps=eps)
        layer = cls(w.shape[1], w.shape[0], variant=variant)
        return layer.set_projection(w, b)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.is_fitted:
            raise ModelStateError(f"PCAWhitening ({self.in_dim} -> {self.out_dim}) is not fitted: load a checkpoint "
                                  "that holds a PCA fit, fit one (baselines.training.pca.fit_pca + "
                                  "PCAWhitening.from_fit), or run the network without whitening")
        if x.dim() != 2 or x.shape[1] != self.in_dim:
            raise ValueError(f"PCAWhitening expects [B, {self.in_dim}], got {list(x.shape)}")
        return F.normalize(self.proj(x), p=2, dim=1)
