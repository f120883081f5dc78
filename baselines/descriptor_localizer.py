"""The descriptor pipeline: one image -> one global descriptor -> nearest database rows -> an answer.

Every CNN baseline (``alexnet-fc6``, ``gem-lite0``, ``unified``, ``unified-imagenet``) is a *method* on this
pipeline: a subclass of :class:`DescriptorLocalizer` that says how frames become network input and how a
batch becomes descriptors. The pipeline does everything else, once, for all of them.

**What a method supplies** (hloc-style: each method is one short file)::

    class MyMethod(DescriptorLocalizer):
        name = "my-method"

        def preprocess(self, images):          # RGB uint8 frames -> a batch tensor [B, ...]
            ...
        def describe(self, batch):             # batch (on self.device, under inference_mode) -> [B, D]
            ...
        def descriptor_key(self):              # JSON data the descriptors depend on (weights digest,
            ...                                # preprocessing...): part of the descriptor cache key

and optionally ``describe_query(batch) -> (descriptors, scenes or None)`` (one query frame: e.g. scene guesses
from the same forward), ``fit_database(database)`` (a database fit before any descriptor: unified's BatchNorm
calibration and NetVLAD clusters), ``descriptor_dim`` (known before the first batch), and the class flags
``l2_normalize`` (normalise each descriptor: cosine methods) and ``autocast_describe`` (run ``describe`` under
``precision``'s autocast with channels-last input; a method that places its own precision boundaries, as
unified does, sets it off). ``option_defaults`` overrides the pipeline's defaults for the method; the class's
signature (``inspect.signature``, what ``--arg`` and sweep specs are checked against) lists the method's own
parameters and every pipeline option with those defaults.

**What the pipeline owns**:

* the descriptor store (:mod:`baselines.descriptor_store`: one format, one folder, every read checked;
  ``cache``/``cache_dir``);
* batched extraction of the database (a background thread preprocesses the next batch while the network runs
  when a core is free) and the sharded-extraction protocol (:meth:`extract`, :meth:`store_descriptors`:
  :class:`placebench.localizer.ShardedExtraction`);
* the search: an exact cosine scan (``index=None``, :class:`baselines.cosine_scan.CosineScan`) or a retrieval
  index (:func:`baselines.index.make_index`; the exact ones scan with ``torch.mv`` on the pool the forward has
  just woken);
* the decision (:class:`baselines.decision.Decision`: top-1 or cone matching with uniqueness);
* the online step as four timed parts, preprocess, network, search, matching (:meth:`step_parts`, the very
  functions ``localize()`` runs and ``benchmarks.latency`` times alone; ``last_timings()``:
  :class:`placebench.localizer.TimedParts`) and their thread sizes (:class:`baselines.threads.OnlineThreads`,
  ``thread_settings()``).
"""

from __future__ import annotations

import abc
import contextlib
import inspect
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from tqdm.auto import tqdm

from baselines.cosine_scan import CosineScan
from baselines.decision import Decision
from baselines.descriptor_cache import cache_lock
from baselines.descriptor_store import DescriptorStore, StoreEntry
from baselines.precision import autocast, check_precision, prepare_input, prepare_module
from baselines.threads import OnlineThreads
from placebench.errors import EnvStateError, LocalizerError, PlacebenchError
from placebench.localizer import Answer, Localizer
from placebench.progress import show_progress
from placebench.threads import cpu_count
from placebench.traverse import Traverse

__all__ = ["DescriptorLocalizer", "NotBuiltError"]


class NotBuiltError(LocalizerError, EnvStateError):
    """``localize()`` before ``build(database)``."""


class DescriptorLocalizer(Localizer):
    """The pipeline (module docstring). Options:

    Args:
        batch_size: images per forward pass when describing the database.
        device: torch device of the network ("cpu", "cuda").
        ranking_k: length of the ranking in each answer (Recall@K).
        index, index_params: ``None``: an exact cosine scan of the L2-normalised descriptors; otherwise the
            retrieval index :func:`baselines.index.make_index` builds (``"float32"`` exact, ``"pq"`` with e.g.
            ``{"candidates": 200}``, ``"HNSW32,Flat"`` with ``{"ef_search": 128}``...); rows an approximate
            index does not find are left out.
        sequence, top_k, n_q, v_min, v_max, window, mu, cone_hits: the decision
            (:class:`baselines.decision.Decision`; ``cone_hits`` changes no descriptor, so it is in ``config()``
            but not in the cache keys).
        cache, cache_dir: keep the database descriptors in the descriptor store (default folder
            ``$PLACEBENCH_CACHE/descriptors``), so a second build on the same database runs no image.
        precision: ``"fp32"`` or ``"bf16"`` (:mod:`baselines.precision`); part of the cache key.
        threads: torch threads of the online forward: ``"auto"`` or a count (:mod:`baselines.threads`).
        progress: a progress bar while describing the database.
    """

    #: the method's own defaults for the pipeline's options (e.g. ``{"sequence": True}``)
    option_defaults: ClassVar[Mapping[str, Any]] = {}
    #: L2-normalise every descriptor (cosine methods)
    l2_normalize: ClassVar[bool] = False
    #: run :meth:`describe` under ``precision``'s autocast, on channels-last input
    autocast_describe: ClassVar[bool] = True
    #: the top-1 confidence rule (:data:`baselines.decision.CONFIDENCES`)
    confidence: ClassVar[str] = "cosine"

    def __init__(self, *, batch_size: int = 32, device: str = "cpu", ranking_k: int = 20, index: str | None = None,
                 index_params: Mapping[str, Any] | None = None, sequence: bool = False, top_k: int = 5,
                 n_q: int = 10, v_min: float = 0.4, v_max: float = 2.5, window: int = 10, mu: float | None = None,
                 cone_hits: int | None = 1, cache: bool = False, cache_dir: str | os.PathLike[str] | None = None,
                 precision: str = "fp32",
                 threads: int | str = "auto", progress: bool = True) -> None:
        from placebench.arguments import check_int

        who = self.name
        self.batch_size = check_int(batch_size, "batch_size", minimum=1, who=who)
        self.device = torch.device(device)
        self.decision = Decision(ranking_k=ranking_k, top_k=top_k, sequence=sequence, n_q=n_q, v_min=v_min,
                                 v_max=v_max, window=window, mu=mu, cone_hits=cone_hits,
                                 confidence=self.confidence, who=who)
        d = self.decision
        self.ranking_k, self.top_k, self.sequence, self.mu, self.matcher_params = (
            d.ranking_k, d.top_k, d.sequence, d.mu, d.matcher_params)
        self.index, self.index_params = index, self._check_index(index, index_params)
        self.precision = check_precision(precision, who)
        self._threads = OnlineThreads(threads, who)
        self.cache, self.progress = bool(cache), bool(progress)
        self.store = DescriptorStore(cache_dir)
        self._db: np.ndarray | None = None
        self._index: Any = None
        self._prepared = False
        self.extracted = 0  # images run through the network by the last build()
        self.cache_hits: list[str] = []  # what the last build() took from the cache

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.__signature__ = _options_signature(cls)  # type: ignore[attr-defined]

    def _check_index(self, index: str | None, params: Mapping[str, Any] | None) -> dict[str, Any]:
        if index is None:
            if params:
                raise LocalizerError(f"{self.name}: index_params {dict(params)} given without an index")
            return {}
        from baselines.index import check_index_spec

        try:
            return check_index_spec(index, params)
        except PlacebenchError as exc:
            raise LocalizerError(f"{self.name}: {exc}") from exc

    # --- the method ---------------------------------------------------------------------------------
    @abc.abstractmethod
    def preprocess(self, images: Sequence[np.ndarray]) -> torch.Tensor:
        """RGB uint8 frames -> the network's input batch."""

    @abc.abstractmethod
    def describe(self, batch: torch.Tensor) -> torch.Tensor:
        """A preprocessed batch (on :attr:`device`, under ``inference_mode``) -> ``[B, D]`` descriptors."""

    def describe_query(self, batch: torch.Tensor) -> tuple[torch.Tensor, Sequence[int | str] | None]:
        """One query frame's batch -> (descriptors, scene guesses or ``None``)."""
        return self.describe(batch), None

    def descriptor_key(self) -> Mapping[str, Any]:
        """JSON data the database descriptors depend on besides class, version and precision (cache key)."""
        return {}

    def fit_database(self, database: Traverse) -> None:
        """Fit what the method learns from the database, before any descriptor (default: nothing)."""

    @property
    def descriptor_dim(self) -> int | None:
        """The descriptor length when known before the first batch (``None``: read from it)."""
        return None

    # --- descriptors --------------------------------------------------------------------------------
    def _precision(self) -> contextlib.AbstractContextManager[Any]:
        if not self.autocast_describe:
            return contextlib.nullcontext()
        if self.precision != "fp32" and not self._prepared:
            for module in self.__dict__.values():
                if isinstance(module, torch.nn.Module):
                    prepare_module(module, self.precision)
            self._prepared = True
        return autocast(self.precision, self.device.type)

    def _finish(self, out: torch.Tensor) -> np.ndarray:
        desc = out.float().flatten(1)
        if self.l2_normalize:
            desc = torch.nn.functional.normalize(desc, dim=1)
        return desc.cpu().numpy().astype(np.float32, copy=False)

    def _input(self, batch: torch.Tensor) -> torch.Tensor:
        x = batch.to(self.device)
        return prepare_input(x, self.precision) if self.autocast_describe else x

    def _describe_rows(self, batch: torch.Tensor) -> np.ndarray:
        """float32 ``[B, D]`` descriptors of a preprocessed database batch."""
        with torch.inference_mode(), self._precision():
            return self._finish(self.describe(self._input(batch)))

    def _query_descriptor(self, batch: torch.Tensor) -> tuple[np.ndarray, Sequence[int | str] | None]:
        """The network part of a step: the frame's float32 descriptor ``[D]`` and its scene guesses."""
        with torch.inference_mode(), self._precision():
            out, scenes = self.describe_query(self._input(batch))
            return self._finish(out)[0], scenes

    def descriptors(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """float32 descriptors ``[len(images), D]`` of RGB uint8 frames, as :meth:`build` computes them."""
        return self._describe_rows(self.preprocess(images))

    def batches(self, database: Traverse, indices: Sequence[int], desc: str) -> Iterator[torch.Tensor]:
        """Preprocessed batches of ``database[indices]`` (batches start at ``indices[0]``). When the forward leaves
        a core free (torch runs on fewer threads than the process has cores) the next batch is decoded and
        preprocessed in a background thread while the network runs on this one (PIL and torch release the GIL);
        otherwise one after the other, since a third thread on the forward's cores slows every one of its
        parallel regions (measured for ``unified`` on 2 idle cores, 64 frames at 224 in memory, torch at 2 threads:
        0.85 s with the background thread, 0.74 s without, against 0.69 s for the bare forward). Only one thread
        reads the database, so frame sources need not be thread-safe."""
        chunks = [list(indices[s:s + self.batch_size]) for s in range(0, len(indices), self.batch_size)]

        def load(chunk: list[int]) -> torch.Tensor:
            return self.preprocess([database[int(i)] for i in chunk])

        bar = tqdm(total=len(indices), desc=desc, unit="img", disable=not show_progress(self.progress), leave=False)
        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"{self.name}-prefetch") \
            if cpu_count() > torch.get_num_threads() else None
        try:
            pending = pool.submit(load, chunks[0]) if chunks and pool is not None else None
            for k, chunk in enumerate(chunks):
                if pending is None:
                    batch = load(chunk)
                else:
                    batch = pending.result()
                    pending = pool.submit(load, chunks[k + 1]) if pool is not None and k + 1 < len(chunks) else None
                yield batch
                self.extracted += len(chunk)
                bar.update(len(chunk))
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
            bar.close()

    def _rows(self, database: Traverse, indices: Sequence[int], desc: str) -> Iterator[np.ndarray]:
        for batch in self.batches(database, indices, desc):
            yield self._describe_rows(batch)

    def _database_descriptors(self, database: Traverse, entry: StoreEntry | None) -> np.ndarray:
        """Every database descriptor, through the store's ``entry`` (``None``: computed in memory)."""
        n, desc = len(database), f"{self.name}: database descriptors"
        if entry is None:
            rows = np.ascontiguousarray(np.concatenate(list(self._rows(database, range(n), desc))), np.float32)
            bad = ~np.isfinite(rows).all(axis=1)
            if bad.any():
                raise LocalizerError(f"{self.name}: the descriptor of database image {int(np.flatnonzero(bad)[0])} "
                                     "holds NaN or inf")
            return rows
        rows, hit = self.store.load_or_compute(entry, n, lambda: self._rows(database, range(n), desc),
                                               self.descriptor_dim)
        if hit:
            self.cache_hits.append("descriptors")
        return rows

    def _entry(self, database: Traverse) -> StoreEntry | None:
        """The store entry of this method's descriptors of ``database`` (``None``: no cache, or no fingerprint)."""
        if not self.cache:
            return None
        config = {"class": f"{type(self).__module__}.{type(self).__qualname__}", "version": self.version,
                  "precision": self.precision, **self.descriptor_key()}
        return self.store.entry(self.name, config, database)

    # --- the protocol -------------------------------------------------------------------------------
    def build(self, database: Traverse) -> None:
        """Fit (if the method does), describe the database (or read it from the store), index it."""
        if len(database) == 0:
            raise LocalizerError(f"{self.name}: the database traverse is empty")
        with self._threads.batched():
            self.extracted, self.cache_hits = 0, []
            self.fit_database(database)
            self._db = self._index = None  # a build that fails leaves no half-built localizer
            db = self._database_descriptors(database, self._entry(database))
            if self.index is None:
                index: Any = CosineScan(db)
            else:
                from baselines.index import STORAGES, make_index

                params = dict(self.index_params)
                if self.index in STORAGES:  # the exact scan on torch's pool, awake after the forward (same answer)
                    params.setdefault("scan", "torch")
                index = make_index(db, self.index, params)
            self.decision.build(len(database))
            self._db, self._index = db, index

    def reset(self) -> None:
        self.decision.reset()

    def step_parts(self) -> list[tuple[str, Callable[[Any], Any], int]]:
        """``[(part, fn, database bytes)]``: ``localize()`` is ``fn``'s applied in turn to the frame, each timed
        and thread-sized as its part (``database bytes``: the search part's, for its BLAS sizing). Bound methods,
        so a deep copy of a built localizer (one per vector-env stream) steps its own state."""
        if self._db is None:
            raise NotBuiltError(f"{self.name}: localize() called before build(database)")
        return [("preprocess", self._preprocess_frame, 0), ("network", self._query_descriptor, 0),
                ("search", self._search, int(self._db.nbytes)), ("matching", self._decide, 0)]

    def _preprocess_frame(self, image: np.ndarray) -> torch.Tensor:
        return self.preprocess([image])

    def _search(self, found: tuple[np.ndarray, Any]) -> tuple[tuple[np.ndarray, ...], Any]:
        """The search part: the ranked rows the decision reads (and the scenes, passed on)."""
        return self._index.search(found[0], self.decision.rows_needed), found[1]

    def _decide(self, found: tuple[tuple[np.ndarray, ...], Any]) -> Answer:
        """The matching part: the answer from the search's rows."""
        return self.decision.decide(*found[0], scenes=found[1])

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        parts = self.step_parts()
        if "image" not in observation:
            raise LocalizerError(f"{self.name}: the observation has no 'image' (keys: {sorted(observation)})")
        value: Any = observation["image"]
        threads = self._threads
        with threads.step():
            for part, fn, nbytes in parts:
                with threads.part(part, database_bytes=nbytes):
                    value = fn(value)
        return value

    def last_timings(self) -> Mapping[str, float]:
        """Wall seconds of the last ``localize()``'s parts: preprocess, network, search, matching."""
        return self._threads.last_timings()

    def thread_settings(self) -> dict[str, Any]:
        """The thread sizes the steps ran with (:meth:`baselines.threads.OnlineThreads.settings`)."""
        return self._threads.settings()

    # --- sharded extraction (placebench.sweep.extraction) -------------------------------------------
    def extract(self, database: Traverse, indices: Sequence[int]) -> np.ndarray:
        """The descriptors :meth:`build` computes for ``database[indices]``, float32 ``[len(indices), D]`` (the
        database fit runs first, through its cache; ``indices=[]`` does only that). Batches start at
        ``indices[0]``: shards cut at multiples of ``batch_size`` run the very batches of an unsharded build."""
        self.fit_database(database)
        idx = [int(i) for i in indices]
        if any(not 0 <= i < len(database) for i in idx):
            raise LocalizerError(f"{self.name}: extract() indices must lie in [0, {len(database)})")
        rows = list(self._rows(database, idx, f"{self.name}: descriptors"))
        if not rows:
            return np.zeros((0, self.descriptor_dim or 0), dtype=np.float32)
        return np.ascontiguousarray(np.concatenate(rows), dtype=np.float32)

    def store_descriptors(self, database: Traverse, descriptors: np.ndarray) -> Path:
        """Write the full ``[len(database), D]`` matrix into the store entry :meth:`build` reads."""
        self.fit_database(database)
        entry = self._entry(database)
        if entry is None:
            raise LocalizerError(f"{self.name}: store_descriptors() needs the descriptor cache (it needs cache=True) "
                                 "and a database with a fingerprint")
        arr = np.asarray(descriptors)
        n, dim = len(database), self.descriptor_dim
        if (arr.ndim != 2 or arr.shape[0] != n or (dim is not None and arr.shape[1] != dim)
                or arr.dtype != np.float32 or not np.isfinite(arr).all()):
            raise LocalizerError(f"{self.name}: store_descriptors() needs finite float32 descriptors of shape "
                                 f"({n}, {dim or 'D'}), with {n} rows, one per database image; got {arr.shape} "
                                 f"{arr.dtype}")
        with cache_lock(entry.path):
            self.store.write(entry, [arr], n, arr.shape[1])
        return entry.path


def _options_signature(cls: type) -> inspect.Signature:
    """``cls``'s constructor signature with ``**kwargs`` spelled out: the options the next class up the chain
    takes, with ``cls.option_defaults`` as their defaults (what ``--arg`` and sweep specs are checked against)."""
    own = inspect.signature(cls.__init__)
    params = [p for p in list(own.parameters.values())[1:] if p.kind is not p.VAR_KEYWORD]
    if len(params) == len(own.parameters) - 1:
        return own.replace(parameters=params)
    parent = next(b for b in cls.__mro__[1:] if "__init__" in b.__dict__)
    inherited = (inspect.signature(parent) if parent is not DescriptorLocalizer
                 else inspect.signature(parent.__init__).replace(
                     parameters=list(inspect.signature(parent.__init__).parameters.values())[1:]))
    names = {p.name for p in params}
    defaults = getattr(cls, "option_defaults", {})
    extra = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY, default=defaults.get(p.name, p.default))
             for p in inherited.parameters.values() if p.name not in names and p.kind is not p.VAR_KEYWORD]
    return own.replace(parameters=params + extra)
