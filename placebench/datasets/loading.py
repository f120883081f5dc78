"""``placebench.datasets.load``: build an episode of a manifest-described dataset from a local copy.

``load(name, root=DIR, **options)`` reads the manifest ``name``, checks the options against the ones it
declares (unknown names and wrong types raise :class:`~placebench.errors.DatasetOptionError`), fills in the
defaults, and calls the manifest's ``loader`` (a ``"module:function"`` string) as
``loader(manifest, root, image_size=..., **options)``. Nothing is hard-coded per dataset here.

Options per built-in dataset (``placebench data describe NAME`` prints them):

- ``gardens_point``: ``query='day_left'``, ``database='day_right'``, ``tolerance=5``;
- ``west_lake``: ``route='red'`` (``'yellow'``, ``'blue'``), ``tolerance=5``;
- ``pittsburgh30k``: ``split='test'`` (``'train'``, ``'val'``), ``radius=25.0``, ``source='auto'``,
  ``patchnetvlad_dir=None``; ``pittsburgh250k``: ``split='test'``, ``radius=25.0``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from placebench.datasets.manifest import Manifest, get_manifest, list_manifests, resolve_callable
from placebench.episode_data import EpisodeData
from placebench.errors import DatasetNotFoundError, ManifestError

#: environment variable naming a folder that holds one sub-folder per dataset (``$PLACEBENCH_DATA/<name>``)
DATA_ROOT_ENV = "PLACEBENCH_DATA"


def list_datasets() -> list[str]:
    """Names of every known dataset (built-in manifests plus ``$PLACEBENCH_MANIFESTS``), sorted."""
    return [m.name for m in list_manifests()]


def needs_root(manifest: Manifest) -> bool:
    """Whether the dataset reads files (everything except generated datasets such as the synthetic route)."""
    return bool(any(t.folder is not None for t in manifest.traverses) or manifest.splits or manifest.label_files)


def resolve_root(manifest: Manifest, root: str | os.PathLike[str] | None) -> Path | None:
    """``root``, or ``$PLACEBENCH_DATA/<name>`` when it is ``None``; must be an existing folder."""
    if root is None:
        if not needs_root(manifest):
            return None
        base = os.environ.get(DATA_ROOT_ENV)
        if not base:
            raise DatasetNotFoundError(f"dataset {manifest.name!r} needs root=<folder of the local copy> (or set "
                                       f"${DATA_ROOT_ENV} to a folder holding {manifest.name}/); "
                                       f"see `placebench data describe {manifest.name}`")
        root = Path(base) / manifest.name
    path = Path(root).expanduser()
    if not path.is_dir():
        raise DatasetNotFoundError(f"dataset {manifest.name!r}: root {str(path)!r} does not exist or is not a "
                                   f"directory. {manifest.download}")
    return path


def load(name: str, root: str | os.PathLike[str] | None = None, *, image_size: tuple[int, int] | None = None,
         **options: Any) -> EpisodeData:
    """The episode of dataset ``name`` read from the local copy at ``root``.

    Args:
        name: a dataset name (``placebench data list``).
        root: the folder of the local copy (see the manifest's ``download``); defaults to
            ``$PLACEBENCH_DATA/<name>``. Generated datasets need none.
        image_size: resize every image to ``(H, W)`` when it is decoded (``None``: native size).
        **options: the dataset's options as declared in its manifest (e.g. ``query``, ``database``,
            ``tolerance`` for Gardens Point; ``route`` for West Lake; ``split`` for Pittsburgh).

    Raises:
        UnknownNameError: no such dataset. DatasetOptionError: an unknown option or a bad value.
        DatasetNotFoundError, MetadataError, GroundTruthError: the local copy is missing or inconsistent.
    """
    manifest = get_manifest(name)
    resolved = manifest.resolve_options(options)
    path = resolve_root(manifest, root)
    loader = resolve_callable(manifest.loader, what=f"manifest {manifest.name!r} field 'loader'")
    episode = loader(manifest, path, image_size=image_size, **resolved)
    if not isinstance(episode, EpisodeData):
        raise ManifestError(f"loader {manifest.loader!r} of dataset {name!r} returned {type(episode).__name__}, "
                            f"expected EpisodeData")
    return episode


def describe(name: str) -> str:
    """A human-readable description of dataset ``name``: source, layout, ground truth and options."""
    m = get_manifest(name)
    lines = [f"{m.name}: {m.title}", "", m.description, "", f"citation: {m.citation}", f"licence:  {m.license}",
             f"url:      {m.url}", f"download: {m.download}"]
    if m.attribution:
        lines.append(f"attribution: {m.attribution}")
    lines += ["", f"sequential: {m.sequential}   frame-aligned: {m.frame_aligned}",
              f"ground truth: {m.ground_truth_summary()}"]
    if m.ground_truth.description:
        lines.append(f"  {m.ground_truth.description}")
    if m.traverses:
        lines += ["", "traverses (ROOT/...):"]
        for t in m.traverses:
            where = f"{t.folder}/{t.pattern or '*'}" if t.folder is not None else "(generated)"
            lines.append(f"  {t.name:<18} {t.count:>7} images  {where}  {t.description}".rstrip())
    if m.routes:
        lines += ["", "routes:"]
        lines += [f"  {r.name:<8} database {r.database}, query {r.query}, labels {r.labels}" for r in m.routes]
    if m.splits:
        lines += ["", "splits:"]
        for s in m.splits:
            alt = " (or patchnetvlad files)" if s.patchnetvlad else ""
            lines.append(f"  {s.name:<6} {s.n_db:>6} db / {s.n_queries:>5} q   dbStruct ROOT/{s.mat}{alt}; database "
                         f"images under ROOT/{s.database_folder}, queries under ROOT/{s.query_folder}")
    if m.label_files:
        lines += ["", "label files:"] + [f"  ROOT/{f.path}  ({f.format})" for f in m.label_files]
    if m.scene_vocabulary:
        lines.append(f"scene vocabulary: ROOT/{m.scene_vocabulary} when present, else the labels found")
    if m.options:
        lines += ["", "load options (placebench.datasets.load(name, root=ROOT, **options)):"]
        for key, o in m.options.items():
            choices = f" one of {o.choices}" if o.choices else ""
            lines.append(f"  {key}={o.default!r}  ({o.type}{choices}) {o.description}")
    if needs_root(m):
        lines += ["", f"check a copy: placebench data verify {m.name} --root ROOT"]
    return "\n".join(lines)
