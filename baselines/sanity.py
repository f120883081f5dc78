"""Sanity localizers: ``random``, ``oracle`` and ``pixel-nn``. They prove the scoring is right.

- :class:`RandomLocalizer` (``random``): a uniformly random database index with a random confidence. Its
  precision is the chance rate, the mean fraction of the database that is a positive.
- :class:`OracleLocalizer` (``oracle``): reads the ground truth and answers a true positive for every query
  that has one (abstains otherwise). It must score precision = recall = 1 and AUPRC = 1; anything else
  is a bug in the environment or the metrics.
- :class:`PixelNNLocalizer` (``pixel-nn``): raw pixels, downsampled and patch-normalised
  (:func:`pixel_descriptor`), matched by nearest neighbour with cosine similarity; the confidence is that
  similarity. The weakest real method: a learnt descriptor that does not beat it is broken.

Only numpy, Pillow and placebench's public API are used here.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from PIL import Image

from baselines.cosine_scan import top_k_indices
from baselines.image_input import check_image
from placebench import Answer, EpisodeData, Localizer, Traverse
from placebench.arguments import check_int, check_ints, check_number
from placebench.errors import LocalizerArgumentError, LocalizerError, LocalizerInputError, PlacebenchError
from placebench.progress import show_progress

__all__ = ["OracleLocalizer", "PixelNNLocalizer", "RandomLocalizer", "pixel_descriptor", "pixel_descriptors"]


# --------------------------------------------------------------------------------------------------------
# pixel descriptors
# --------------------------------------------------------------------------------------------------------
def pixel_descriptor(image: np.ndarray, size: tuple[int, int] = (32, 64), patch: int = 8, *,
                     who: str = "pixel_descriptor", what: str = "image") -> np.ndarray:
    """A downsampled, patch-normalised, unit-length grey-level descriptor of one image.

    Steps (SeqSLAM's image pre-processing, Milford & Wyeth 2012):

    1. grey level ``g = mean(R, G, B)`` (a 2-D or ``H x W x 1`` image is taken as grey already);
    2. area-average downsampling (Pillow ``BOX``) to ``size = (H, W)``;
    3. patch normalisation: the image is cut into non-overlapping ``patch x patch`` blocks (the last
       row/column of blocks may be smaller) and each block is mapped to ``(g - mean) / std``; a flat block
       (``std < 1e-6``) becomes zeros;
    4. flattened (row-major) and scaled to unit L2 norm (an all-zero descriptor stays zero), so the dot
       product of two descriptors is their cosine similarity.

    Args:
        image: ``H x W x 3``, ``H x W x 1`` or ``H x W`` array of integers or finite floats (uint8 0..255
            expected), of any size (it is resampled to ``size``).
        size: ``(H, W)`` after downsampling.
        patch: side of the normalisation blocks in downsampled pixels (``patch >= 1``).
        who, what: how errors name the caller and the image.

    Returns:
        float32 array of length ``H * W``.

    Raises:
        LocalizerInputError: an image of another shape (RGBA included), empty, of a non-numeric dtype or
            with NaN/inf pixels (:func:`baselines.image_input.check_image`).
        LocalizerArgumentError: ``size`` is not two integers >= 1 or ``patch`` not an integer >= 1.
    """
    h, w = check_ints(size, "size", count=2, minimum=1, who=who)
    p = check_int(patch, "patch", minimum=1, who=who)
    arr = check_image(image, who, what)
    grey = arr.astype(np.float32).mean(axis=2) if arr.ndim == 3 else arr.astype(np.float32)
    small = np.asarray(Image.fromarray(grey, mode="F").resize((w, h), Image.Resampling.BOX), dtype=np.float32)
    out = np.empty_like(small)
    for y in range(0, h, p):
        for x in range(0, w, p):
            block = small[y:y + p, x:x + p]
            std = float(block.std())
            out[y:y + p, x:x + p] = (block - block.mean()) / std if std >= 1e-6 else 0.0
    vec = out.ravel()
    norm = float(np.linalg.norm(vec))
    return vec / norm if norm > 0 else vec


def pixel_descriptors(images: Iterable[np.ndarray], size: tuple[int, int] = (32, 64), patch: int = 8,
                      *, total: int | None = None, progress: bool = False, who: str = "pixel_descriptors",
                      what: str = "image") -> np.ndarray:
    """:func:`pixel_descriptor` of every image, stacked into a float32 ``[N, H * W]`` matrix (an error names
    the image by its index: ``"WHAT 3"``)."""
    from tqdm.auto import tqdm

    h, w = check_ints(size, "size", count=2, minimum=1, who=who)
    rows = [pixel_descriptor(img, (h, w), patch, who=who, what=f"{what} {i}")
            for i, img in enumerate(tqdm(images, total=total, desc="pixel descriptors",
                                         disable=not show_progress(progress), leave=False))]
    if not rows:
        return np.zeros((0, h * w), dtype=np.float32)
    return np.stack(rows).astype(np.float32, copy=False)


# --------------------------------------------------------------------------------------------------------
# localizers
# --------------------------------------------------------------------------------------------------------
class PixelNNLocalizer(Localizer):
    """Nearest neighbour on :func:`pixel_descriptor`; always answers, confidence = cosine similarity.

    Args:
        size: ``(H, W)`` of the downsampled image.
        patch: patch-normalisation block size.
        ranking_k: how many ranked candidates each answer carries (for Recall@K).
    """

    name = "pixel-nn"
    version = "1"

    def __init__(self, size: Sequence[int] = (32, 64), patch: int = 8, ranking_k: int = 20) -> None:
        h, w = check_ints(size, "size", count=2, minimum=1, who=self.name)
        self.size = (h, w)
        self.patch = check_int(patch, "patch", minimum=1, who=self.name)
        self.ranking_k = check_int(ranking_k, "ranking_k", minimum=1, who=self.name)
        self._db: np.ndarray | None = None

    def build(self, database: Traverse) -> None:
        db = pixel_descriptors(database, self.size, self.patch, total=len(database), progress=len(database) > 500,
                               who=self.name, what="database image")
        if len(db) == 0:
            raise LocalizerInputError(f"{self.name}: the database holds no image; expected at least one")
        self._db = db

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        if self._db is None:
            raise LocalizerError("pixel-nn: localize() called before build()")
        q = pixel_descriptor(observation["image"], self.size, self.patch, who=self.name, what="the query image")
        sims = self._db @ q
        ranking = top_k_indices(sims, self.ranking_k)
        best = int(ranking[0])
        return Answer(best, float(sims[best]), ranking=ranking)

    def config(self) -> dict[str, Any]:
        return {"size": list(self.size), "patch": self.patch, "ranking_k": self.ranking_k}


class RandomLocalizer(Localizer):
    """Uniformly random answers: the chance level every real method must beat.

    Each frame gets a random database index (or, with probability ``abstain_rate``, an abstention), a
    confidence uniform in [0, 1) and a random ranking of ``ranking_k`` distinct indices. The generator is
    seeded at :meth:`build`, so a run is reproducible; episodes continue the same stream.
    """

    name = "random"
    version = "1"

    def __init__(self, seed: int = 0, abstain_rate: float = 0.0, ranking_k: int = 20) -> None:
        # checked here, naming the argument: ranking_k=0 was an IndexError at the first frame
        self.seed = check_int(seed, "seed", minimum=0, who=self.name)
        self.abstain_rate = check_number(abstain_rate, "abstain_rate", minimum=0, maximum=1, who=self.name)
        self.ranking_k = check_int(ranking_k, "ranking_k", minimum=1, who=self.name)
        self._n_db = 0
        self._rng = np.random.default_rng(self.seed)

    def build(self, database: Traverse) -> None:
        self._n_db = len(database)
        self._rng = np.random.default_rng(self.seed)

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        if self._n_db == 0:
            raise LocalizerError("random: localize() called before build()")
        ranking = self._rng.permutation(self._n_db)[: self.ranking_k].astype(np.int64)
        confidence = float(self._rng.random())
        if self._rng.random() < self.abstain_rate:
            return Answer(None, confidence, ranking=ranking, candidate=int(ranking[0]))
        return Answer(int(ranking[0]), confidence, ranking=ranking)

    def config(self) -> dict[str, Any]:
        return {"seed": self.seed, "abstain_rate": self.abstain_rate, "ranking_k": self.ranking_k}


def _frame_key(image: np.ndarray) -> bytes:
    arr = np.ascontiguousarray(image)
    return hashlib.blake2b(arr.tobytes() + str(arr.shape).encode(), digest_size=16).digest()


class OracleLocalizer(Localizer):
    """Answers from the ground truth: it exists to test the scoring, never as a method.

    The oracle is not told where an episode starts (``random-starts`` hides it), so it recognises each
    query frame by the exact bytes of the image the environment emits: at :meth:`build` it renders every
    query frame through the same environment configuration and maps its digest to the frame's positives.
    It answers the middle positive (the centre of a tolerance window) with confidence 1, ranks all
    positives first, guesses the frame's true scene classes, and abstains (confidence 0) on queries with
    no positive. If two query frames are byte-identical but have different positives, it answers a
    positive they share, or the first frame's.

    It needs the environment the run uses. ``placebench.evaluate`` hands it over through the localizer
    hook ``bind_environment`` (see :mod:`placebench.localizer`) whenever the run's environment has a
    registered id, so ``OracleLocalizer()`` just works there (``placebench run oracle --env ID``).
    Otherwise construct it with the environment, either

    - ``OracleLocalizer(env="placebench/Synthetic-v0", env_kwargs={...})`` (an explicit environment wins
      over the bound one), or
    - ``OracleLocalizer(episode_data=data, env_kwargs={"image_size": (H, W)})`` for an env made with
      ``placebench.make_env(data, **env_kwargs)`` (no registered id, so nothing is bound).

    A frame the oracle has never seen raises :class:`~placebench.errors.LocalizerError`: the oracle was
    built for a different environment. Its arguments are checked at construction
    (:class:`~placebench.errors.LocalizerArgumentError`); an environment that cannot be made with
    ``env_kwargs`` or is not a placebench one is refused at :meth:`build`, naming it.
    """

    name = "oracle"
    version = "1"

    def __init__(self, env: str | None = None, env_kwargs: Mapping[str, Any] | None = None, *,
                 episode_data: EpisodeData | None = None, ranking_k: int = 20) -> None:
        self._check_arguments(env, env_kwargs, episode_data)
        self.env_id = env
        self.env_kwargs = dict(env_kwargs or {})
        self.episode_data = episode_data
        self.ranking_k = check_int(ranking_k, "ranking_k", minimum=1, who=self.name)
        self._table: dict[bytes, tuple[np.ndarray, list[int]]] | None = None
        self._n_db = 0

    @staticmethod
    def _check_arguments(env: Any, env_kwargs: Any, episode_data: Any) -> None:
        """:class:`LocalizerArgumentError` (or :class:`~placebench.errors.UnknownNameError` for an id that
        is not registered) unless ``env`` is a registered id or None, ``env_kwargs`` a mapping of keyword
        names or None, ``episode_data`` an :class:`EpisodeData` or None, and not both of ``env`` and
        ``episode_data`` are given: checked here, so a bad argument fails before the run starts."""
        from placebench.evaluation import resolve_env_id

        if env is not None and episode_data is not None:
            raise LocalizerArgumentError("oracle: pass at most one of env=<env id> or episode_data=<EpisodeData>")
        if env is not None:
            if not isinstance(env, str):
                raise LocalizerArgumentError(f"oracle: env must be a registered environment id (a string such as "
                                             f"'placebench/Synthetic-v0'), got {type(env).__name__} {env!r}")
            resolve_env_id(env)
        if env_kwargs is not None and not (isinstance(env_kwargs, Mapping)
                                           and all(isinstance(k, str) and k.isidentifier() for k in env_kwargs)):
            raise LocalizerArgumentError(f"oracle: env_kwargs must be a mapping of keyword names to values, got "
                                         f"{type(env_kwargs).__name__} {env_kwargs!r}")
        if episode_data is not None and not isinstance(episode_data, EpisodeData):
            raise LocalizerArgumentError(f"oracle: episode_data must be a placebench.EpisodeData, got "
                                         f"{type(episode_data).__name__}")

    def bind_environment(self, environment: Any) -> None:
        """The run's environment (``placebench.RunEnvironment``: ``id``, ``kwargs``), unless one was given."""
        if self.env_id is None and self.episode_data is None:
            self.env_id, self.env_kwargs = environment.id, dict(environment.kwargs)

    def build(self, database: Traverse) -> None:
        import gymnasium

        from placebench import PlaceRecognitionEnv, make_env

        if self.env_id is None and self.episode_data is None:
            raise LocalizerError("oracle: it does not know the environment (the ground truth it reads): run it "
                                 "through placebench.evaluate on a registered env id, or construct it with "
                                 "env=<env id> or episode_data=<EpisodeData>")
        try:
            env = (gymnasium.make(self.env_id, **self.env_kwargs) if self.env_id is not None
                   else make_env(self.episode_data, **self.env_kwargs))
        except PlacebenchError:
            raise
        except Exception as exc:  # gymnasium's or a foreign env's own error: name what the oracle was given
            raise LocalizerArgumentError(f"oracle: cannot make its environment {self.env_id or 'make_env(...)'} with "
                                         f"env_kwargs={self.env_kwargs}: {type(exc).__name__}: {exc}") from exc
        try:
            core = env.unwrapped
            if not isinstance(core, PlaceRecognitionEnv):
                raise LocalizerArgumentError(f"oracle: {self.env_id} is not a placebench environment "
                                             f"({type(core).__name__}); it reads a PlaceRecognitionEnv's ground truth")
            data, query = core.episode_data, core.query
            if len(core.database) != len(database):
                raise LocalizerError(f"oracle: built for a database of {len(core.database)} images but given "
                                     f"{len(database)}; construct it with the run's env id and kwargs")
            classes = {name: k for k, name in enumerate(data.scene_classes)}
            labels = query.scene_labels
            table: dict[bytes, tuple[np.ndarray, list[int]]] = {}
            for i in range(len(query)):
                pos = data.ground_truth.positives(i)
                scenes = sorted(classes[s] for s in labels[i]) if labels is not None and classes else []
                key = _frame_key(query[i])
                if key in table:
                    shared = np.intersect1d(table[key][0], pos)
                    if shared.size:
                        table[key] = (shared, table[key][1])
                    continue
                table[key] = (pos, scenes)
        finally:
            env.close()
        self._table = table
        self._n_db = len(database)

    def localize(self, observation: Mapping[str, np.ndarray]) -> Answer:
        if self._table is None:
            raise LocalizerError("oracle: localize() called before build()")
        entry = self._table.get(_frame_key(observation["image"]))
        if entry is None:
            raise LocalizerError("oracle: this frame is not one of the query frames it was built with; "
                                 "construct the oracle with the run's env id and env kwargs")
        pos, scenes = entry
        if pos.size == 0:
            return Answer(None, 0.0, ranking=np.arange(min(self.ranking_k, self._n_db)), scenes=scenes or None)
        best = int(pos[pos.size // 2])
        rest = np.setdiff1d(np.arange(self._n_db), pos)
        ranking = np.concatenate([[best], pos[pos != best], rest])[: self.ranking_k].astype(np.int64)
        return Answer(best, 1.0, ranking=ranking, scenes=scenes or None)

    def config(self) -> dict[str, Any]:
        return {"env": self.env_id, "env_kwargs": self.env_kwargs, "ranking_k": self.ranking_k,
                "episode_data": None if self.episode_data is None else self.episode_data.name}
