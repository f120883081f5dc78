"""The database fit of an untrained ``unified`` network: BatchNorm statistics and NetVLAD clusters from the
database images (docs/algorithms.md, NetVLAD cluster initialisation), cached.

A randomly initialised MobileNet has placeholder BatchNorm statistics (mean 0, variance 1) under which
activations shrink by orders of magnitude per block (about 1e-9 at the NetVLAD input), so its local features
are degenerate and numerically unstable. ``calibrate_batchnorm`` (default: on for ``weights="random"``) first
re-estimates every BatchNorm's running statistics on the chosen database images (cumulative average over
batches, as in SWA's ``update_bn``); then the cluster recipe runs on the same images: local Branch-2 features
at ``per_image`` random positions of up to ``images`` images, k-means (``iterations``), the ``init_variant``
initialisation. Both results are cached (``clusters-<key>.pt`` beside the descriptor entries) under the
untouched network's fingerprint and the database key; a damaged or mismatching file is refitted, never used.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from tqdm.auto import tqdm

from baselines.descriptor_cache import cache_lock, database_key
from baselines.unified.forward import place_features
from baselines.unified.netvlad import INIT_VARIANTS, kmeans_centroids, sample_local_features
from placebench.arguments import check_int
from placebench.atomic import atomic_path
from placebench.errors import LocalizerError, TrainingDataError
from placebench.progress import show_progress
from placebench.traverse import Traverse

if TYPE_CHECKING:
    from baselines.unified.localizer import UnifiedLocalizer

__all__ = ["DatabaseFit", "is_fitted_key"]

_CACHE_VERSION = 1  # bump when the cached fit's meaning changes


def is_fitted_key(key: str) -> bool:
    """State entries a database fit changes: NetVLAD and BatchNorm statistics."""
    return key.startswith("netvlad.") or key.rsplit(".", 1)[-1] in ("running_mean", "running_var",
                                                                     "num_batches_tracked")


@dataclass(frozen=True)
class DatabaseFit:
    """The fit's parameters (module docstring), checked."""

    images: int = 500
    per_image: int = 100
    iterations: int = 100
    init_variant: str = "eq3"
    calibrate_batchnorm: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        for field in ("images", "per_image", "iterations"):
            check_int(getattr(self, field), f"cluster_{field}", minimum=1, who="unified")
        if self.init_variant not in INIT_VARIANTS:
            raise LocalizerError(f"unified: init_variant must be one of {INIT_VARIANTS}, got {self.init_variant!r}")

    def config(self) -> dict[str, object]:
        return {"images": self.images, "per_image": self.per_image, "iterations": self.iterations,
                "init_variant": self.init_variant, "seed": self.seed, "calibrate_batchnorm": self.calibrate_batchnorm}

    def run(self, loc: UnifiedLocalizer, database: Traverse) -> None:
        """Fit ``loc.net`` on ``database`` from its state as constructed (through the cache when ``loc`` has one)."""
        if loc.pristine is not None:
            loc.net.load_state_dict(loc.pristine, strict=False)
        base_fp, db_key = loc.model_fingerprint(), database_key(database)
        rng = np.random.default_rng(self.seed)
        chosen = np.sort(rng.choice(len(database), size=min(len(database), self.images), replace=False)).tolist()
        if not loc.cache or db_key is None:
            self._fit(loc, database, chosen, None)
            return
        parts = (_CACHE_VERSION, "clusters", base_fp, db_key, loc.resolution_key, self.images, self.per_image,
                 self.iterations, self.init_variant, self.calibrate_batchnorm, self.seed,
                 *(() if loc.precision == "fp32" else (loc.precision,)))
        path = loc.store.folder / f"clusters-{hashlib.sha256('|'.join(map(str, parts)).encode()).hexdigest()[:24]}.pt"
        with cache_lock(path):  # concurrent workers fit once; the others wait and load the fit
            if path.is_file() and self._load(loc, path):
                loc.cache_hits.append("clusters")
                return
            self._fit(loc, database, chosen, path)

    def _fit(self, loc: UnifiedLocalizer, database: Traverse, chosen: list[int], path: Path | None) -> None:
        if self.calibrate_batchnorm:
            self._calibrate_batchnorm(loc, database, chosen)
        netvlad = loc.net.netvlad
        gen = torch.Generator().manual_seed(self.seed)
        feats = []
        with torch.inference_mode():
            for x in loc.batches(database, chosen, "unified: cluster features"):
                local = place_features(loc.net, x.to(loc.device), precision=loc.precision, device_type=loc.device.type)
                feats.append(sample_local_features(local.float().cpu(), self.per_image, generator=gen))
        local = torch.cat(feats).numpy()
        if local.shape[0] < netvlad.num_clusters:
            raise TrainingDataError(
                f"unified: the database gives {local.shape[0]} local features for {netvlad.num_clusters} NetVLAD "
                f"clusters; use fewer clusters, a larger input_size or a trained checkpoint")
        centroids = kmeans_centroids(local, netvlad.num_clusters, niter=self.iterations, seed=self.seed)
        netvlad.init_from_clusters(centroids, local, variant=self.init_variant)
        if path is not None:
            state = {k: v.detach().cpu() for k, v in loc.net.state_dict().items() if is_fitted_key(k)}
            with atomic_path(path) as tmp:
                torch.save(state, tmp)

    @staticmethod
    def _load(loc: UnifiedLocalizer, path: Path) -> bool:
        """Load a cached fit; ``False`` (refit) when the file is damaged or does not match."""
        try:
            state = torch.load(path, map_location="cpu", weights_only=True)
            own = loc.net.state_dict()
            wanted = {k for k in own if is_fitted_key(k)}
            if set(state) != wanted or any(state[k].shape != own[k].shape for k in wanted):
                return False
            loc.net.load_state_dict(state, strict=False)
            return True
        except Exception:  # a damaged cache entry is refitted, never trusted
            return False

    def _calibrate_batchnorm(self, loc: UnifiedLocalizer, database: Traverse, indices: list[int]) -> None:
        net = loc.net
        bns = [m for m in net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
        momenta = [m.momentum for m in bns]
        for m in bns:
            m.reset_running_stats()
            m.momentum = None  # cumulative moving average over the calibration batches
        # batches of one image can have 1x1 maps, where batch statistics are undefined: fold a last single
        # image into the previous batch
        size = loc.batch_size
        chunks = [indices[i:i + size] for i in range(0, len(indices), size)]
        if len(chunks) > 1 and len(chunks[-1]) == 1:
            chunks[-2] = chunks[-2] + chunks.pop()
        net.train()
        try:
            with torch.no_grad():
                bar = tqdm(total=len(indices), desc="unified: batchnorm statistics", unit="img",
                           disable=not show_progress(loc.progress), leave=False)
                for chunk in chunks:
                    x = loc.preprocess([database[int(i)] for i in chunk]).to(loc.device)
                    try:
                        net(x, scenes=True, whiten=False)
                    except ValueError as exc:
                        raise TrainingDataError(f"unified: cannot estimate BatchNorm statistics from {len(chunk)} "
                                                f"image(s) at input_size {loc.input_size}: {exc}") from exc
                    loc.extracted += len(chunk)
                    bar.update(len(chunk))
                bar.close()
        finally:
            for m, mom in zip(bns, momenta):
                m.momentum = mom
            net.eval()
