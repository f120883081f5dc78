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
import re
from pathlib import Path

import numpy as np

from placebench.datasets.gt_files import read_npz, read_object_npy
from placebench.datasets.netvlad_mat import read_dbstruct
from placebench.episode_data import EpisodeData
from placebench.errors import DatasetNotFoundError, EmptyDatasetError, GroundTruthError, MetadataError
from placebench.ground_truth import (
    MAX_METRES,
    GroundTruth,
    check_index,
    check_indicator_matrix,
    check_indices,
    check_radius,
)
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
          query/  0.jpg 1.jpg ... 199.jpg          (or zero-padded: 0000000.jpg ...)
          ref/    0.jpg 1.jpg ... 199.jpg
          ground_truth_new.npy

    An image's index is the number in its name, as VPR-Bench reads it (``0000055.jpg`` is ref image 55),
    never its position in the folder: a folder whose numbers have a gap is refused, naming the missing file,
    since every later image would otherwise silently answer for its neighbour. ``ground_truth_new.npy`` is
    an array with one row per query, ``[query_index, positives]`` where ``positives`` is a ref index or a
    list/array of ref indices (possibly empty). It is a pickled object array, read by
    :func:`~placebench.datasets.gt_files.read_object_npy`, which admits only numpy arrays, dtypes and scalars
    and Python numbers and lists, so a crafted file cannot run code.

    Raises ``DatasetNotFoundError`` (no root / folder / ``.npy``, a gap in the numbering),
    ``EmptyDatasetError`` (a folder without images), ``MetadataError`` (an image name without exactly one
    number, two images with one number), ``UnsafeFileError`` (the ``.npy`` names any other class) and
    ``GroundTruthError`` (an unreadable ``.npy``, rows not one
    ``[query_index, positives]`` pair per query, an index that is not an integer in range).
    """
    base = _root(root)
    q_files, db_files = numbered_images(base / "query"), numbered_images(base / "ref")
    q = Traverse.from_paths(q_files, name="query", image_size=image_size, check_exists=False, root=base / "query")
    db = Traverse.from_paths(db_files, name="ref", image_size=image_size, check_exists=False, root=base / "ref")
    gt_path = base / "ground_truth_new.npy"
    where = repr(str(gt_path))
    raw = read_object_npy(gt_path, what="VPR-Bench ground truth")
    if not isinstance(raw, np.ndarray) or raw.ndim == 0:
        raise GroundTruthError(f"{where} holds {type(raw).__name__} {raw!r:.60}; expected an array of rows "
                               f"[query_index, positives], one per query")
    rows = list(raw)
    if len(rows) != len(q):
        raise GroundTruthError(f"{where} has {len(rows)} rows but query/ holds {len(q)} images; "
                               f"expected one row [query_index, positives] per query")
    hint = f" (ref/ holds images 0..{len(db) - 1}; is {_expected_name(db_files, len(db))!r} missing?)"
    positives: list[np.ndarray | None] = [None] * len(q)
    for r, row in enumerate(rows):
        if isinstance(row, (str, bytes, dict)) or not hasattr(row, "__len__") or len(row) != 2:
            size = f"{len(row)} entries" if hasattr(row, "__len__") and not isinstance(row, (str, bytes)) else \
                f"{type(row).__name__} {row!r:.40}"
            raise GroundTruthError(f"{where} row {r}: expected 2 entries [query_index, positives], got {size}")
        qi = check_index(row[0], f"{where} row {r}: query index", len(q))
        if positives[qi] is not None:
            raise GroundTruthError(f"{where} row {r}: query {qi} appears twice")
        try:
            positives[qi] = check_indices(row[1], f"{where} row {r} (query {qi}): ref index", len(db))
        except GroundTruthError as exc:
            raise GroundTruthError(f"{exc}{hint}") from None
    gt = GroundTruth.from_lists(positives, len(db))  # type: ignore[arg-type]
    return EpisodeData(query=q, database=db, ground_truth=gt, sequential=sequential,
                       name=name or f"vprbench:{base.name}", info={"format": "vpr-bench", "root": str(base)})


_NUMBER = re.compile(r"\D*?(\d+)\D*")


def _number(path: Path) -> int | None:
    m = _NUMBER.fullmatch(path.stem)
    return None if m is None else int(m.group(1))


def _expected_name(files: list[Path], index: int) -> str:
    """The name (``folder/name``) image ``index`` would have in a folder numbered like ``files``: same prefix
    and suffix as the first numbered file, zero-padded when the folder's numbers are."""
    numbered = [(p, m) for p in files if (m := _NUMBER.fullmatch(p.stem)) is not None]
    if not numbered:
        return f"{files[0].parent.name}/<image {index}>"
    ref, m = numbered[0]
    widths = {len(mm.group(1)) for _, mm in numbered}
    padded = len(widths) == 1 and any(len(mm.group(1)) > 1 and mm.group(1).startswith("0") for _, mm in numbered)
    num = str(index).zfill(widths.pop()) if padded else str(index)
    return f"{ref.parent.name}/{ref.stem[:m.start(1)]}{num}{ref.stem[m.end(1):]}{ref.suffix}"


def numbered_images(folder: Path) -> list[Path]:
    """The images of ``folder`` in index order, the index of an image being the one number in its name.

    VPR-Bench refers to images by that number, so the numbers must be exactly ``0 .. n-1``: a gap (a missing
    image) raises :class:`DatasetNotFoundError` naming the file expected there, a name without exactly one
    number or two names with the same number raise :class:`MetadataError`.
    """
    files = list_images(folder)  # existence and emptiness errors
    by_index: dict[int, Path] = {}
    for p in files:
        k = _number(p)
        if k is None:
            count = "no number" if re.search(r"\d", p.stem) is None else "several numbers"
            raise MetadataError(f"image {str(p)!r}: VPR-Bench image names carry their index as the one number in "
                                f"the name (e.g. 0000055.jpg); {p.name!r} has {count}")
        if k in by_index:
            raise MetadataError(f"images {str(by_index[k])!r} and {str(p)!r} both carry index {k}")
        by_index[k] = p
    missing = sorted(set(range(max(by_index) + 1)) - set(by_index))
    if missing:
        ordered = [by_index[k] for k in sorted(by_index)]
        names = ", ".join(repr(_expected_name(ordered, k)) for k in missing[:5])
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise DatasetNotFoundError(f"{str(folder)!r}: images are numbered 0..{max(by_index)} but {len(missing)} "
                                   f"number(s) are absent: {names}{more} missing; the ground truth refers to images "
                                   f"by these numbers, so every later image would answer for its neighbour")
    return [by_index[k] for k in range(len(by_index))]


def from_vpr_tutorial(root: PathLike, database: str, query: str, *, gt: str = "GT.npz", image_size: ImageSize = None,
                      sequential: bool = True, name: str | None = None) -> EpisodeData:
    """A VPR_Tutorial dataset: two image folders under ``root`` plus a ground-truth ``.npz``.

    Example tree (VPR_Tutorial's Gardens Point: ``from_vpr_tutorial(ROOT, "day_right", "night_right")``)::

        ROOT/                       e.g. images/GardensPoint
          day_right/    Image000.jpg ... Image199.jpg     database
          night_right/  Image000.jpg ... Image199.jpg     queries
          GT.npz                    GThard, GTsoft: bool [n_db, n_queries]

    Images are ordered by file name (plain string order, as VPR_Tutorial's ``sorted(glob(...))``), because
    the matrices index them in that order (the format names no file, so a missing image is caught by the
    matrix shape, and the error then names the gap in a numbered folder). ``GThard[j, i]`` is true when
    database image j is a positive of query i; ``GTsoft`` (optional) is the wider set and is made to include
    ``GThard``. Entries must be booleans or exactly 0/1 (NaN, 0.5 or 2 are refused, naming the entry).

    Raises ``DatasetNotFoundError``, ``EmptyDatasetError`` and ``GroundTruthError`` (an unreadable or empty
    ``.npz``, no ``GThard``, shapes not ``[n_db, n_queries]``, for example a transposed matrix, entries that
    are not 0/1).
    """
    base = _root(root)
    db_files = sorted(list_images(base / database), key=lambda p: p.name)  # existence and emptiness errors
    q_files = sorted(list_images(base / query), key=lambda p: p.name)
    gt_path = base / gt
    arrays = read_npz(gt_path, ("GThard",), ("GTsoft",), what="VPR_Tutorial ground truth")
    expected = (len(db_files), len(q_files))
    checked: dict[str, np.ndarray] = {}
    for what, m in arrays.items():
        if m.shape != expected:
            swapped = " (it looks transposed)" if m.shape == expected[::-1] else ""
            hint = "".join(_count_hint(files, n, folder) for files, n, folder in
                           ((db_files, m.shape[0] if m.ndim == 2 else -1, database),
                            (q_files, m.shape[1] if m.ndim == 2 else -1, query)))
            raise GroundTruthError(f"{str(gt_path)!r}: {what} has shape {m.shape}, expected [n_db, n_queries] = "
                                   f"{list(expected)} from {database}/ and {query}/{swapped}{hint}")
        checked[what] = check_indicator_matrix(m, f"{str(gt_path)!r}: {what}")
    hard, soft = checked["GThard"], checked.get("GTsoft")
    gt_obj = GroundTruth.from_matrix(hard, soft)
    q = Traverse.from_paths(q_files, name=query, image_size=image_size, check_exists=False, root=base)
    db = Traverse.from_paths(db_files, name=database, image_size=image_size, check_exists=False, root=base)
    return EpisodeData(query=q, database=db, ground_truth=gt_obj, sequential=sequential,
                       name=name or f"vpr_tutorial:{base.name}", info={"format": "vpr-tutorial", "root": str(base)})


def _count_hint(files: list[Path], rows: int, folder: str) -> str:
    """``'; folder/ lacks Image055.jpg'`` when a numbered folder has fewer images than the matrix and a gap."""
    if rows <= len(files) or any(_number(p) is None for p in files):
        return ""
    numbers = sorted(_number(p) for p in files)  # type: ignore[type-var]
    gaps = sorted(set(range(numbers[0], numbers[-1] + 1)) - set(numbers))
    if not gaps:
        return f"; {folder}/ has {len(files)} images, {rows - len(files)} fewer than the matrix"
    named = ", ".join(repr(_expected_name(files, k)) for k in gaps[:5])
    return f"; {folder}/ has {len(files)} images, {rows - len(files)} fewer than the matrix: {named} missing"


def parse_utm_name(name: str) -> tuple[float, float]:
    """``(east, north)`` from a file name ``@utm_east@utm_north@...``; raises ``MetadataError`` otherwise."""
    parts = name.split("@")
    try:
        east, north = float(parts[1]), float(parts[2])
    except (IndexError, ValueError) as exc:
        raise MetadataError(f"image name {name!r} does not follow '@utm_east@utm_north@...@.jpg' "
                            f"(fields 1 and 2 between '@' must be numbers)") from exc
    if not (np.isfinite(east) and np.isfinite(north)) or max(abs(east), abs(north)) > MAX_METRES:
        raise MetadataError(f"image name {name!r}: UTM position ({east}, {north}) must be finite metres within "
                            f"+-{MAX_METRES:g}")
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
    if radius is not None:
        r = check_radius(radius, "radius")
    elif s.pos_dist_thr is None:
        raise GroundTruthError(f"{os.fspath(mat_path)!r} has no posDistThr; pass radius= in metres")
    else:
        r = check_radius(s.pos_dist_thr, f"{os.fspath(mat_path)!r}: dbStruct.posDistThr")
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
