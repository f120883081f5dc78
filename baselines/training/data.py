"""Training inputs: labelled scene images and place-recognition tuples, checked before any training starts.

Two kinds of data feed the recipes of ALGORITHMS.md section 3:

- :class:`SceneData` (scene branch, §3.1): images with one class index each, built from a class-folder tree
  (``ImageFolder`` layout), a Places365 file list (``relative/path.jpg label`` per line) or the scene labels
  of traverses (the synthetic route's ``scenes`` metadata).
- :class:`TripletData` (description branch, §3.2): a database and a query traverse with, per query, the
  *positives* (database images within 10 m) and the *non-negatives* (within 25 m; everything else may serve
  as a negative). Built from positions (:meth:`TripletData.from_positions`) or from any
  :class:`~placebench.EpisodeData`'s ground truth (:meth:`TripletData.from_episode`). Queries without a
  positive are dropped, as the reference code does (``nonTrivPosDistSqThr``).

Everything here is placebench's public API plus numpy: no torch.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from placebench import EpisodeData, GroundTruth, Traverse
from placebench.errors import DatasetNotFoundError, EmptyDatasetError, TrainingDataError
from placebench.progress import show_progress
from placebench.scene_names import SceneNameError, canonical_scene_name, canonical_scene_names
from placebench.traverse import IMAGE_SUFFIXES, natural_key

# --------------------------------------------------------------------------------------------------------
# Scene classification data
# --------------------------------------------------------------------------------------------------------


@dataclass
class SceneData:
    """Images with one class index each (and optionally the full multi-label set per image).

    Attributes:
        images: the images, a :class:`~placebench.Traverse` (lazy decoding).
        labels: int64 ``[N]`` class indices into ``classes`` (the training target).
        classes: the class names; index = class id.
        label_sets: per image the set of correct class indices (multi-label ground truth: a top-1 guess is
            a hit when it lies in the set); ``None`` means ``{labels[i]}``.
        name: a short description used in logs.
    """

    images: Traverse
    labels: np.ndarray
    classes: tuple[str, ...]
    label_sets: list[frozenset[int]] | None = None
    name: str = "scenes"

    def __post_init__(self) -> None:
        self.labels = np.asarray(self.labels, dtype=np.int64)
        # one spelling per class everywhere (Places365's "/a/airfield" is West Lake's "airfield")
        self.classes = canonical_scene_names(self.classes, where=f"{self.name}: class list")
        if len(self.labels) != len(self.images):
            raise TrainingDataError(f"{self.name}: {len(self.labels)} labels for {len(self.images)} images")
        if len(self.labels) and (self.labels.min() < 0 or self.labels.max() >= len(self.classes)):
            raise TrainingDataError(f"{self.name}: labels must lie in [0, {len(self.classes)}), got range "
                                    f"[{self.labels.min()}, {self.labels.max()}]")

    def __len__(self) -> int:
        return len(self.labels)

    def targets(self) -> list[frozenset[int]]:
        """Per image the set of class indices a prediction may hit."""
        if self.label_sets is not None:
            return self.label_sets
        return [frozenset([int(v)]) for v in self.labels]

    def require_classes(self, minimum: int = 2) -> SceneData:
        """Raise :class:`TrainingDataError` unless at least ``minimum`` classes have images."""
        present = np.unique(self.labels)
        if present.size < minimum:
            names = [self.classes[i] for i in present]
            raise TrainingDataError(f"{self.name}: scene training needs images of at least {minimum} classes, "
                                    f"found {present.size} ({names}); a classifier over one class learns "
                                    "nothing")
        return self

    def remap(self, classes: Sequence[str]) -> SceneData:
        """The same images with labels re-indexed into another vocabulary ``classes`` (a superset; names are
        compared in their canonical spelling)."""
        classes = canonical_scene_names(classes, where=f"{self.name}: target vocabulary")
        index = {c: i for i, c in enumerate(classes)}
        missing = sorted(set(self.classes) - set(index))
        if missing:
            raise TrainingDataError(f"{self.name}: classes {missing[:5]} are not in the model's "
                                    f"{len(classes)}-class vocabulary")
        lut = np.array([index[c] for c in self.classes], dtype=np.int64)
        sets = None if self.label_sets is None else [frozenset(int(lut[j]) for j in s) for s in self.label_sets]
        return SceneData(self.images, lut[self.labels], classes, sets, self.name)


def image_folder(root: str | os.PathLike[str], *, image_size: tuple[int, int] | None = None,
                 classes: Sequence[str] | None = None) -> SceneData:
    """A class-folder tree: ``root/<class>/**/<image>`` (torchvision's ``ImageFolder`` layout).

    Classes are the sub-folders of ``root`` that hold at least one image (searched recursively), named in their
    canonical spelling (``Bus Station`` -> ``bus_station``), in sorted order (or the given ``classes`` order,
    which must name every folder). Raises
    :class:`DatasetNotFoundError` for a missing root, :class:`EmptyDatasetError` when no image is found and
    :class:`TrainingDataError` when fewer than two classes have images.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetNotFoundError(f"image-folder root {str(root)!r} does not exist or is not a directory")
    found: dict[str, list[Path]] = {}
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        files = sorted((p for p in sub.rglob("*") if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                       key=lambda p: (str(p.parent), natural_key(p)))
        if files:
            try:
                name = canonical_scene_name(sub.name)
            except SceneNameError as exc:
                raise TrainingDataError(f"image-folder root {str(root)!r}: class folder {sub.name!r}: {exc}") from None
            if name in found:
                raise TrainingDataError(f"image-folder root {str(root)!r}: class folders {sub.name!r} and another "
                                        f"are spellings of one class {name!r}")
            found[name] = files
    if not found:
        raise EmptyDatasetError(f"image-folder root {str(root)!r} has no class folder with images "
                                f"({', '.join(IMAGE_SUFFIXES)}); expected root/<class>/<image>")
    if len(found) < 2:
        only = next(iter(found))
        raise TrainingDataError(f"image-folder root {str(root)!r} has a single class folder ({only!r}); scene "
                                "training needs at least two classes (root/<class>/<image>, one folder per class)")
    names = tuple(sorted(found)) if classes is None else canonical_scene_names(classes, where=f"{root}: classes")
    unknown = sorted(set(found) - set(names))
    if unknown:
        raise TrainingDataError(f"image-folder root {str(root)!r}: class folders {unknown[:5]} are not in the "
                                f"given class list of {len(names)} names")
    index = {c: i for i, c in enumerate(names)}
    paths = [p for c in sorted(found) for p in found[c]]
    labels = [index[c] for c in sorted(found) for _ in found[c]]
    trav = Traverse.from_paths(paths, name=root.name, image_size=image_size, check_exists=False, root=root)
    return SceneData(trav, np.asarray(labels), names, name=f"imagefolder:{root}")


def read_categories(path: str | os.PathLike[str]) -> tuple[str, ...]:
    """Places365 ``categories_places365.txt``: ``/a/airfield 0`` per line -> class names by index, in their
    canonical spelling (``airfield``, :func:`placebench.scene_names.canonical_scene_name`), the spelling
    datasets' labels, checkpoints and localizers use."""
    rows = _read_pairs(path, "category")
    names: dict[int, str] = {}
    for lineno, name, idx in rows:
        if idx in names:
            raise TrainingDataError(f"{path}:{lineno}: class index {idx} appears twice ({names[idx]!r}, {name!r})")
        try:
            names[idx] = canonical_scene_name(name)
        except SceneNameError as exc:
            raise TrainingDataError(f"{path}:{lineno}: {exc}") from None
    if sorted(names) != list(range(len(names))):
        raise TrainingDataError(f"{path}: class indices must be 0..{len(names) - 1} without gaps")
    return canonical_scene_names((names[i] for i in range(len(names))), where=str(path))


def _read_pairs(path: str | os.PathLike[str], what: str) -> list[tuple[int, str, int]]:
    path = Path(path)
    if not path.is_file():
        raise DatasetNotFoundError(f"{what} list {str(path)!r} does not exist")
    rows = []
    with open(path, encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.rsplit(maxsplit=1)
            if len(parts) != 2:
                raise TrainingDataError(f"{path}:{lineno}: expected '<path> <class index>', got {line!r}")
            try:
                idx = int(parts[1])
            except ValueError:
                raise TrainingDataError(f"{path}:{lineno}: class index {parts[1]!r} is not an integer "
                                        f"(expected '<path> <class index>')") from None
            if idx < 0:
                raise TrainingDataError(f"{path}:{lineno}: class index {idx} is negative")
            rows.append((lineno, parts[0], idx))
    if not rows:
        raise EmptyDatasetError(f"{what} list {str(path)!r} has no entries")
    return rows


def places365_list(list_file: str | os.PathLike[str], root: str | os.PathLike[str], *,
                   categories: str | os.PathLike[str] | Sequence[str] | None = None,
                   image_size: tuple[int, int] | None = None, check_files: int = 16) -> SceneData:
    """A Places365 file list (``places365_train_standard.txt`` / ``places365_val.txt``): one
    ``<path relative to root> <class index>`` per line.

    ``categories`` (a ``categories_places365.txt`` file or a list of names) gives the class names; without it
    the classes are named by their index and their number is ``max(label) + 1``. The first ``check_files``
    paths are checked to exist up front, so a wrong ``--root`` fails before training rather than at the
    first batch (checking all 1.8 M would cost minutes on a network disk).
    """
    rows = _read_pairs(list_file, "Places365 file")
    root = Path(root)
    if not root.is_dir():
        raise DatasetNotFoundError(f"Places365 image root {str(root)!r} does not exist or is not a directory")
    if categories is None:
        names = tuple(str(i) for i in range(max(r[2] for r in rows) + 1))
    elif isinstance(categories, (str, os.PathLike)):
        names = read_categories(categories)
    else:
        names = tuple(categories)
    for lineno, _, idx in rows:
        if idx >= len(names):
            raise TrainingDataError(f"{list_file}:{lineno}: class index {idx} outside the {len(names)} classes")
    paths = [str(root / p.lstrip("/")) for _, p, _ in rows]
    for (lineno, rel, _), p in zip(rows[:check_files], paths[:check_files]):
        if not os.path.isfile(p):
            raise DatasetNotFoundError(f"{list_file}:{lineno}: image {rel!r} not found under root {str(root)!r} "
                                       f"(looked for {p!r})")
    labels = np.array([r[2] for r in rows], dtype=np.int64)
    trav = Traverse.from_paths(paths, name=Path(list_file).stem, image_size=image_size, check_exists=False,
                               root=root)
    return SceneData(trav, labels, names, name=f"places365:{list_file}")


def scenes_from_traverses(traverses: Sequence[Traverse], classes: Sequence[str], *, name: str = "traverses",
                          single_label_only: bool = True) -> SceneData:
    """Scene data from the ``scenes`` metadata of traverses (e.g. the synthetic route's frames).

    Training needs one target per image: with ``single_label_only`` images whose label set is not exactly one
    class (blends between segments, unlabelled frames) are left out; otherwise the alphabetically first label
    is the target. ``label_sets`` keeps the full sets so evaluation counts a guess of any correct class.
    """
    classes = canonical_scene_names(classes, where=f"{name}: scene vocabulary")
    if not classes:
        raise TrainingDataError(f"{name}: no scene vocabulary given (EpisodeData.scene_classes is empty)")
    index = {c: i for i, c in enumerate(classes)}
    keep: list[tuple[int, int]] = []
    labels: list[int] = []
    sets: list[frozenset[int]] = []
    for t, trav in enumerate(traverses):
        lab = trav.scene_labels
        if lab is None:
            raise TrainingDataError(f"{name}: traverse {trav.name!r} has no 'scenes' metadata column")
        for i, s in enumerate(lab):
            unknown = sorted(set(s) - set(index))
            if unknown:
                raise TrainingDataError(f"{name}: image {i} of traverse {trav.name!r} has labels {unknown} "
                                        "outside the scene vocabulary")
            if not s or (single_label_only and len(s) != 1):
                continue
            keep.append((t, i))
            labels.append(index[sorted(s)[0]])
            sets.append(frozenset(index[c] for c in s))
    if not keep:
        raise EmptyDatasetError(f"{name}: no image with a single scene label")
    return SceneData(concat_traverses(traverses, keep, name=name), np.asarray(labels), classes, sets, name)


def concat_traverses(traverses: Sequence[Traverse], items: Sequence[tuple[int, int]] | None = None, *,
                     name: str = "concat") -> Traverse:
    """One lazy traverse yielding ``traverses[t][i]`` for each ``(t, i)`` in ``items`` (default: all)."""
    if items is None:
        items = [(t, i) for t, trav in enumerate(traverses) for i in range(len(trav))]
    items = list(items)
    src = np.asarray(items, dtype=np.int64).reshape(-1, 2)
    sizes = {tuple(tr.image_size) if tr.image_size else None for tr in traverses}
    if len(sizes) > 1:
        raise TrainingDataError(f"{name}: traverses have different image sizes {sorted(map(str, sizes))}")
    all_paths = [tr.paths for tr in traverses]
    meta = pd.DataFrame({"path": pd.Series([all_paths[t][i] for t, i in items], dtype=object)})
    digest = hashlib.sha256(np.ascontiguousarray(src).tobytes()).hexdigest()[:16]
    fingerprint = "|".join(tr.fingerprint() for tr in traverses) + f"|items:{digest}"

    def frame(k: int) -> np.ndarray:
        t, i = src[k]
        return traverses[int(t)][int(i)]

    return Traverse(meta, name=name, image_size=None, frame_function=frame, fingerprint_source=fingerprint)


def materialize(trav: Traverse, *, progress: bool = False) -> Traverse:
    """The same traverse (metadata, order) with every frame decoded once into one in-memory uint8 array.

    Training reads each image many times (every cache refresh, every tuple); for small generated routes
    rendering dominates, so rendering once pays off. Costs ``N x H x W x 3`` bytes: use it for small data only.
    """
    from tqdm.auto import tqdm

    first = np.asarray(trav[0], dtype=np.uint8)
    frames = np.empty((len(trav), *first.shape), dtype=np.uint8)
    frames[0] = first
    for i in tqdm(range(1, len(trav)), desc=f"render {trav.name}", leave=False, disable=not show_progress(progress)):
        frames[i] = trav[i]
    return Traverse(trav.metadata.copy(), name=trav.name, frame_function=lambda i: frames[i],
                    fingerprint_source=f"materialized:{trav.fingerprint()}")


def materialize_episode(episode: EpisodeData, *, progress: bool = False) -> EpisodeData:
    """:func:`materialize` both traverses of an episode (ground truth and everything else unchanged)."""
    import dataclasses

    return dataclasses.replace(episode, query=materialize(episode.query, progress=progress),
                               database=materialize(episode.database, progress=progress))


# --------------------------------------------------------------------------------------------------------
# Place-recognition tuples
# --------------------------------------------------------------------------------------------------------


@dataclass
class TripletData:
    """Training tuples for the description branch (ALGORITHMS 3.2).

    Attributes:
        database, queries: the images; descriptors of both are cached (the reference caches all training
            images, database and queries).
        positives: per query, the sorted database indices a positive may be picked from (within 10 m).
        non_negatives: per query, the sorted database indices that must never serve as negatives (within
            25 m; a superset of ``positives``).
        name: a short description used in logs.
    """

    database: Traverse
    queries: Traverse
    positives: list[np.ndarray]
    non_negatives: list[np.ndarray]
    name: str = "tuples"
    dropped: int = field(default=0)

    def __post_init__(self) -> None:
        if len(self.positives) != len(self.queries) or len(self.non_negatives) != len(self.queries):
            raise TrainingDataError(f"{self.name}: {len(self.positives)} positive and {len(self.non_negatives)} "
                                    f"non-negative lists for {len(self.queries)} queries")
        n_db = len(self.database)
        for i, (p, nn) in enumerate(zip(self.positives, self.non_negatives)):
            if p.size == 0:
                raise TrainingDataError(f"{self.name}: query {i} has no positive (drop it first)")
            if not np.isin(p, nn).all():
                raise TrainingDataError(f"{self.name}: positives of query {i} must be non-negatives too")
            if nn.size >= n_db:
                raise TrainingDataError(f"{self.name}: query {i} has no negative: all {n_db} database images "
                                        "lie within the negative radius")

    @property
    def n_queries(self) -> int:
        return len(self.queries)

    @classmethod
    def _build(cls, database: Traverse, queries: Traverse, pos: list[np.ndarray], nonneg: list[np.ndarray],
               name: str) -> TripletData:
        keep = [i for i, p in enumerate(pos) if len(p) > 0]
        if not keep:
            raise TrainingDataError(f"{name}: no query has a positive database image; triplet training needs "
                                    "at least one (check the radius / ground truth)")
        n_db = len(database)
        keep = [i for i in keep if len(np.union1d(nonneg[i], pos[i])) < n_db]
        if not keep:
            raise TrainingDataError(f"{name}: no query has a negative: every database image lies within the "
                                    "negative radius of every query; use a larger database or a smaller radius")
        q = queries if len(keep) == len(queries) else queries.subset(keep)
        return cls(database, q, [np.asarray(pos[i], np.int64) for i in keep],
                   [np.union1d(nonneg[i], pos[i]).astype(np.int64) for i in keep], name,
                   dropped=len(queries) - len(keep))

    @classmethod
    def from_positions(cls, queries: Traverse, database: Traverse, *, positive_radius: float = 10.0,
                       negative_radius: float = 25.0, name: str | None = None) -> TripletData:
        """Positives within ``positive_radius`` metres, non-negatives within ``negative_radius`` (§3.2)."""
        name = name or f"{queries.name}->{database.name}"
        for trav in (queries, database):
            if not trav.has_positions:
                raise TrainingDataError(f"{name}: traverse {trav.name!r} has no positions (metadata columns "
                                        "'east'/'north'); triplet training needs positions or ground truth")
        if negative_radius < positive_radius:
            raise TrainingDataError(f"{name}: negative radius {negative_radius} m is smaller than the positive "
                                    f"radius {positive_radius} m")
        gt = GroundTruth.from_radius(queries.positions, database.positions, positive_radius,
                                     soft_radius=negative_radius)
        return cls._build(database, queries, gt.all_positives(), gt.all_positives(soft=True), name)

    @classmethod
    def from_ground_truth(cls, queries: Traverse, database: Traverse, ground_truth: GroundTruth, *,
                          non_negatives: GroundTruth | None = None, name: str | None = None) -> TripletData:
        """Positives = the hard ground truth; non-negatives = ``non_negatives``' soft (or hard) sets, else
        the ground truth's soft set when it has one, else its hard set."""
        name = name or f"{queries.name}->{database.name}"
        if ground_truth.n_queries != len(queries) or ground_truth.n_db != len(database):
            raise TrainingDataError(f"{name}: ground truth is {ground_truth.n_queries} x {ground_truth.n_db}, "
                                    f"traverses are {len(queries)} queries x {len(database)} database images")
        src = non_negatives or ground_truth
        return cls._build(database, queries, ground_truth.all_positives(), src.all_positives(soft=True), name)

    @classmethod
    def from_episode(cls, episode: EpisodeData, *, positive_radius: float | None = 10.0,
                     negative_radius: float | None = 25.0, use: str = "auto") -> TripletData:
        """Tuples from an EpisodeData.

        ``use="positions"``: radii on the traverses' positions; ``"ground_truth"``: the episode's ground truth
        (hard = positives, soft or hard = non-negatives); ``"auto"``: positions when both traverses have them,
        else ground truth.
        """
        if use not in ("auto", "positions", "ground_truth"):
            raise TrainingDataError(f"use must be 'auto', 'positions' or 'ground_truth', got {use!r}")
        has_pos = episode.query.has_positions and episode.database.has_positions
        if use == "positions" or (use == "auto" and has_pos):
            return cls.from_positions(episode.query, episode.database, positive_radius=positive_radius or 10.0,
                                      negative_radius=negative_radius or 25.0, name=episode.name)
        return cls.from_ground_truth(episode.query, episode.database, episode.ground_truth, name=episode.name)

    @classmethod
    def concat(cls, parts: Sequence[TripletData], *, name: str = "tuples") -> TripletData:
        """Several routes as one training set: database indices are offset, so a query's positives and
        non-negatives stay within its own route and every other route's images are negatives (they are
        other places)."""
        if not parts:
            raise TrainingDataError("no training route given")
        if len(parts) == 1:
            return parts[0]
        offsets = np.cumsum([0] + [len(p.database) for p in parts])
        db = concat_traverses([p.database for p in parts], name=f"{name}-db")
        q = concat_traverses([p.queries for p in parts], name=f"{name}-q")
        pos = [x + offsets[k] for k, p in enumerate(parts) for x in p.positives]
        nn = [x + offsets[k] for k, p in enumerate(parts) for x in p.non_negatives]
        return cls(db, q, pos, nn, name, dropped=sum(p.dropped for p in parts))


def require_triplet_source(data: object, what: str = "training data") -> None:
    """Raise :class:`TrainingDataError` unless ``data`` can give triplets (an EpisodeData or TripletData)."""
    if isinstance(data, (TripletData, EpisodeData)):
        return
    if isinstance(data, SceneData):
        raise TrainingDataError(f"{what}: a class-labelled image set ({data.name}) has no positions or ground "
                                "truth; triplet training needs a place-recognition dataset")
    raise TrainingDataError(f"{what}: expected an EpisodeData or TripletData, got {type(data).__name__}")
