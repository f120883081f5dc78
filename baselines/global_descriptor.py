"""Shared machinery for "one CNN descriptor per image + nearest neighbour" localizers.

:class:`GlobalDescriptorLocalizer` is the base of ``alexnet-fc6`` and ``gem-lite0``: it turns frames into
network input (:func:`to_network_input`), describes the database in batches at :meth:`build`, and answers
each query either

- by **single-image nearest neighbour** (the default): descriptors are L2-normalised, so the cosine
  similarity to database image ``j`` is ``c_j = <q, d_j>``; the match is ``argmax_j c_j`` (first index on
  ties) and the confidence is that best cosine similarity (ALGORITHMS.md section 9); or
- by **online cone sequence matching** (``sequence=True``, ALGORITHMS.md sections 5-7): the top ``top_k``
  database hits of each frame get the similarity ``1 / max(||q - d_x||_2, 1e-12)`` (for unit vectors
  ``||q - d_x||^2 = 2 - 2 c_x``), they are fed to the shared :class:`baselines.sequence.ConeMatcher`, the
  match is the cone's best index and the confidence its uniqueness ratio; with ``mu`` set, the localizer
  abstains when the ratio is ``<= mu``. The cone counts each frame's top ``cone_hits`` hits (default 1).

Weights are never downloaded: :func:`find_checkpoint` looks in the local torch hub cache and otherwise
raises :class:`~placebench.errors.WeightsNotFoundError` saying how to get the file.
"""

from __future__ import annotations

import abc
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from baselines.precision import autocast, check_precision, prepare_input, prepare_module
from baselines.threads import OnlineThreads
from placebench import Answer, Localizer, Traverse
from placebench.arguments import check_int, check_number
from placebench.errors import (
    InvalidActionError,
    LocalizerArgumentError,
    LocalizerError,
    PlacebenchError,
    WeightsNotFoundError,
)
from placebench.progress import show_progress

IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)


def to_network_input(images: Sequence[np.ndarray], *, resize: int | None = 224, crop: int | None = 224,
                     mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD) -> torch.Tensor:
    """RGB uint8 frames -> a normalised float batch ``[B, 3, H, W]`` (ALGORITHMS.md section 1.3).

    Each frame is resized so that its *smaller* edge is ``resize`` (bilinear, antialiased, aspect kept),
    centre-cropped to ``crop x crop``, scaled to [0, 1] and normalised with ``mean``/``std``. ``None``
    skips the resize or the crop (all frames must then share a size).
    """
    from torchvision.transforms.v2 import functional as tvf

    out = []
    for img in images:
        arr = np.asarray(img)
        if arr.ndim != 3 or arr.shape[2] != 3:
            raise InvalidActionError(f"expected an RGB frame of shape H x W x 3, got {arr.shape}")
        t = torch.from_numpy(np.array(arr, dtype=np.uint8, copy=True)).permute(2, 0, 1).float().div_(255.0)
        if resize is not None:
            t = tvf.resize(t, [int(resize)], interpolation=tvf.InterpolationMode.BILINEAR, antialias=True)
        if crop is not None:
            t = tvf.center_crop(t, [int(crop), int(crop)])
        out.append(t)
    batch = torch.stack(out)
    m = torch.tensor(mean, dtype=batch.dtype).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=batch.dtype).view(1, 3, 1, 1)
    return (batch - m) / s


def find_checkpoint(filename: str, *, what: str, how_to_get: str) -> Path:
    """The path of ``filename`` in the local torch hub cache (``$TORCH_HOME/hub/checkpoints``).

    Raises :class:`WeightsNotFoundError` naming the directory searched and ``how_to_get`` when it is absent.
    """
    directory = Path(torch.hub.get_dir()) / "checkpoints"
    path = directory / filename
    if not path.is_file():
        raise WeightsNotFoundError(
            f"{what}: weights file {filename!r} not found in {str(directory)!r} (the torch hub cache; set "
            f"TORCH_HOME to move it). {how_to_get} Or pass weights=PATH, or random_init=True for an "
            f"untrained network (only meaningful for tests).")
    return path


def load_state_dict(path: str | os.PathLike[str], *, what: str) -> dict[str, torch.Tensor]:
    """``torch.load`` a state dict on the CPU (``weights_only``), with a clear error for a missing file."""
    p = Path(path)
    if not p.is_file():
        raise WeightsNotFoundError(f"{what}: weights file {str(p)!r} does not exist")
    from baselines.torch_files import load_torch_file

    state = load_torch_file(p, what=f"{what}: weights file")
    if isinstance(state, Mapping) and "state_dict" in state and isinstance(state["state_dict"], Mapping):
        state = state["state_dict"]
    return dict(state)


def _top_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` highest scores, best first (ties: the lower index first)."""
    k = min(int(k), scores.size)
    part = np.argpartition(-scores, k - 1)[:k] if k < scores.size else np.arange(scores.size)
    return part[np.lexsort((part, -scores[part]))].astype(np.int64)


class GlobalDescriptorLocalizer(Localizer):
    """Base class: subclasses implement :meth:`describe` (a batch tensor -> ``[B, D]`` descriptors).

    Args:
        batch_size: images per forward pass at :meth:`build`.
        device: torch device string ("cpu", "cuda").
        resize, crop: preprocessing (:func:`to_network_input`); ``None`` keeps the frame size.
        ranking_k: length of the ranked candidate list in each answer (Recall@K).
        index, index_params: ``None`` (default) ranks by an exact cosine scan of the database; otherwise the
            retrieval index :func:`baselines.retrieval.make_index` builds (``"pq"``, ``"HNSW32,Flat"``, ...) over
            the L2-normalised descriptors, whose L2 order is the cosine order (``cos = 1 - d^2 / 2``); rows an
            approximate index does not find are left out of the ranking.
        sequence: use online cone sequence matching instead of single-image NN.
        top_k, n_q, v_min, v_max, window, mu, cone_hits: sequence-matching parameters (ALGORITHMS.md
            sections 5-7); ``mu=None`` always answers (the PR sweep thresholds the ratio); ``cone_hits`` of the
            ``top_k`` hits of each frame enter the cone (default 1; ``None``: all of them).
        cache: keep the database descriptors on disk (off by default), keyed by the class, the
            preprocessing, a digest of the network's weights and the database (fingerprint + sample images),
            so a second build on the same database runs the network on no image; concurrent builds on one
            machine extract once (:mod:`baselines.descriptor_cache`). Needed by :meth:`store_descriptors`.
        cache_dir: where (default ``$PLACEBENCH_CACHE/global``, else ``~/.cache/placebench/global``).
        precision: ``"fp32"`` (default) or ``"bf16"`` (autocast bfloat16, channels-last network:
            :mod:`baselines.precision`); it changes the descriptors and is recorded in :meth:`config`.
        threads: torch threads of the network forward in ``localize()``: ``"auto"`` or a fixed count
            (:mod:`baselines.threads`).
    """

    mean: Sequence[float] = IMAGENET_MEAN
    std: Sequence[float] = IMAGENET_STD

    def __init__(self, *, batch_size: int = 32, device: str = "cpu", resize: int | None = 224,
                 crop: int | None = 224, ranking_k: int = 20, index: str | None = None,
                 index_params: Mapping[str, Any] | None = None, sequence: bool = False, top_k: int = 5,
                 n_q: int = 10, v_min: float = 0.4, v_max: float = 2.5, window: int = 10,
                 mu: float | None = None, cone_hits: int | None = 1, cache: bool = False,
                 cache_dir: str | os.PathLike[str] | None = None,
                 precision: str = "fp32", threads: int | str = "auto") -> None:
        who = self.name
        self.batch_size, self.device = check_int(batch_size, "batch_size", minimum=1, who=who), str(device)
        self.resize = None if resize is None else check_int(resize, "resize", minimum=1, who=who)
        self.crop = None if crop is None else check_int(crop, "crop", minimum=1, who=who)
        self.ranking_k = check_int(ranking_k, "ranking_k", minimum=1, who=who)
        if not isinstance(sequence, (bool, np.bool_)):
            raise LocalizerArgumentError(f"{who}: sequence must be true or false, got {type(sequence).__name__} "
                                         f"{sequence!r}")
        self.sequence = bool(sequence)
        self.top_k = check_int(top_k, "top_k", minimum=1, who=who)
        self.n_q = check_int(n_q, "n_q", minimum=1, who=who)
        self.window = check_int(window, "window", minimum=0, who=who)
        self.v_min = check_number(v_min, "v_min", minimum=0, who=who)
        self.v_max = check_number(v_max, "v_max", minimum=0, who=who)
        if self.v_min > self.v_max:
            raise LocalizerArgumentError(f"{who}: speeds must satisfy v_min <= v_max, got v_min={self.v_min}, "
                                         f"v_max={self.v_max}")
        self.mu = None if mu is None else check_number(mu, "mu", who=who)
        self.cone_hits = None if cone_hits is None else check_int(cone_hits, "cone_hits", minimum=1, who=who)
        self.index = index
        self.index_params: dict[str, Any] = {}
        if index is not None:
            from baselines.retrieval import check_index_spec

            try:
                self.index_params = check_index_spec(index, index_params)
            except PlacebenchError as exc:
                raise LocalizerError(f"{self.name}: {exc}") from exc
        elif index_params:
            raise LocalizerError(f"{self.name}: index_params {dict(index_params)} given without an index")
        self.precision = check_precision(precision, self.name)
        self._threads = OnlineThreads(threads, self.name)
        self._db: np.ndarray | None = None
        self._index: Any = None
        self._matcher: Any = None
        self.cache = bool(cache)
        root = os.environ.get("PLACEBENCH_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "placebench")
        self.cache_dir = Path(cache_dir) if cache_dir is not None else Path(root) / "global"
        self.extracted = 0  # images run through the network by the last build()

    # --- to implement -------------------------------------------------------------------------------
    @abc.abstractmethod
    def describe(self, batch: torch.Tensor) -> torch.Tensor:
        """``[B, 3, H, W]`` normalised images -> ``[B, D]`` descriptors (any scale; normalised afterwards)."""

    def network_config(self) -> dict[str, Any]:
        """The subclass's own parameters for :meth:`config`."""
        return {}

    # --- descriptors --------------------------------------------------------------------------------
    def _network_input(self, images: Sequence[np.ndarray]) -> torch.Tensor:
        return to_network_input(images, resize=self.resize, crop=self.crop, mean=self.mean, std=self.std)

    @torch.inference_mode()
    def _describe_batch(self, batch: torch.Tensor) -> np.ndarray:
        """L2-normalised float32 descriptors of a preprocessed batch, in :attr:`precision`."""
        if self.precision != "fp32" and not getattr(self, "_prepared", False):
            for module in self.__dict__.values():
                if isinstance(module, torch.nn.Module):
                    prepare_module(module, self.precision)
            self._prepared = True
        with autocast(self.precision, torch.device(self.device).type):
            desc = self.describe(prepare_input(batch.to(self.device), self.precision)).float()
        desc = torch.nn.functional.normalize(desc.flatten(1), dim=1)
        return desc.cpu().numpy().astype(np.float32, copy=False)

    def descriptors(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """L2-normalised float32 descriptors ``[len(images), D]`` of RGB uint8 frames."""
        return self._describe_batch(self._network_input(images))

    def build(self, database: Traverse) -> None:
        with self._threads.batched():
            self._build(database)

    def _build(self, database: Traverse) -> None:
        n = len(database)
        self.extracted = 0
        path = self._descriptor_path(database) if self.cache else None
        if path is None:
            self._db = self._extract_rows(database, range(n), progress=True)
        else:
            from baselines.descriptor_cache import load_or_compute

            def compute() -> np.ndarray:
                self._store(path, self._extract_rows(database, range(n), progress=True))
                return np.load(path)

            # concurrent workers on one machine: the first extracts, the others wait and read its entry
            self._db = load_or_compute(path, lambda: self._cached(path, n), compute)
        if self.index is not None:
            from baselines.retrieval import make_index

            self._index = make_index(self._db, self.index, self.index_params)
        if self.sequence:
            from baselines.sequence import ConeMatcher

            self._matcher = ConeMatcher(n, n_q=self.n_q, v_min=self.v_min, v_max=self.v_max, window=self.window,
                                        cone_hits=self.cone_hits)

    # --- descriptor cache and sharded extraction (placebench.sweep.extraction) -----------------------
    def _extract_rows(self, database: Traverse, indices: Sequence[int], *, progress: bool = False) -> np.ndarray:
        from tqdm.auto import tqdm

        idx = [int(i) for i in indices]
        if any(not 0 <= i < len(database) for i in idx):
            raise LocalizerError(f"{self.name}: descriptor indices must lie in [0, {len(database)})")
        chunks = []
        for start in tqdm(range(0, len(idx), self.batch_size), desc=f"{self.name}: database", leave=False,
                          disable=not show_progress(progress) or len(idx) < 4 * self.batch_size):
            chunks.append(self.descriptors([database[i] for i in idx[start:start + self.batch_size]]))
            self.extracted += len(idx[start:start + self.batch_size])
        return np.concatenate(chunks) if chunks else np.zeros((0, 0), dtype=np.float32)

    def _descriptor_path(self, database: Traverse) -> Path | None:
        """The cache entry of this network + preprocessing on ``database`` (``None``: no database fingerprint)."""
        import hashlib
        import json

        from baselines.descriptor_cache import database_key, module_digest

        db_key = database_key(database)
        if db_key is None:
            return None
        net = getattr(self, "net", None)
        weights = module_digest(net) if isinstance(net, torch.nn.Module) else None
        key = json.dumps({"v": 1, "class": f"{type(self).__module__}.{type(self).__qualname__}",
                          "version": getattr(self, "version", ""), "network": self.network_config(),
                          "resize": self.resize, "crop": self.crop, "mean": list(self.mean), "std": list(self.std),
                          "weights": weights, "database": db_key,
                          **({"precision": self.precision} if self.precision != "fp32" else {})},
                         sort_keys=True, default=str)
        return self.cache_dir / f"{self.name}-{hashlib.sha256(key.encode()).hexdigest()[:24]}.npy"

    @staticmethod
    def _cached(path: Path, n: int) -> np.ndarray | None:
        if not path.is_file():
            return None
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError):  # a damaged cache entry is recomputed, never trusted
            return None
        ok = arr.ndim == 2 and arr.shape[0] == n and arr.dtype == np.float32 and bool(np.isfinite(arr).all())
        return arr if ok else None

    @staticmethod
    def _store(path: Path, descriptors: np.ndarray) -> None:
        from placebench.atomic import atomic_path

        with atomic_path(path, suffix=".npy") as tmp:
            np.save(tmp, np.ascontiguousarray(descriptors, dtype=np.float32), allow_pickle=False)

    def extract(self, database: Traverse, indices: Sequence[int]) -> np.ndarray:
        """The L2-normalised descriptors :meth:`build` computes for ``database[indices]``, float32
        ``[len(indices), D]`` (``indices=[]``: nothing to prepare, a ``(0, 0)`` array)."""
        return self._extract_rows(database, indices)

    def store_descriptors(self, database: Traverse, descriptors: np.ndarray) -> Path:
        """Write the full ``[len(database), D]`` matrix into the cache entry :meth:`build` reads (needs
        ``cache=True``)."""
        from baselines.descriptor_cache import cache_lock

        path = self._descriptor_path(database) if self.cache else None
        if path is None:
            raise LocalizerError(f"{self.name}: store_descriptors() needs cache=True and a database with a "
                                 "fingerprint")
        arr = np.asarray(descriptors)
        if arr.ndim != 2 or arr.shape[0] != len(database) or arr.dtype != np.float32 or not np.isfinite(arr).all():
            raise LocalizerError(f"{self.name}: store_descriptors() needs finite float32 descriptors with "
                                 f"{len(database)} rows, got {arr.shape} {arr.dtype}")
        with cache_lock(path):
            self._store(path, arr)
        return path

    def reset(self) -> None:
        if self._matcher is not None:
            self._matcher.reset()

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        if self._db is None:
            raise LocalizerError(f"{self.name}: localize() called before build(database)")
        threads = self._threads
        with threads.step():
            with threads.part("preprocess"):
                batch = self._network_input([observation["image"]])
            with threads.part("network"):
                q = self._describe_batch(batch)[0]
            with threads.part("search", database_bytes=self._db.nbytes):
                found = self._search(q)
            with threads.part("matching"):
                return self._decide(found)

    # the search and matching parts of one step (benchmarks.latency times each alone with exactly this code)
    def _search(self, q: np.ndarray) -> tuple[Any, ...]:
        """The search part: ``(ranking, cosines, matcher hits or None)`` of the exact cosine scan, or
        ``(rows, L2 distances)`` of the retrieval index."""
        assert self._db is not None
        if self._index is None:
            cos = self._db @ q
            return _top_k(cos, self.ranking_k), cos, (_top_k(cos, self.top_k) if self.sequence else None)
        return self._index.search(q, max(self.ranking_k, self.top_k))

    def _decide(self, found: tuple[Any, ...]) -> Answer:
        """The matching part: the answer from :meth:`_search`'s result."""
        return self._answer(*found) if self._index is None else self._answer_index(*found)

    def _answer(self, ranking: np.ndarray, cos: np.ndarray, hits: np.ndarray | None) -> Answer:
        """The answer from an exact cosine scan (``hits``: the sequence matcher's top_k, when matching)."""
        if hits is None:
            return Answer(int(ranking[0]), float(cos[ranking[0]]), ranking=ranking)
        dist = np.sqrt(np.maximum(2.0 - 2.0 * cos[hits].astype(np.float64), 0.0))
        return self._sequence_answer(hits, dist, ranking)

    def _answer_index(self, found: np.ndarray, d: np.ndarray) -> Answer:
        """The answer from a retrieval index's rows and L2 distances."""
        keep = found >= 0
        found, d = found[keep], d[keep]
        if not found.size:  # an approximate index found nothing
            return Answer.abstain(0.0, ranking=found)
        ranking, hits, dist = found[: self.ranking_k], found[: self.top_k], d[: self.top_k]
        if not self.sequence:
            return Answer(int(ranking[0]), 1.0 - float(d[0]) ** 2 / 2.0, ranking=ranking)
        return self._sequence_answer(hits, dist, ranking)

    def _sequence_answer(self, hits: np.ndarray, dist: np.ndarray, ranking: np.ndarray) -> Answer:
        result = self._matcher.step(hits, 1.0 / np.maximum(dist, 1e-12))
        ratio = float(result.ratio)
        if self.mu is not None and not ratio > self.mu:
            return Answer.abstain(ratio, ranking=ranking, candidate=int(result.best) if ratio > 0 else None)
        return Answer(int(result.best), ratio, ranking=ranking)

    def last_timings(self) -> Mapping[str, float]:
        """Wall seconds of the last ``localize()``'s parts: preprocess, network, search, matching (the
        optional :class:`placebench.Localizer` timing protocol)."""
        return self._threads.last_timings()

    def thread_settings(self) -> dict[str, Any]:
        """The thread sizes the steps ran with (:meth:`baselines.threads.OnlineThreads.settings`)."""
        return self._threads.settings()

    def config(self) -> dict[str, Any]:
        cfg: dict[str, Any] = {**self.network_config(), "resize": self.resize, "crop": self.crop,
                               "ranking_k": self.ranking_k, "sequence": self.sequence, "precision": self.precision}
        if self.index is not None:
            cfg.update(index=self.index, index_params=self.index_params)
        if self.sequence:
            cfg.update(top_k=self.top_k, n_q=self.n_q, v_min=self.v_min, v_max=self.v_max, window=self.window,
                       mu=self.mu, cone_hits=self.cone_hits)
        return cfg
