"""West Lake: the paper's own route dataset, its folder layout and its label-file format.

Layout of a copy (one folder per route; file names are free, the label file lists them)::

    ROOT/
      categories_places365.txt      optional: the Places365 class list ("/a/airfield 0" per line)
      red/
        database/  44 images        e.g. 0001.jpg ... 0044.jpg
        query/     44 images
        labels.csv
      yellow/  database/ 58, query/ 50, labels.csv
      blue/    database/ 54, query/ 85, labels.csv

Label format ``placebench-west-lake-labels-v1``: a UTF-8 CSV with exactly the header
``traverse,file,match,scenes`` and one row per image:

- ``traverse``: ``database`` or ``query``;
- ``file``: the image's file name inside ``<route>/<traverse>/``;
- ``match``: for a query, the file name of its labelled database image, or empty when the place is not in the
  database; always empty for database rows;
- ``scenes``: the image's scene classes separated by ``;`` (Places365 names such as ``lake/natural``),
  possibly empty; every name is read in its canonical spelling
  (:func:`placebench.scene_names.canonical_scene_name`: ``/a/airfield``, ``Airfield`` -> ``airfield``).

Rows of each traverse appear in capture order, which is the order of the traverse. Example::

    traverse,file,match,scenes
    database,0001.jpg,,lake/natural;park
    database,0002.jpg,,boardwalk
    query,0001.jpg,0002.jpg,boardwalk;lake/natural
    query,0002.jpg,,street

Ground truth: query q labelled with database image m has positives ``[m - tol, m + tol] ∩ [0, N)``;
an unlabelled query has none. The scene vocabulary is the Places365 list when ``categories_places365.txt``
is present (labels must then belong to it), else the sorted set of labels in the route's file.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from placebench.datasets.layout import FileGroup, Layout, Problem
from placebench.datasets.manifest import Manifest, RouteSpec
from placebench.datasets.text_files import read_utf8
from placebench.episode_data import EpisodeData
from placebench.errors import DatasetNotFoundError, MetadataError, PlacebenchError
from placebench.ground_truth import GroundTruth
from placebench.scene_names import SceneNameError, canonical_scene_name, canonical_scene_names
from placebench.traverse import Traverse

LABEL_HEADER = ("traverse", "file", "match", "scenes")
LABEL_FORMAT = "placebench-west-lake-labels-v1"


def read_vocabulary(path: Path) -> tuple[str, ...]:
    """The Places365 class list ``categories_places365.txt`` (``/a/airfield 0`` per line), by class id."""
    entries: dict[int, str] = {}
    for line_no, line in enumerate(read_utf8(path, what="class list").splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 2 or not parts[1].isdigit():
            raise MetadataError(f"{path}:{line_no}: expected '<class name> <class id>', got {line!r}")
        try:
            entries[int(parts[1])] = canonical_scene_name(parts[0])
        except SceneNameError as exc:
            raise SceneNameError(f"{path}:{line_no}: {exc}") from None
    if sorted(entries) != list(range(len(entries))):
        raise MetadataError(f"{path}: class ids must be 0..{len(entries) - 1} without gaps")
    return canonical_scene_names((entries[i] for i in range(len(entries))), where=str(path))


@dataclass(frozen=True)
class RouteLabels:
    """A parsed label file: file names in order, the query -> database match (-1 = none), scene sets."""

    database: list[str]
    query: list[str]
    match: np.ndarray
    database_scenes: list[frozenset[str]]
    query_scenes: list[frozenset[str]]


def read_labels(path: Path) -> RouteLabels:
    """Parse one label file; every error names the file, the line and what was expected."""
    if not path.is_file():
        raise DatasetNotFoundError(f"label file {str(path)!r} does not exist (format {LABEL_FORMAT}, see "
                                   f"placebench.datasets.west_lake)")
    text = read_utf8(path, what="label file", bom=True)
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or tuple(h.strip() for h in header) != LABEL_HEADER:
        raise MetadataError(f"{path}:1: header must be {','.join(LABEL_HEADER)}, got {header}")
    rows: dict[str, list[tuple[int, str, str, frozenset[str]]]] = {"database": [], "query": []}
    for line_no, row in enumerate(reader, 2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(LABEL_HEADER):
            raise MetadataError(f"{path}:{line_no}: expected {len(LABEL_HEADER)} columns, got {len(row)}")
        trav, file, match, scenes = (c.strip() for c in row)
        if trav not in rows:
            raise MetadataError(f"{path}:{line_no}: traverse must be 'database' or 'query', got {trav!r}")
        if not file or "/" in file or "\\" in file:
            raise MetadataError(f"{path}:{line_no}: file must be a plain file name, got {file!r}")
        if trav == "database" and match:
            raise MetadataError(f"{path}:{line_no}: database rows have an empty match column, got {match!r}")
        try:
            labels = frozenset(canonical_scene_name(s) for s in scenes.split(";") if s.strip())
        except SceneNameError as exc:
            raise SceneNameError(f"{path}:{line_no}: scenes: {exc}") from None
        rows[trav].append((line_no, file, match, labels))
    db_names = [r[1] for r in rows["database"]]
    q_names = [r[1] for r in rows["query"]]
    for what, names, rr in (("database", db_names, rows["database"]), ("query", q_names, rows["query"])):
        seen: dict[str, int] = {}
        for line_no, name, _, _ in rr:
            if name in seen:
                raise MetadataError(f"{path}:{line_no}: {what} file {name!r} already listed on line {seen[name]}")
            seen[name] = line_no
        if not names:
            raise MetadataError(f"{path}: no {what} rows")
    index = {n: i for i, n in enumerate(db_names)}
    match = np.full(len(q_names), -1, dtype=np.int64)
    for qi, (line_no, _, m, _) in enumerate(rows["query"]):
        if m:
            if m not in index:
                raise MetadataError(f"{path}:{line_no}: match {m!r} is not a database file of this label file")
            match[qi] = index[m]
    return RouteLabels(db_names, q_names, match, [r[3] for r in rows["database"]], [r[3] for r in rows["query"]])


def write_labels(path: Path, labels: RouteLabels) -> None:
    """Write ``labels`` in the ``placebench-west-lake-labels-v1`` format (inverse of :func:`read_labels`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LABEL_HEADER)
    for name, scenes in zip(labels.database, labels.database_scenes):
        w.writerow(["database", name, "", ";".join(sorted(scenes))])
    for name, m, scenes in zip(labels.query, labels.match, labels.query_scenes):
        w.writerow(["query", name, labels.database[m] if m >= 0 else "", ";".join(sorted(scenes))])
    path.write_text(buf.getvalue(), encoding="utf-8")


def _route_files(manifest: Manifest, root: Path, route: RouteSpec) -> tuple[Path, Path, Path]:
    return (root / manifest.traverse(route.database).folder,  # type: ignore[operator]
            root / manifest.traverse(route.query).folder,  # type: ignore[operator]
            root / route.labels)


def _check_counts(manifest: Manifest, route: RouteSpec, labels: RouteLabels, path: Path) -> None:
    for role, names in (("database", labels.database), ("query", labels.query)):
        expected = manifest.traverse(getattr(route, role)).count
        if len(names) != expected:
            raise MetadataError(f"{path}: route {route.name!r} lists {len(names)} {role} images, expected "
                                f"{expected}")


def load(manifest: Manifest, root: Path, *, route: str, tolerance: int,
         image_size: tuple[int, int] | None = None) -> EpisodeData:
    """Episode of one route: its queries against its database, positives around the labelled match."""
    spec = manifest.route(route)
    db_dir, q_dir, label_path = _route_files(manifest, root, spec)
    labels = read_labels(label_path)
    _check_counts(manifest, spec, labels, label_path)
    vocab_file = root / manifest.scene_vocabulary if manifest.scene_vocabulary else None
    if vocab_file is not None and vocab_file.is_file():
        vocabulary = read_vocabulary(vocab_file)
    else:
        vocabulary = tuple(sorted(set().union(*labels.database_scenes, *labels.query_scenes)))
    db = Traverse.from_paths([db_dir / n for n in labels.database], name=f"{route}_database",
                             image_size=image_size, root=root, scenes=labels.database_scenes)
    q = Traverse.from_paths([q_dir / n for n in labels.query], name=f"{route}_query", image_size=image_size,
                            root=root, scenes=labels.query_scenes)
    gt = GroundTruth.from_tolerance(len(q), len(db), tolerance, mapping=labels.match)
    return EpisodeData(query=q, database=db, ground_truth=gt, sequential=manifest.sequential,
                       scene_classes=vocabulary, name=f"{manifest.name}:{route}", frame_aligned=False,
                       tolerance=tolerance,
                       info={"dataset": manifest.name, "options": {"route": route, "tolerance": tolerance},
                             "citation": manifest.citation, "root": str(root),
                             "labelled_match": labels.match.tolist()})


def layout(manifest: Manifest, root: Path) -> Layout:
    """Per route: the label file, and the images it names (or, without it, the manifest's counts)."""
    out = Layout()
    vocab: set[str] | None = None
    if manifest.scene_vocabulary and (root / manifest.scene_vocabulary).is_file():
        try:
            vocab = set(read_vocabulary(root / manifest.scene_vocabulary))
        except PlacebenchError as exc:
            out.problems.append(Problem("labels", str(root / manifest.scene_vocabulary), str(exc)))
    for spec in manifest.routes:
        db_dir, q_dir, label_path = _route_files(manifest, root, spec)
        db_spec, q_spec = manifest.traverse(spec.database), manifest.traverse(spec.query)
        labels = None
        try:
            labels = read_labels(label_path)
            _check_counts(manifest, spec, labels, label_path)
        except DatasetNotFoundError:
            out.problems.append(Problem("missing", str(label_path), f"label file expected here ({LABEL_FORMAT}); "
                                        f"without it only image counts are checked", spec.labels))
            labels = None
        except PlacebenchError as exc:
            out.problems.append(Problem("labels", str(label_path), str(exc), spec.labels))
            labels = None
        if labels is None:
            out.groups.append(FileGroup(db_spec.name, db_dir, None, db_spec.count))
            out.groups.append(FileGroup(q_spec.name, q_dir, None, q_spec.count))
            continue
        if vocab is not None:
            for role, sets in (("database", labels.database_scenes), ("query", labels.query_scenes)):
                unknown = sorted(set().union(*sets) - vocab)
                if unknown:
                    out.problems.append(Problem("labels", str(label_path), f"{role} scene label(s) {unknown[:5]} "
                                                f"are not Places365 classes", spec.labels))
        out.groups.append(FileGroup(db_spec.name, db_dir, tuple(labels.database), db_spec.count))
        out.groups.append(FileGroup(q_spec.name, q_dir, tuple(labels.query), q_spec.count))
    return out
