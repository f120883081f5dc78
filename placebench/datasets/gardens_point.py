"""Loader for frame-aligned datasets whose traverses are folders of numbered images (Gardens Point Walking).

Any manifest with ``"loader": "placebench.datasets.gardens_point:load_aligned"``, traverses with a
``pattern``, a ``tolerance`` ground-truth rule with ``reference: frame_index``, and options ``query``,
``database`` and ``tolerance`` can use it.
"""

from __future__ import annotations

from pathlib import Path

from placebench.datasets.manifest import Manifest, TraverseSpec
from placebench.episode_data import EpisodeData
from placebench.errors import DatasetNotFoundError, ManifestError
from placebench.ground_truth import GroundTruth
from placebench.traverse import Traverse


def pattern_traverse(manifest: Manifest, spec: TraverseSpec, root: Path, *,
                     image_size: tuple[int, int] | None = None) -> Traverse:
    """The traverse ``spec`` under ``root``; every file is checked to exist (one ``stat`` each) up front."""
    names = spec.file_names()
    if spec.folder is None or names is None:
        raise ManifestError(f"manifest {manifest.name!r}: traverse {spec.name!r} needs 'folder' and 'pattern' "
                            f"for this loader")
    folder = root / spec.folder
    if not folder.is_dir():
        raise DatasetNotFoundError(f"{manifest.name}: traverse folder {str(folder)!r} does not exist (expected "
                                   f"{spec.count} images named like {names[0]!r}); run `placebench data verify "
                                   f"{manifest.name} --root {root}`")
    paths = [folder / n for n in names]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise DatasetNotFoundError(f"{manifest.name}: {len(missing)} of {spec.count} images of traverse "
                                   f"{spec.name!r} are missing, first {str(missing[0])!r}; run `placebench data "
                                   f"verify {manifest.name} --root {root}`")
    return Traverse.from_paths(paths, name=spec.name, image_size=image_size, check_exists=False, root=root)


def load_aligned(manifest: Manifest, root: Path, *, query: str, database: str, tolerance: int,
                 image_size: tuple[int, int] | None = None) -> EpisodeData:
    """Episode of two frame-aligned traverses: positives of query i are ``[i-tol, i+tol] ∩ [0, N)``."""
    q = pattern_traverse(manifest, manifest.traverse(query), root, image_size=image_size)
    db = pattern_traverse(manifest, manifest.traverse(database), root, image_size=image_size)
    gt = GroundTruth.from_tolerance(len(q), len(db), tolerance)
    return EpisodeData(
        query=q, database=db, ground_truth=gt, sequential=manifest.sequential,
        name=f"{manifest.name}:{query}:{database}", frame_aligned=manifest.frame_aligned, tolerance=tolerance,
        info={"dataset": manifest.name, "options": {"query": query, "database": database, "tolerance": tolerance},
              "citation": manifest.citation, "root": str(root)})
