"""Importers for the formats the VPR community already distributes; each returns an :class:`EpisodeData`.

Every importer checks what is cheap to check before returning (folders exist and hold images, ground-truth
shapes and index ranges, finite positions); images are still decoded only when asked for.

- :func:`from_vprbench`: VPR-Bench (``query/``, ``ref/``, ``ground_truth_new.npy``);
- :func:`from_vpr_tutorial`: VPR_Tutorial (two folders + ``GT.npz`` with ``GThard`` / ``GTsoft``);
- :func:`from_utm_folder`: folders of ``@utm_east@utm_north@...@.jpg`` images, ground truth by radius;
- :func:`from_netvlad_mat`: a NetVLAD dbStruct ``.mat`` (Pittsburgh, Tokyo 24/7) plus its image tree.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from placebench.datasets.netvlad_mat import read_dbstruct
from placebench.episode_data import EpisodeData
from placebench.errors import DatasetNotFoundError, EmptyDatasetError, GroundTruthError, MetadataError
from placebench.ground_truth import GroundTruth
from placebench.traverse import IMAGE_SUFFIXES, Traverse, list_images

PathLike = str | os.PathLike[str]
ImageSize = tuple[int, int] | None


def _root(root: PathLike) -> Path:
    path = Path(root).expanduser()
    if not path.is_dir():
        raise DatasetNotFoundError(f"dataset root {str(path)!r} does not exist or is not a directory")
    return path


def from_vprbench(root: PathLike, *, image_size: ImageSize = None, sequential: bool = False,
                  name: str | None = None) -> EpisodeData:
    """A VPR-Bench dataset folder.

    Example tree::

        ROOT/
          query/  0.jpg 1.jpg ... 199.jpg
          ref/    0.jpg 1.jpg ... 199.jpg
          ground_truth_new.npy

    Images are ordered by natural name order (``2.jpg`` before ``10.jpg``), which for VPR-Bench's numbered
    names is the index order. ``ground_truth_new.npy`` is an object array with one row per query,
    ``[query_index, positives]`` where ``positives`` is a ref index or a list/array of ref indices (possibly
    empty). It is loaded with ``allow_pickle=True``: only open files you trust.

    Raises ``DatasetNotFoundError`` (no root / folder / ``.npy``), ``EmptyDatasetError`` (a folder without
    images) and ``GroundTruthError`` (rows not one per query, query indices not ``0..n_q-1``, a ref index out
    of range).
    """
    base = _root(root)
    q = Traverse.from_folder(base / "query", name="query", image_size=image_size)
    db = Traverse.from_folder(base / "ref", name="ref", image_size=image_size)
    gt_path = base / "ground_truth_new.npy"
    if not gt_path.is_file():
        raise DatasetNotFoundError(f"VPR-Bench ground truth {str(gt_path)!r} does not exist")
    try:
        raw = np.load(gt_path, allow_pickle=True)
    except (OSError, ValueError) as exc:
        raise GroundTruthError(f"cannot read {str(gt_path)!r} as a .npy array: {exc}") from exc
    rows = list(raw) if raw.ndim >= 1 else []
    if len(rows) != len(q):
        raise GroundTruthError(f"{str(gt_path)!r} has {len(rows)} rows but query/ holds {len(q)} images; "
                               f"expected one row [query_index, positives] per query")
    positives: list[np.ndarray | None] = [None] * len(q)
    for r, row in enumerate(rows):
        try:
            qi_raw, pos = row[0], row[1]
        except (IndexError, TypeError, KeyError) as exc:
            raise GroundTruthError(f"{str(gt_path)!r} row {r}: expected [query_index, positives], got {row!r}") \
                from exc
        qi = int(qi_raw)
        if not 0 <= qi < len(q) or qi != qi_raw:
            raise GroundTruthError(f"{str(gt_path)!r} row {r}: query index {qi_raw!r} outside [0, {len(q)})")
        if positives[qi] is not None:
            raise GroundTruthError(f"{str(gt_path)!r} row {r}: query {qi} appears twice")
        arr = np.atleast_1d(np.asarray(pos, dtype=np.float64)).ravel()
        bad = arr[(arr < 0) | (arr >= len(db)) | (arr != np.round(arr))]
        if bad.size:
            raise GroundTruthError(f"{str(gt_path)!r} row {r} (query {qi}): ref index {bad[0]:g} outside "
                                   f"[0, {len(db)}) or not an integer")
        positives[qi] = arr.astype(np.int64)
    gt = GroundTruth.from_lists(positives, len(db))  # type: ignore[arg-type]
    return EpisodeData(query=q, database=db, ground_truth=gt, sequential=sequential,
                       name=name or f"vprbench:{base.name}", info={"format": "vpr-bench", "root": str(base)})


def _sorted_images(folder: Path) -> list[Path]:
    files = list_images(folder)  # existence and emptiness errors
    return sorted(files, key=lambda p: p.name)


def from_vpr_tutorial(root: PathLike, database: str, query: str, *, gt: str = "GT.npz", image_size: ImageSize = None,
                      sequential: bool = True, name: str | None = None) -> EpisodeData:
    """A VPR_Tutorial dataset: two image folders under ``root`` plus a ground-truth ``.npz``.

    Example tree (VPR_Tutorial's Gardens Point: ``from_vpr_tutorial(ROOT, "day_right", "night_right")``)::

        ROOT/                       e.g. images/GardensPoint
          day_right/    Image000.jpg ... Image199.jpg     database
          night_right/  Image000.jpg ... Image199.jpg     queries
          GT.npz                    GThard, GTsoft: bool [n_db, n_queries]

    Images are ordered by file name (plain string order, as VPR_Tutorial's ``sorted(glob(...))``), because
    the matrices index them in that order. ``GThard[j, i]`` is true when database image j is a positive of
    query i; ``GTsoft`` (optional) is the wider set and is made to include ``GThard``.

    Raises ``DatasetNotFoundError``, ``EmptyDatasetError`` and ``GroundTruthError`` (no ``GThard``, shapes
    not ``[n_db, n_queries]``, for example a transposed matrix).
    """
    base = _root(root)
    db_files, q_files = _sorted_images(base / database), _sorted_images(base / query)
    gt_path = base / gt
    if not gt_path.is_file():
        raise DatasetNotFoundError(f"VPR_Tutorial ground truth {str(gt_path)!r} does not exist")
    try:
        with np.load(gt_path, allow_pickle=False) as z:
            if "GThard" not in z.files:
                raise GroundTruthError(f"{str(gt_path)!r} has no array 'GThard' (arrays: {z.files})")
            hard = np.asarray(z["GThard"]).astype(bool)
            soft = np.asarray(z["GTsoft"]).astype(bool) if "GTsoft" in z.files else None
    except (OSError, ValueError) as exc:
        raise GroundTruthError(f"cannot read {str(gt_path)!r} as .npz: {exc}") from exc
    expected = (len(db_files), len(q_files))
    for what, m in (("GThard", hard), ("GTsoft", soft)):
        if m is not None and m.shape != expected:
            swapped = " (it looks transposed)" if m.shape == expected[::-1] else ""
            raise GroundTruthError(f"{str(gt_path)!r}: {what} has shape {m.shape}, expected [n_db, n_queries] = "
                                   f"{list(expected)} from {database}/ and {query}/{swapped}")
    gt_obj = GroundTruth.from_matrix(hard, soft)
    q = Traverse.from_paths(q_files, name=query, image_size=image_size, check_exists=False, root=base)
    db = Traverse.from_paths(db_files, name=database, image_size=image_size, check_exists=False, root=base)
    return EpisodeData(query=q, database=db, ground_truth=gt_obj, sequential=sequential,
                       name=name or f"vpr_tutorial:{base.name}", info={"format": "vpr-tutorial", "root": str(base)})


def parse_utm_name(name: str) -> tuple[float, float]:
    """``(east, north)`` from a file name ``@utm_east@utm_north@...``; raises ``MetadataError`` otherwise."""
    parts = name.split("@")
    try:
        east, north = float(parts[1]), float(parts[2])
    except (IndexError, ValueError) as exc:
        raise MetadataError(f"image name {name!r} does not follow '@utm_east@utm_north@...@.jpg' "
                            f"(fields 1 and 2 between '@' must be numbers)") from exc
    if not (np.isfinite(east) and np.isfinite(north)):
        raise MetadataError(f"image name {name!r}: UTM position ({east}, {north}) must be finite metres")
    return east, north


def _utm_traverse(folder: Path, name: str, image_size: ImageSize) -> Traverse:
    if not folder.is_dir():
        raise DatasetNotFoundError(f"image folder {str(folder)!r} does not exist or is not a directory")
    files = sorted((Path(d) / f for d, _, fs in os.walk(folder) for f in fs
                    if Path(f).suffix.lower() in IMAGE_SUFFIXES), key=lambda p: str(p.relative_to(folder)))
    if not files:
        raise EmptyDatasetError(f"image folder {str(folder)!r} holds no images (searched recursively)")
    pos = np.array([parse_utm_name(p.name) for p in files], dtype=np.float64)
    return Traverse.from_paths(files, name=name, image_size=image_size, check_exists=False, root=folder,
                               east=pos[:, 0], north=pos[:, 1])


def from_utm_folder(database: PathLike, queries: PathLike, *, radius: float = 25.0, soft_radius: float | None = None,
                    image_size: ImageSize = None, sequential: bool = False, name: str | None = None) -> EpisodeData:
    """Two folders of images whose names carry their UTM position; positives within ``radius`` metres.

    The name format is the one of the deep visual geo-localization benchmark and its dataset downloader:
    ``@utm_east@utm_north@utm_zone_number@utm_zone_letter@lat@lon@...@.jpg`` (only fields 1 and 2 are read).
    Example tree (``from_utm_folder(ROOT/"images/test/database", ROOT/"images/test/queries")``)::

        ROOT/images/test/
          database/  @0584825.96@4476945.61@17@T@40.44@-80.00@...@.jpg   ...
          queries/   @0584744.97@4476709.92@17@T@40.44@-80.00@...@.jpg   ...

    Folders are searched recursively; images are ordered by relative path. Positives of a query are the
    database images within ``radius`` metres (Euclidean in UTM, ``<=``), optionally a wider ``soft_radius``.

    Raises ``DatasetNotFoundError``, ``EmptyDatasetError``, ``MetadataError`` (a name without a numeric,
    finite position) and ``GroundTruthError`` (a non-positive radius).
    """
    db = _utm_traverse(Path(database).expanduser(), "database", image_size)
    q = _utm_traverse(Path(queries).expanduser(), "queries", image_size)
    gt = GroundTruth.from_radius(q.positions, db.positions, radius, soft_radius=soft_radius)  # type: ignore[arg-type]
    return EpisodeData(query=q, database=db, ground_truth=gt, sequential=sequential,
                       name=name or f"utm:{Path(database).expanduser().parent.name}",
                       info={"format": "utm-in-filename", "radius_m": radius, "soft_radius_m": soft_radius})


def from_netvlad_mat(mat_path: PathLike, root: PathLike, *, query_dir: str = "queries_real", database_dir: str = ".",
                     radius: float | None = None, soft_radius: float | None = None, image_size: ImageSize = None,
                     sequential: bool = False, name: str | None = None) -> EpisodeData:
    """A NetVLAD dbStruct ``.mat`` (Pittsburgh 30k/250k, Tokyo 24/7) and the image tree it refers to.

    Example tree (Pittsburgh as NetVLAD uses it: ``from_netvlad_mat(ROOT/"datasets/pitts30k_test.mat", ROOT)``)::

        ROOT/
          000/ 000000_pitch1_yaw1.jpg ...        database images (dbImageFns are relative to ROOT/database_dir)
          ...
          queries_real/000/000000_pitch1_yaw1.jpg ...   queries (qImageFns are relative to ROOT/query_dir)
          datasets/pitts30k_test.mat

    Every listed image must exist (checked with one ``stat`` each). Positives: database images within
    ``radius`` metres of the query in UTM (default: the file's ``posDistThr``, 25 m for Pittsburgh).
    Timestamps (Tokyo 24/7's ``dbTimeStamp`` / ``qTimeStamp``) become the ``timestamp`` column.

    Raises ``DatasetNotFoundError`` (no ``.mat``, root or image), ``MetadataError`` (not a v5 ``.mat``, no
    ``dbStruct``, a missing field, NaN/inf positions) and ``GroundTruthError`` (counts disagree).
    """
    base = _root(root)
    s = read_dbstruct(mat_path)
    r = radius if radius is not None else s.pos_dist_thr
    if r is None:
        raise GroundTruthError(f"{os.fspath(mat_path)!r} has no posDistThr; pass radius= in metres")
    qbase, dbase = base / query_dir, base / database_dir
    db = Traverse.from_paths([dbase / n for n in s.db_images], name="database", image_size=image_size, root=base,
                             east=s.utm_db[:, 0], north=s.utm_db[:, 1], timestamp=s.db_timestamps)
    q = Traverse.from_paths([qbase / n for n in s.q_images], name="queries", image_size=image_size, root=base,
                            east=s.utm_q[:, 0], north=s.utm_q[:, 1], timestamp=s.q_timestamps)
    gt = GroundTruth.from_radius(s.utm_q, s.utm_db, r, soft_radius=soft_radius)
    return EpisodeData(query=q, database=db, ground_truth=gt, sequential=sequential,
                       name=name or f"netvlad:{Path(mat_path).stem}",
                       info={"format": "netvlad-dbstruct", "which_set": s.which_set, "radius_m": r,
                             "non_triv_pos_dist_sq_thr": s.non_triv_pos_dist_sq_thr, "root": str(base)})
